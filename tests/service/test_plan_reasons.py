"""``POST /v1/plan`` says why it cannot plan when impassable zones are in the way (``service.costmaps.zones_cut``)."""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Iterator

import numpy as np
import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from .common import DEFAULT, PLAN, make_client


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with make_client(tmp_path_factory.mktemp("reasons"), domains=("prisoner_escape",), bundles_dir=None) as c:
        yield c


def _zones(client: TestClient, *zones: dict) -> None:
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": list(zones)}).status_code == 200


def test_a_start_inside_an_impassable_zone_is_named(client: TestClient) -> None:
    _zones(client, {"id": "checkpoint", "shape": "circle", "center": [2300, 2200], "radius": 60, "impassable": True})
    r = client.post("/v1/plan", json=PLAN)
    assert r.status_code == 422
    assert r.json()["error"] == {"code": "start_in_zone", "field": "start",
                                 "message": "start (2300, 2200) lies inside the impassable zone 'checkpoint'"}


def test_zones_that_cut_every_route_are_named_before_sampling(client: TestClient) -> None:
    wall = {"id": "wall", "shape": "polygon", "impassable": True,
            "points": [[1900, 0], [2000, 0], [2000, 2427], [1900, 2427]]}  # north to south: east cut from west
    _zones(client, wall)
    r = client.post("/v1/plan", json=PLAN)
    assert r.status_code == 422
    assert r.json()["error"]["code"] == "no_route" and "'wall'" in r.json()["error"]["message"]
    gap = {**wall, "points": [[1900, 0], [2000, 0], [2000, 2200], [1900, 2200]]}  # open at the north end
    _zones(client, gap)
    r = client.post("/v1/plan", json=PLAN)
    assert r.status_code == 200, r.json()  # the classical planner finds the gap when no sample does
    wp = np.array(r.json()["best"]["waypoints"])
    k = int(np.argmax(wp[:, 0] < 1950))  # the first waypoint west of the wall's middle
    crossing = wp[k - 1, 1] + (wp[k, 1] - wp[k - 1, 1]) * (1950 - wp[k - 1, 0]) / (wp[k, 0] - wp[k - 1, 0])
    assert crossing > 2190  # through the gap, north of the wall (its edge at 2200, the mask within a pixel)


def test_a_hideout_cut_off_by_zones_is_left_out_and_the_others_planned(client: TestClient) -> None:
    fence = {"id": "fence", "shape": "circle", "center": [323, 1623], "radius": 120, "impassable": True}
    _zones(client, fence)
    r = client.post("/v1/plan", json={**PLAN, "num_samples": 30})
    assert r.status_code == 200 and r.json()["best"]["hideout_index"] != 0
    only = client.post("/v1/plan", json={**PLAN, "hideouts": [[323, 1623]]})
    assert only.status_code == 422 and only.json()["error"]["code"] == "no_route"
    _zones(client)


def test_alternatives_really_differ_and_each_hideout_gets_its_best(client: TestClient) -> None:
    r = client.post("/v1/plan", json={**PLAN, "num_samples": 60, "alternatives": 4, "best_per_hideout": True,
                                      "return_candidates": True})
    assert r.status_code == 200, r.text
    body = r.json()
    alts = [np.asarray(a["waypoints"]) for a in body["alternatives"]]
    assert 2 <= len(alts) <= 4 and body["alternatives"][0] == body["best"]
    for i, j in itertools.combinations(range(len(alts)), 2):  # 5 % of 2428 cells, as documented
        assert np.linalg.norm(alts[i] - alts[j], axis=1).mean() >= 0.05 * 2428
    raw = [np.asarray(c["waypoints"]) for c in body["candidates"][:len(alts)]]  # the top raw samples do not
    assert min(np.linalg.norm(a - b, axis=1).mean() for a, b in itertools.combinations(raw, 2)) < 0.05 * 2428
    per = body["best_per_hideout"]
    assert len(per) == 3 and all(p is None or p["valid"] for p in per)
    valid = [c for c in body["candidates"] if c["valid"]]
    for h, p in enumerate(per):  # the cheapest valid candidate to that hideout
        mine = [c for c in valid if c["hideout_index"] == h]
        assert (p is None) == (not mine) and (p is None or p == mine[0])
    plain = client.post("/v1/plan", json=PLAN).json()
    assert plain["alternatives"] is None and plain["best_per_hideout"] is None
    for bad in ({"alternatives": 0}, {"alternatives": 11}, {"alternatives": "2"}, {"best_per_hideout": 1}):
        assert client.post("/v1/plan", json={**PLAN, **bad}).status_code == 422
