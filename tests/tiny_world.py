"""A small world of the user's own for the tests: a 400 x 300 yard split by a wall with a gap at its north end,
a disc, two cameras, three hideouts and two guards. ``write_world`` varies a part of it."""

from __future__ import annotations

from pathlib import Path

TINY = """
name = "tiny_yard"
cell_size_m = 5.0
extent = {{ width = 400, height = 300 }}
horizon = 120

[visibility]
{visibility}

[obstacles]
polygons = [[[150, 0], [170, 0], [170, 200], [150, 200]]]
circles = [{{ center = [300, 220], radius = 30 }}]

[cameras]
known = [[200, 260]]
unknown = [[100, 150], [250, 100]]

[hideouts]
known = {known}
unknown = [[250, 60], [360, 150]]
known_drawn = 1
unknown_drawn = 1
reach_radius = 15

[spawn]
{spawn}

[evader]
speed = 6.0

[[pursuers]]
name = "guard"
count = 2
speed = 8.0
beta = 0.75
evader_beta = 3.5
spawn = "free"
"""


def write_world(folder: Path, visibility: str = 'kind = "uniform"\nvalue = 0.6', known: str = "[[350, 40]]",
                spawn: str = "rect = [10, 10, 60, 60]", extra: str = "") -> Path:
    path = folder / "world.toml"
    path.write_text(TINY.format(visibility=visibility, known=known, spawn=spawn) + extra)
    return path
