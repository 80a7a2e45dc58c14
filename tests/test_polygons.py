"""A polygon crosses itself or not: ``shapes.self_crossing`` against shapely's ``is_simple`` (GEOS), and the refusal
of a crossing obstacle in a world file, naming the vertex (zones: tests/service/test_costmaps.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import LinearRing

from shapes import self_crossing
from sim.domains import WorldFileError, load_world_file

from .tiny_world import write_world


def test_random_rings_agree_with_geos() -> None:
    """3,000 rings of 3-8 vertices on a coarse lattice (so that vertices land on edges and edges overlap often)."""
    rng = np.random.default_rng(5)
    crossing = 0
    for _ in range(3000):
        k = int(rng.integers(3, 9))
        pts = rng.integers(0, 6, (k, 2)).astype(float).tolist()
        if any(p == q for p, q in zip(pts, pts[1:] + pts[:1], strict=True)):
            continue  # repeated neighbours: GEOS drops them as we do, but its ring then may have < 3 vertices
        ours = self_crossing(pts)
        ring = LinearRing(pts)
        assert (ours is None) == ring.is_simple, (pts, ours)
        crossing += ours is not None
    assert 500 <= crossing <= 2500  # both kinds were drawn


def test_a_thin_spike_and_a_fold_back_are_found() -> None:
    assert self_crossing([(0, 0), (4, 0), (4, 4), (2, 4), (2, 1e-300), (0, 4)]) is None  # a notch 1e-300 above
    hit = self_crossing([(0, 0), (4, 0), (4, 4), (2, 4), (2, 0), (0, 4)])  # its tip on the first edge
    assert hit is not None and hit.first == 0 and hit.at == (2.0, 0.0)
    assert self_crossing([(0, 0), (10, 0), (5, 0), (5, 5)]) is not None  # back along its own edge
    assert self_crossing([(0, 0), (10, 0), (10, 10), (0, 10), (0, 0)]) is None  # closed by repeating vertex 0


def test_a_world_file_obstacle_that_crosses_itself_is_refused_with_its_line(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    text = path.read_text()
    assert "polygons = [" in text
    path.write_text(text.replace("polygons = [", "polygons = [\n    [[10, 10], [60, 60], [60, 10], [10, 60]],", 1))
    with pytest.raises(WorldFileError) as err:
        load_world_file(path)
    (key, line, msg), = err.value.problems
    assert key == "obstacles.polygons" and "polygon 0: the polygon crosses itself" in msg and "(35, 35)" in msg
    assert line is not None and "polygons" in path.read_text().splitlines()[line - 1]
