"""Camera layouts as text: one camera per line, ``k,x,y`` (known to the evader) or ``u,x,y`` (unknown)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from .config import Camera


def parse_cameras(lines: Iterable[str]) -> tuple[Camera, ...]:
    """Parse layout lines; blank lines and ``#`` comments are skipped. Errors name the line."""
    cams = []
    for number, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p.strip() for p in line.split(",")]
        if len(parts) != 3 or parts[0] not in ("k", "u"):
            raise ValueError(f"camera line {number}: expected 'k,x,y' or 'u,x,y', got {raw.strip()!r}")
        try:
            x, y = float(parts[1]), float(parts[2])
        except ValueError:
            raise ValueError(f"camera line {number}: x and y must be numbers, got {raw.strip()!r}") from None
        cams.append(Camera(x, y, known=parts[0] == "k"))
    return tuple(cams)


def load_cameras(path: str | Path) -> tuple[Camera, ...]:
    return parse_cameras(Path(path).read_text().splitlines())


def format_cameras(cameras: Iterable[Camera]) -> str:
    return "".join(f"{'k' if c.known else 'u'},{c.x:g},{c.y:g}\n" for c in cameras)
