"""Every path the service calls valid is valid by exact geometry, checked here with shapely (an implementation of
its own), and ``/v1/paths/score`` agrees with the planner on every candidate."""

from __future__ import annotations

import warnings

import numpy as np
from shapely.geometry import LineString, Point, Polygon

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from sim.domains import DOMAINS

from .common import DEFAULT, PLAN

CIRCLES = [c.center for c in DOMAINS["prisoner_escape"].circles]


def clear(waypoints: list, zone_shape: Point | Polygon | None) -> bool:
    """By shapely: more than 140 cells from every mountain centre, and not touching the zone."""
    line = LineString(waypoints)
    return (all(line.distance(Point(c)) > 140 for c in CIRCLES)
            and (zone_shape is None or line.distance(zone_shape) > 0))


def candidates(client: TestClient, **extra: object) -> list[dict]:
    r = client.post("/v1/plan", json={**PLAN, "return_candidates": True, "num_samples": 30, "planner": "diffusion",
                                      **extra})
    assert r.status_code == 200, r.text
    return r.json()["candidates"]


def test_candidates_that_touch_a_thin_impassable_zone_are_invalid(client: TestClient) -> None:
    """A disc of radius 6 on the best path's route (between its dense points) and a 1-cell wall across another: the
    same seeded samples come back, and exactly those that touch a zone are marked invalid."""
    before = candidates(client)
    best = np.asarray(before[0]["waypoints"])
    centre = (best[3] + best[4]) / 2 + 0.3  # mid-segment: the old 100-point rule stepped over it
    other = np.asarray(before[1]["waypoints"])
    mid = (other[5] + other[6]) / 2
    wall = [(mid[0] - 0.5, mid[1] - 40), (mid[0] + 0.5, mid[1] - 40), (mid[0] + 0.5, mid[1] + 40),
            (mid[0] - 0.5, mid[1] + 40)]
    zones = [{"id": "thin-disc", "shape": "circle", "center": centre.tolist(), "radius": 6, "impassable": True},
             {"id": "thin-wall", "shape": "polygon", "points": [list(p) for p in wall], "impassable": True}]
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": zones}).status_code == 200
    try:
        shapes = Point(*centre).buffer(6, quad_segs=512).union(Polygon(wall))
        after = candidates(client)
        crossing = [c for c in after if not clear(c["waypoints"], shapes)]
        assert crossing, "no candidate touches the zones: the test would prove nothing"
        for c in after:
            assert c["valid"] == clear(c["waypoints"], shapes), c
            scored = client.post("/v1/paths/score", json={"domain": "prisoner_escape", "waypoints": c["waypoints"]})
            assert scored.json()["valid"] == c["valid"]
            if not c["valid"] and clear(c["waypoints"], None):  # invalid by a zone alone: score names it
                assert scored.json()["violation"]["kind"] == "impassable_zone"
                assert scored.json()["violation"]["zone"] in {"thin-disc", "thin-wall"}
        assert clear(after[0]["waypoints"], shapes) or not after[0]["valid"]
    finally:
        assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}).status_code == 200


def test_the_score_names_a_zone_that_a_path_only_grazes(client: TestClient) -> None:
    zone = {"id": "edge", "shape": "polygon", "points": [[1000, 1000], [1100, 1000], [1100, 1100], [1000, 1100]],
            "impassable": True}
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": [zone]}).status_code == 200
    try:
        along = {"domain": "prisoner_escape", "waypoints": [[900, 1000], [1200, 1000]]}  # on its lower edge
        s = client.post("/v1/paths/score", json=along).json()
        assert not s["valid"] and s["violation"]["kind"] == "impassable_zone" and s["violation"]["zone"] == "edge"
        assert s["zones"] == [{"zone": "edge", "impassable": True, "length": 100.0}]  # the closed zone's edge
        top = {"domain": "prisoner_escape", "waypoints": [[900, 1100], [1200, 1100]]}
        assert client.post("/v1/paths/score", json=top).json()["zones"][0]["length"] == 100.0
        below = {"domain": "prisoner_escape", "waypoints": [[900, 999.99], [1200, 999.99]]}
        assert client.post("/v1/paths/score", json=below).json()["valid"]
    finally:
        assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}).status_code == 200
