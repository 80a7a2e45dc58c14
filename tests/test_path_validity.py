"""The one validity rule (``models.path_validity``) against an independent implementation: shapely 2 (GEOS).

The property test draws 10,000 configurations (a world of thin walls, one-cell land lines, discs of radius 1-5 and
concave polygons, and a path in it, a third of them grazing a shape on purpose) and asks both for the distance from
the path to every shape minus its keep-out. They must agree on every margin below ``EXACT_BELOW`` to 1e-9 cells, and
so on validity. Touching is crossing: a path that shapely puts within 1e-9 cells of a zone (keep-out 0) is invalid.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon, box
from shapely.ops import unary_union

from models.path_validity import DISC, EXACT_BELOW, LAND, POLYGON, TOUCHING, LandCells, Obstacles
from sim.world.terrain import distance_to

W, H = 160, 120


def concave_polygon(rng: np.random.Generator) -> np.ndarray:
    """A star-shaped polygon (simple, usually concave) of 4-9 vertices, 1 to 14 cells in radius."""
    c = rng.uniform([15, 15], [W - 15, H - 15])
    k = int(rng.integers(4, 10))
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    r = rng.uniform(1, 14, k)
    return c + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


def wall(rng: np.random.Generator) -> np.ndarray:
    """A 1-cell-thick rectangle, horizontal or vertical."""
    x, y = rng.uniform(10, W - 30), rng.uniform(10, H - 30)
    length = rng.uniform(5, 20)
    return (np.array([[x, y], [x + length, y], [x + length, y + 1], [x, y + 1]]) if rng.random() < 0.5 else
            np.array([[x, y], [x + 1, y], [x + 1, y + length], [x, y + length]]))


def world(rng: np.random.Generator) -> tuple[Obstacles, list]:
    """Random obstacles, and the same as shapely geometries with their keep-outs."""
    land = np.zeros((W, H), np.uint8)
    for _ in range(int(rng.integers(0, 4))):  # one-cell lines and small blocks of land
        x, y = int(rng.integers(0, W - 20)), int(rng.integers(0, H - 20))
        if rng.random() < 0.5:
            land[x:x + int(rng.integers(1, 15)), y] = 1
        else:
            land[x, y:y + int(rng.integers(1, 15))] = 1
    land_keep = float(rng.choice([0.0, 1.0, 3.5]))
    discs = [(float(rng.uniform(0, W)), float(rng.uniform(0, H)), float(rng.uniform(1, 5)),
              float(rng.choice([0.0, 2.0]))) for _ in range(int(rng.integers(0, 4)))]
    polygons = [(concave_polygon(rng) if rng.random() < 0.6 else wall(rng), float(rng.choice([0.0, 1.5])))
                for _ in range(int(rng.integers(0, 4)))]
    cells = LandCells.of(land, distance_to(land), land_keep) if land.any() else None
    shapes = [(Point(x, y), r + k) for x, y, r, k in discs] + [(Polygon(p), k) for p, k in polygons]
    if land.any():
        shapes.append((unary_union([box(x - .5, y - .5, x + .5, y + .5) for x, y in zip(*np.nonzero(land),
                                                                                       strict=True)]), land_keep))
    return Obstacles.of(W, H, discs, polygons, cells), shapes


def grazing_path(rng: np.random.Generator, obstacles: Obstacles) -> np.ndarray:
    """A path with a segment laid along a polygon's edge, or ending on a vertex, or tangent to a disc."""
    pick = rng.random()
    if len(obstacles.ring_keep) and pick < 0.5:
        p = int(rng.integers(len(obstacles.ring_keep)))
        verts = obstacles.verts[obstacles.rings[p]:obstacles.rings[p + 1]]
        i = int(rng.integers(len(verts)))
        a, b = verts[i], verts[(i + 1) % len(verts)]
        return np.array([a + (a - b) * 0.5, a, b, b + rng.uniform(-8, 8, 2)])
    if len(obstacles.discs):
        x, y, r, k = obstacles.discs[int(rng.integers(len(obstacles.discs)))]
        theta = rng.uniform(0, 2 * np.pi)
        touch = np.array([x, y]) + (r + k) * np.array([np.cos(theta), np.sin(theta)])
        along = np.array([-np.sin(theta), np.cos(theta)]) * rng.uniform(3, 15)
        return np.array([touch - along, touch + along])
    return rng.uniform([0, 0], [W - 1, H - 1], (3, 2))


