"""Make ``harbour_visibility.png``, the harbour world's visibility layer (400 x 300 px, north up).

    python worlds/harbour_visibility.py

Open water is moderately visible (0.55 to 0.75, smooth noise); the lit inner basin is bright (0.9); the lee of the
breakwater, of the islands and a strip under the west cliffs are dark (0.2 to 0.3), which is where a smuggler
would want its route. Seeded: the same bytes every run.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

W, H = 400, 300  # pixels: 4 cells each for the 1600 x 1200 extent
SCALE = 4.0


def main() -> Path:
    rng = np.random.default_rng(7)
    lattice = rng.uniform(0.0, 1.0, (H // 25 + 2, W // 25 + 2)).astype(np.float32)
    noise = cv2.resize(lattice, (W, H), interpolation=cv2.INTER_CUBIC)
    cv = 0.55 + 0.2 * np.clip(noise, 0.0, 1.0)
    ys, xs = np.mgrid[0:H, 0:W]
    north = (H - 1 - ys) * SCALE  # cells, y up
    east = xs * SCALE

    def dark(mask: np.ndarray, value: float) -> None:
        cv[mask] = np.minimum(cv[mask], value)

    cv[(east > 510) & (east < 1150) & (north > 670)] = 0.9  # the lit inner basin
    dark((east > 480) & (east < 1000) & (north > 560) & (north < 640), 0.25)  # under the breakwater's south face
    dark(np.hypot(east - 300, north - 560) < 110, 0.2)  # north of the west island
    dark(np.hypot(east - 1350, north - 470) < 90, 0.2)  # north of the east island
    dark((east < 420) & (north > 760) & (north < 990), 0.3)  # under the west cliffs
    img = np.clip(np.rint(cv * 255), 0, 255).astype(np.uint8)
    out = Path(__file__).with_name("harbour_visibility.png")
    cv2.imwrite(str(out), img)
    return out


if __name__ == "__main__":
    print(main())
