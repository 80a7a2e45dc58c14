"""A picture of ``alternatives`` around a danger zone, through the API (in process).

    python benchmarks/alternatives_picture.py [--out benchmarks/results/alternatives/alternatives.png]

Plans once on Prisoner Escape, puts a danger zone (cost 1, not impassable) across the best route, plans again
with ``alternatives: 4`` and draws the map, the zone, the alternatives (thin) and the new best (thick).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import cv2
import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings
from sim.domains import PRISONER_ESCAPE
from sim.render import Canvas, write_png
from sim.world import get_world

COLOURS = [(0, 220, 230), (250, 150, 30), (230, 60, 230), (120, 230, 90)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/alternatives/alternatives.png"))
    a = p.parse_args(argv)
    plan = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
            "num_samples": 60, "seed": 0}
    with tempfile.TemporaryDirectory() as tmp, TestClient(create_app(Settings(
            data_dir=Path(tmp), domains=("prisoner_escape",), bundles_dir=None))) as c:
        first = c.post("/v1/plan", json=plan).json()["best"]["waypoints"]
        zone = {"id": "patrol", "shape": "circle", "center": first[4], "radius": 250, "cost": 1.0}
        assert c.put("/v1/costmaps/prisoner_escape-default/zones", json={"zones": [zone]}).status_code == 200
        body = c.post("/v1/plan", json={**plan, "alternatives": 4}).json()
    canvas = Canvas(get_world(PRISONER_ESCAPE), 900)
    overlay = canvas.image.copy()
    cv2.circle(overlay, canvas.px(*zone["center"]), canvas.radius(zone["radius"]), (220, 40, 40), -1)
    canvas.image = cv2.addWeighted(overlay, 0.35, canvas.image, 0.65, 0)
    for k, alt in enumerate(body["alternatives"]):
        pts = np.array([canvas.px(x, y) for x, y in alt["waypoints"]], np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas.image, [pts], False, COLOURS[k % len(COLOURS)], 4 if k == 0 else 2, cv2.LINE_AA)
    cv2.polylines(canvas.image, [np.array([canvas.px(x, y) for x, y in first], np.int32).reshape(-1, 1, 2)], False,
                  (255, 255, 255), 1, cv2.LINE_AA)
    for h in plan["hideouts"]:
        cv2.circle(canvas.image, canvas.px(*h), 8, (30, 200, 60), 2)
    label = f"zone 'patrol' on the first best route (white); {len(body['alternatives'])} alternatives, best thick"
    cv2.putText(canvas.image, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(canvas.image, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    write_png(a.out, canvas.image)
    print(a.out, [round(alt["cost"], 1) for alt in body["alternatives"]])
    return 0


if __name__ == "__main__":
    sys.exit(main())