@pytest.fixture(scope="module")
def configurations() -> list[tuple[Obstacles, list, np.ndarray]]:
    rng = np.random.default_rng(2026)
    out = []
    for _ in range(250):
        obstacles, shapes = world(rng)
        paths = []
        for j in range(40):  # 250 worlds x 40 paths = 10,000 configurations
            if j % 3 == 0:
                path = grazing_path(rng, obstacles)
            else:
                k = int(rng.integers(2, 8))
                path = rng.uniform([0, 0], [W - 1, H - 1], (k, 2))
            paths.append(np.clip(path, 0, [W - 1, H - 1]))
        out.append((obstacles, shapes, paths))
    return out


def test_ten_thousand_configurations_agree_with_shapely(configurations: list) -> None:
    checked = touching = invalid = 0
    for obstacles, shapes, paths in configurations:
        for path in paths:
            line = LineString(path)
            oracle = min([line.distance(g) - k for g, k in shapes], default=np.inf) - TOUCHING
            ours = float(obstacles.clearance(path[None])[0])
            if oracle < EXACT_BELOW:
                assert ours == pytest.approx(oracle, abs=1e-9), (path.tolist(), oracle, ours)
            else:
                assert ours >= EXACT_BELOW - TOUCHING  # known only to be at least that
            assert (ours > 0) == (oracle > 0), (path.tolist(), oracle, ours)
            checked += 1
            touching += abs(oracle) <= TOUCHING
            invalid += oracle <= 0
    # not vacuous: grazes and violations happened, and so did valid paths
    assert checked == 10_000 and touching >= 200 and 1000 <= invalid <= checked - 1000


def test_a_thin_wall_between_dense_points_is_crossed() -> None:
    """The old rule checked 100 points a path: a 1-cell wall between two of them was missed."""
    wall_cells = np.zeros((W, H), np.uint8)
    wall_cells[80, 10:110] = 1
    obstacles = Obstacles.of(W, H, land=LandCells.of(wall_cells, distance_to(wall_cells), 0.0))
    path = np.array([[10.0, 60.0], [150.0, 60.0]])
    assert obstacles.clearance(path[None])[0] <= 0
    m, kind, _ = obstacles.segment_margins(path[None])
    assert kind[0, 0] == LAND and m[0, 0] == -TOUCHING
    beside = np.array([[10.0, 60.0], [79.0, 60.0]])  # ends 0.5 cells short of the wall's square
    assert obstacles.clearance(beside[None])[0] == pytest.approx(0.5)  # exact: 0.5 - 1e-9


def test_a_disc_of_radius_one_and_a_path_along_a_zone_edge() -> None:
    obstacles = Obstacles.of(W, H, [(50.0, 50.0, 1.0, 0.0)], [([(10, 10), (30, 10), (30, 30), (10, 30)], 0.0)])
    assert obstacles.clearance(np.array([[[40.0, 50.0], [60.0, 50.0]]]))[0] <= 0  # through the small disc
    assert obstacles.clearance(np.array([[[40.0, 51.0], [60.0, 51.0]]]))[0] <= 0  # tangent: touching is crossing
    assert obstacles.clearance(np.array([[[40.0, 51.01], [60.0, 51.01]]]))[0] == pytest.approx(0.01)
    along = np.array([[[5.0, 10.0], [40.0, 10.0]]])  # on the polygon's lower edge
    m, kind, which = obstacles.segment_margins(along)
    assert m[0, 0] == -TOUCHING and kind[0, 0] == POLYGON and which[0, 0] == 0
    m, kind, which = obstacles.segment_margins(np.array([[[45.0, 45.0], [55.0, 55.0]]]))
    assert kind[0, 0] == DISC and which[0, 0] == 0
    assert obstacles.clearance(np.array([[[-1.0, 5.0], [5.0, 5.0]]]))[0] == -np.inf  # off the map
    assert obstacles.clearance(np.array([[[np.nan, 5.0], [5.0, 5.0]]]))[0] == -np.inf


def test_a_concave_corner_and_a_path_inside_a_polygon() -> None:
    l_shape = [(10, 10), (40, 10), (40, 20), (20, 20), (20, 40), (10, 40)]
    obstacles = Obstacles.of(W, H, polygons=[(l_shape, 0.0)])
    assert obstacles.clearance(np.array([[[22.0, 23.0], [25.0, 25.0]]]))[0] == pytest.approx(
        shapely.distance(LineString([(22, 23), (25, 25)]), Polygon(l_shape)))  # in the notch, 2 cells clear
    assert obstacles.clearance(np.array([[[12.0, 12.0], [15.0, 15.0]]]))[0] <= 0  # wholly inside
    assert obstacles.clearance(np.array([[[25.0, 25.0], [15.0, 15.0]]]))[0] <= 0  # across the inner corner
