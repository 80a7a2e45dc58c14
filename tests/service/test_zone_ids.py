"""Zone ids are path segments: one rule with costmap ids (no dot-only ids), a zone's own ETag, and every id of
every route refused by name when it breaks its rule (the outage-and-hostile-clients issue, item 1)."""

from __future__ import annotations

import warnings

import httpx
import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from service.records import Costmap
from service.schemas.costmap import Zone

from .common import DEFAULT, make_client

DISC = {"shape": "circle", "center": [1000, 1600], "radius": 100}


@pytest.fixture()
def scratch(client: TestClient) -> str:
    """A copy of the default costmap, deleted afterwards."""
    made = client.post(f"/v1/costmaps/{DEFAULT}/copy").json()["id"]
    yield made
    client.delete(f"/v1/costmaps/{made}")


def _field(r: httpx.Response) -> str:
    assert r.status_code == 422, (r.status_code, r.text[:300])
    return r.json()["error"]["field"]


@pytest.mark.parametrize("bad", [".", "..", "...", "a/b", "x" * 65, "zone one", "zöne"])
def test_a_zone_id_that_is_no_safe_path_segment_is_refused_and_nothing_changes(client: TestClient, scratch: str,
                                                                               bad: str) -> None:
    before = client.get(f"/v1/costmaps/{scratch}").json()
    assert _field(client.post(f"/v1/costmaps/{scratch}/zones", json={**DISC, "id": bad})) == "id"
    assert _field(client.put(f"/v1/costmaps/{scratch}/zones", json={"zones": [{**DISC, "id": bad}]})) == \
        "zones.0.id"
    after = client.get(f"/v1/costmaps/{scratch}").json()
    assert after["version"] == before["version"] and after["zones"] == before["zones"]


def test_a_zone_has_its_own_etag_and_a_delete_takes_only_that(client: TestClient, scratch: str) -> None:
    r = client.post(f"/v1/costmaps/{scratch}/zones", json={**DISC, "id": "roadblock.2"})
    assert r.status_code == 201
    costmap_etag = r.headers["ETag"]
    (zone,) = r.json()["zones"]
    assert zone["etag"].startswith('"zone-') and zone["etag"] != costmap_etag
    got = client.get(r.headers["Location"])  # the Location of a new zone is a route now
    assert got.status_code == 200 and got.headers["ETag"] == zone["etag"] and got.json() == zone
    # the costmap's ETag does not delete a zone, nor does a zone's ETag delete its costmap
    refused = client.delete(f"/v1/costmaps/{scratch}/zones/roadblock.2", headers={"If-Match": costmap_etag})
    assert refused.status_code == 412 and "zone's own" in refused.json()["error"]["message"]
    assert client.delete(f"/v1/costmaps/{scratch}", headers={"If-Match": zone["etag"]}).status_code == 412
    assert client.get(f"/v1/costmaps/{scratch}").status_code == 200
    done = client.delete(f"/v1/costmaps/{scratch}/zones/roadblock.2", headers={"If-Match": zone["etag"]})
    assert done.status_code == 200 and done.json()["zones"] == []
    assert client.get(f"/v1/costmaps/{scratch}/zones/roadblock.2").status_code == 404


def test_a_zone_stored_with_a_dot_only_id_before_the_rule_still_reads_and_can_be_dropped(tmp_path) -> None:
    with make_client(tmp_path) as c:
        store = c.app.state.services.store
        cm = store.get_costmap(DEFAULT)
        assert cm is not None
        legacy = Zone.model_validate({**DISC, "id": "..", "active": True}, context={"stored": True})
        store.put_costmap(Costmap(cm.id, cm.domain, cm.grid, cm.resolution, cm.version + 1, cm.source, [legacy]))
        info = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert [z["id"] for z in info["zones"]] == [".."]
        dropped = c.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}, headers={"If-Match": info["etag"]})
        assert dropped.status_code == 200 and dropped.json()["zones"] == []


# Values that no URL normaliser rewrites (so they reach the route as sent) and that break every id's rule.
BAD_IDS = ["...", "x" * 65, "a b", "A" * 32]


def _routes(client: TestClient) -> list[tuple[str, str, str]]:
    """(method, path template, path parameter) for every id parameter of every route."""
    doc = client.get("/openapi.json").json()
    out = []
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for p in op.get("parameters", []):
                if p["in"] == "path" and p["name"] != "name":
                    out.append((method.upper(), path, p["name"]))
    return out


GOOD = {"costmap_id": DEFAULT, "zone_id": "z", "report_id": "r", "plan_id": "0" * 32, "episode_id": "0" * 32,
        "evaluation_id": "0" * 32, "index": "0", "fit_id": "0" * 32}


def test_every_id_of_every_route_is_refused_by_name(client: TestClient) -> None:
    routes = _routes(client)
    assert {p for _, _, p in routes} == set(GOOD)  # a new kind of id needs a rule and this test
    assert len(routes) >= 15
    for method, template, param in routes:
        for bad in BAD_IDS:
            if param in ("costmap_id", "zone_id", "report_id") and bad == "A" * 32:
                continue  # 32 capitals are a valid costmap, zone or report id (and a bad plan or episode id)
            url = template.format(**{**GOOD, param: httpx.URL(path="/" + bad).raw_path.decode()[1:]})
            r = client.request(method, url, json={} if method in ("POST", "PUT") else None)
            assert _field(r) == param, (method, template, bad)


def test_the_client_never_sends_a_dot_segment() -> None:
    from clients import PlannerClient

    # nothing listens on port 9: a request would raise httpx's ConnectError, not the client's own ValueError
    with PlannerClient("http://127.0.0.1:9", retries=0) as c:
        for ident in (".", ".."):
            with pytest.raises(ValueError, match="path segment"):
                c.delete_zone("m", ident)
            with pytest.raises(ValueError, match="path segment"):
                c.delete_costmap(ident)
