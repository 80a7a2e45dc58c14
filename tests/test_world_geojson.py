"""GeoJSON in world files (sim.domains.world_geojson): features in longitude and latitude or in a local metric
frame become the same world as the one written by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim.domains import WorldFileError
from sim.domains.world_file import load_world_file
from sim.domains.world_geojson import project
from sim.world import build_world

from .tiny_world import write_world

ORIGIN = (7.4474, 46.9480)


@pytest.mark.parametrize("lat", [0.0, 30.0, 45.0, 60.0])
def test_the_projection_gives_the_textbook_lengths_of_a_degree(lat: float) -> None:
    # the WGS 84 series for the length of a degree (metres) at latitude phi
    phi = math.radians(lat)
    of_latitude = 111132.954 - 559.822 * math.cos(2 * phi) + 1.175 * math.cos(4 * phi)
    of_longitude = 111412.84 * math.cos(phi) - 93.5 * math.cos(3 * phi) + 0.118 * math.cos(5 * phi)
    _, north = project(0.0, lat + 0.5, (0.0, lat - 0.5))
    east, _ = project(1.0, lat, (0.0, lat))
    assert north == pytest.approx(of_latitude, abs=0.5)
    assert east == pytest.approx(of_longitude, abs=0.5)


def _lonlat(x_m: float, y_m: float) -> list[float]:
    """The longitude and latitude of a point x_m east and y_m north of ORIGIN, found by bisection on ``project``."""
    lo, hi = ORIGIN[1] - 1, ORIGIN[1] + 1
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if project(ORIGIN[0], mid, ORIGIN)[1] < y_m else (lo, mid)
    lat = (lo + hi) / 2
    lo, hi = ORIGIN[0] - 1, ORIGIN[0] + 1
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if project(mid, lat, ORIGIN)[0] < x_m else (lo, mid)
    return [(lo + hi) / 2, lat]


def _collection(features: list[dict]) -> str:
    return json.dumps({"type": "FeatureCollection", "features": features})


def _polygon(points: list[list[float]], **props: object) -> dict:
    ring = [*points, points[0]]  # GeoJSON closes its rings
    return {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]}, "properties": props}


def _point(xy: list[float], **props: object) -> dict:
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": xy}, "properties": props}


def _geo_world(tmp_path: Path, to: object, geo: str) -> Path:
    """The tiny world with its wall, disc, cameras, hideouts and a forest region from GeoJSON files, the points
    given by ``to(x_m, y_m)`` (5 m cells)."""
    path = write_world(tmp_path)
    text = path.read_text()
    wall = [[150, 0], [170, 0], [170, 200], [150, 200]]
    (tmp_path / "obstacles.geojson").write_text(_collection(
        [_polygon([to(x * 5, y * 5) for x, y in wall]), _point(to(300 * 5, 220 * 5), radius_m=150)]))
    (tmp_path / "places.geojson").write_text(_collection(
        [_point(to(350 * 5, 40 * 5), known=True), _point(to(250 * 5, 60 * 5), known=False),
         _point(to(360 * 5, 150 * 5), known=False)]))
    (tmp_path / "cameras.geojson").write_text(_collection(
        [_point(to(200 * 5, 260 * 5), known=True), _point(to(100 * 5, 150 * 5)), _point(to(250 * 5, 100 * 5))]))
    (tmp_path / "forest.geojson").write_text(_collection(
        [_polygon([to(x * 5, y * 5) for x, y in [[200, 150], [390, 150], [390, 290], [200, 290]]], value=0.2)]))
    text = text.replace("polygons = [[[150, 0], [170, 0], [170, 200], [150, 200]]]\n"
                        "circles = [{ center = [300, 220], radius = 30 }]", 'geojson = "obstacles.geojson"')
    text = text.replace("known = [[200, 260]]\nunknown = [[100, 150], [250, 100]]", 'geojson = "cameras.geojson"')
    text = text.replace("known = [[350, 40]]\nunknown = [[250, 60], [360, 150]]",
                        'known = []\ngeojson = "places.geojson"')
    text = text.replace('value = 0.6', 'value = 0.6\ngeojson = "forest.geojson"')
    path.write_text(text + geo)  # a table last: TOML's keys after a header belong to it
    return path


def _by_hand(tmp_path: Path) -> Path:
    folder = tmp_path / "hand"
    folder.mkdir()
    path = write_world(folder)
    path.write_text(path.read_text().replace('value = 0.6', 'value = 0.6\nregions = [{ polygon = [[200, 150], '
                                             '[390, 150], [390, 290], [200, 290]], value = 0.2 }]'))
    return path


@pytest.mark.parametrize("frame", ["lonlat", "local metres", "local cells"])
def test_a_world_drawn_in_geojson_is_the_world_written_by_hand(tmp_path: Path, frame: str) -> None:
    hand = load_world_file(_by_hand(tmp_path))
    if frame == "lonlat":
        path = _geo_world(tmp_path, _lonlat, f"\n[geo]\norigin = [{ORIGIN[0]}, {ORIGIN[1]}]\n")
    elif frame == "local metres":
        path = _geo_world(tmp_path, lambda x, y: [x, y], "")
        path.write_text(path.read_text().replace("cell_size_m = 5.0", 'cell_size_m = 5.0\nunits = "m"').replace(
            "extent = { width = 400, height = 300 }", "extent = { width = 2000, height = 1500 }").replace(
            "rect = [10, 10, 60, 60]", "rect = [50, 50, 300, 300]").replace("reach_radius = 15", "reach_radius = 75")
            .replace("speed = 6.0", "speed = 30.0").replace("speed = 8.0", "speed = 40.0"))
    else:
        path = _geo_world(tmp_path, lambda x, y: [x / 5, y / 5], "")
        # a Point's radius_m is metres whatever the frame: 150 m of 5 m cells, the hand world's 30
    geo = load_world_file(path)
    ((gx, gy, gr),), ((hx, hy, hr),) = geo.obstacles.circles, hand.obstacles.circles
    assert (gx, gy, gr) == pytest.approx((hx, hy, hr), abs=1e-6)
    assert np.allclose(geo.obstacles.polygons, hand.obstacles.polygons, atol=1e-6)
    assert np.allclose(geo.hideouts_known, hand.hideouts_known, atol=1e-6)
    assert np.allclose(geo.hideouts_unknown, hand.hideouts_unknown, atol=1e-6)
    assert [(round(c.x, 6), round(c.y, 6), c.known) for c in geo.cameras] == \
        [(c.x, c.y, c.known) for c in hand.cameras]
    assert np.array_equal(build_world(geo).blocked, build_world(hand).blocked)
    assert np.array_equal(build_world(geo).visibility, build_world(hand).visibility)


@pytest.mark.parametrize(("features", "says"), [
    ([{"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [
        [[0, 0], [10, 0], [10, 10], [0, 0]], [[2, 2], [3, 2], [3, 3], [2, 2]]]}}], "holes"),
    ([_point([5, 5])], "a Point obstacle needs a positive radius_m"),
    ([{"type": "Feature", "properties": {}, "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}],
     "a LineString where a Polygon"),
    ([_polygon([[0, 0], [float("1e999"), 0], [5, 5]])], "is not a position"),
])
def test_a_bad_feature_is_refused_by_key_line_and_index(tmp_path: Path, features: list, says: str) -> None:
    path = write_world(tmp_path)
    (tmp_path / "o.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    path.write_text(path.read_text().replace("[obstacles]\n", '[obstacles]\ngeojson = "o.geojson"\n'))
    with pytest.raises(WorldFileError) as err:
        load_world_file(path)
    (key, line, msg), = err.value.problems
    assert key == "obstacles.geojson" and msg.startswith("feature 0: ") and says in msg
    assert path.read_text().splitlines()[line - 1] == 'geojson = "o.geojson"'


@pytest.mark.parametrize(("name", "body", "says"), [
    ("../o.geojson", None, "without '..'"),
    ("missing.geojson", None, "does not exist"),
    ("o.geojson", "{not json", "is not JSON"),
    ("o.geojson", '{"type": "Feature"}', "FeatureCollection"),
])
def test_a_bad_geojson_file_is_refused_by_name(tmp_path: Path, name: str, body: str | None, says: str) -> None:
    path = write_world(tmp_path)
    if body is not None:
        (tmp_path / name).write_text(body)
    path.write_text(path.read_text().replace("[obstacles]\n", f'[obstacles]\ngeojson = "{name}"\n'))
    with pytest.raises(WorldFileError) as err:
        load_world_file(path)
    assert any(k == "obstacles.geojson" and says in m for k, _, m in err.value.problems)


def test_a_geo_origin_off_the_globe_is_refused(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text() + "\n[geo]\norigin = [7.4, 95.0]\n")
    with pytest.raises(WorldFileError) as err:
        load_world_file(path)
    assert [k for k, _, _ in err.value.problems] == ["geo.origin"]
