"""``POST /v1/plan`` says why it cannot plan when impassable zones are in the way (``service.costmaps.zones_cut``)."""

from __future__ import annotations

import warnings
from collections.abc import Iterator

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
    assert client.post("/v1/plan", json=PLAN).json()["error"]["code"] != "no_route"


def test_a_hideout_cut_off_by_zones_is_left_out_and_the_others_planned(client: TestClient) -> None:
    fence = {"id": "fence", "shape": "circle", "center": [323, 1623], "radius": 120, "impassable": True}
    _zones(client, fence)
    r = client.post("/v1/plan", json={**PLAN, "num_samples": 30})
    assert r.status_code == 200 and r.json()["best"]["hideout_index"] != 0
    only = client.post("/v1/plan", json={**PLAN, "hideouts": [[323, 1623]]})
    assert only.status_code == 422 and only.json()["error"]["code"] == "no_route"
    _zones(client)
