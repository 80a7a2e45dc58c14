"""/v1/costmaps (``service.costmaps``): uploads in every format, zones with ETags and expiry, the installed
default."""

from __future__ import annotations

import io
import itertools
import json
import time
import warnings
from datetime import UTC, datetime, timedelta

import cv2
import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from models.costmap import costmap_path

from .common import DEFAULT, PLAN, make_client


def test_costmap_upload_formats_and_errors(client: TestClient) -> None:
    grid = np.zeros((243, 243))
    grid[100:120, 100:120] = 0.5
    buf = io.BytesIO()
    np.save(buf, grid)
    r = client.put("/v1/costmaps/mine?domain=prisoner_escape", content=buf.getvalue(),
                   headers={"content-type": "application/x-npy"})
    assert r.status_code == 200 and r.json()["version"] == 1 and r.headers["ETag"] == '"mine-v1"'
    png = cv2.imencode(".png", (grid * 255).astype(np.uint8))[1].tobytes()
    r = client.put("/v1/costmaps/mine?domain=prisoner_escape", content=png, headers={"content-type": "image/png"})
    assert r.status_code == 200 and r.json()["version"] == 2
    r = client.put("/v1/costmaps/small?domain=prisoner_escape&resolution=100", content=json.dumps(
        {"grid": np.full((25, 25), 0.1).tolist()}), headers={"content-type": "application/json"})
    assert r.status_code == 200 and r.json()["resolution"] == 100
    bad = [("text/plain", b"x", "bad_content_type"), ("application/json", json.dumps([[2.0]]).encode(), "bad_grid"),
           ("application/json", json.dumps({"grid": [[[0.1]]]}).encode(), "bad_grid"),
           ("application/x-npy", b"not an array", "bad_grid")]
    for ctype, body, code in bad:
        r = client.put("/v1/costmaps/mine?domain=prisoner_escape", content=body, headers={"content-type": ctype})
        assert r.status_code == 422 and r.json()["error"]["code"] == code, (ctype, r.json())
    assert client.get("/v1/costmaps/mine").json()["version"] == 2
    r = client.put("/v1/costmaps/mine?domain=prisoner_escape&resolution=10", content=json.dumps([[0.1] * 10] * 10),
                   headers={"content-type": "application/json"})
    assert r.status_code == 422 and "does not cover" in r.json()["error"]["message"]
    ids = [c["id"] for c in client.get("/v1/costmaps").json()]
    assert {DEFAULT, "narco_interdiction-default", "mine", "small"} <= set(ids)
    assert client.get("/v1/costmaps/nope").status_code == 404


def test_zone_etags_expiry_and_selection(client: TestClient) -> None:
    cm = client.get(f"/v1/costmaps/{DEFAULT}")
    etag = cm.headers["ETag"]
    base = client.post("/v1/plan", json={**PLAN, "num_samples": 30}).json()
    best = np.array(base["best"]["waypoints"])
    mid = best[5]
    zone = {"id": "block", "shape": "circle", "center": mid.tolist(), "radius": 150, "impassable": True}
    r = client.post(f"/v1/costmaps/{DEFAULT}/zones", json=zone, headers={"If-Match": etag})
    assert r.status_code == 201 and r.headers["ETag"] != etag
    new_etag = r.headers["ETag"]
    # A stale ETag is refused and changes nothing.
    stale = client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}, headers={"If-Match": etag})
    assert stale.status_code == 412 and stale.json()["error"]["code"] == "etag_mismatch"
    assert [z["id"] for z in client.get(f"/v1/costmaps/{DEFAULT}").json()["zones"]] == ["block"]
    # The zone across the chosen path changes the selection: the new best keeps out of it.
    after = client.post("/v1/plan", json={**PLAN, "num_samples": 30}).json()
    assert after["costmap_version"] == base["costmap_version"] + 1
    path = np.array(after["best"]["waypoints"])
    dense = np.concatenate([np.linspace(a, b, 12) for a, b in itertools.pairwise(path)])
    assert np.hypot(*(dense - mid).T).min() > 140 and not np.array_equal(path, best)
    # Duplicate ids, vertex caps and bad shapes.
    assert client.post(f"/v1/costmaps/{DEFAULT}/zones", json=zone).status_code == 409
    poly = {"shape": "polygon", "points": [[i, i * 2] for i in range(100)]}
    assert client.post(f"/v1/costmaps/{DEFAULT}/zones", json=poly).json()["error"]["code"] == "too_many_vertices"
    r = client.post(f"/v1/costmaps/{DEFAULT}/zones", json={"shape": "circle", "radius": 3})
    assert r.status_code == 422 and "center" in r.json()["error"]["message"]
    # Expiry: a zone whose time has passed no longer counts (one that has already passed is refused on writes).
    soon = datetime.now(UTC) + timedelta(seconds=2)
    r = client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": [{**zone, "expires_at": soon.isoformat()}]},
                   headers={"If-Match": new_etag})
    assert r.status_code == 200 and r.json()["zones"][0]["active"] is True
    while datetime.now(UTC) <= soon + timedelta(milliseconds=50):  # waits for the moment, asserts no duration
        time.sleep(0.05)
    live = [z["id"] for z in client.get(f"/v1/costmaps/{DEFAULT}").json()["zones"] if z["active"]]
    assert "block" not in live
    assert client.post("/v1/plan", json={**PLAN, "num_samples": 30}).json()["best"] == base["best"]
    # Delete.
    r = client.delete(f"/v1/costmaps/{DEFAULT}/zones/block")
    assert r.status_code == 200 and r.json()["zones"] == []
    assert client.delete(f"/v1/costmaps/{DEFAULT}/zones/block").status_code == 404
    img = client.get(f"/v1/costmaps/{DEFAULT}/image.png", params={"plan_id": after["plan_id"]})
    assert img.status_code == 200 and img.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_new_default_costmap_replaces_the_stored_one_and_keeps_the_zones(tmp_path) -> None:
    from service.records import Costmap
    from service.schemas.costmap import Zone
    from service.store import Store

    store = Store(tmp_path / "service.sqlite3")  # a store from before the learned costmap was shipped
    zone = Zone(id="keep", shape="circle", center=(1000, 1600), radius=100)
    store.put_costmap(Costmap(DEFAULT, "prisoner_escape", np.zeros((243, 243)), 10.0, source="obstacle-only old",
                              zones=[zone]))
    store.close()
    with make_client(tmp_path) as c:
        info = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert costmap_path("prisoner_escape").exists()  # shipped: it replaces the old obstacle-only grid
        assert info["source"].startswith("learned") and info["version"] == 2
        assert [z["id"] for z in info["zones"]] == ["keep"]
    with make_client(tmp_path) as c:  # an unchanged checkpoint is not a new version
        assert c.get(f"/v1/costmaps/{DEFAULT}").json()["version"] == 2


def test_a_scratch_copy_takes_zones_without_touching_the_default_and_deletes(tmp_path) -> None:
    zone = {"shape": "circle", "center": [1000, 1600], "radius": 300, "cost": 0.9, "label": "patrol"}
    with make_client(tmp_path) as c:
        c.post(f"/v1/costmaps/{DEFAULT}/zones", json={**zone, "id": "shared"})
        made = c.post(f"/v1/costmaps/{DEFAULT}/copy")
        assert made.status_code == 201 and made.headers["location"] == f"/v1/costmaps/{made.json()['id']}"
        copy = made.json()
        assert copy["id"].startswith(f"{DEFAULT}-copy-") and not copy["default"]
        assert [z["id"] for z in copy["zones"]] == ["shared"]  # the zones come along
        cid = copy["id"]
        assert c.put(f"/v1/costmaps/{cid}/zones", json=[zone]).status_code == 200  # a bare list is a zone list
        assert len(c.get(f"/v1/costmaps/{cid}").json()["zones"]) == 1
        assert [z["id"] for z in c.get(f"/v1/costmaps/{DEFAULT}").json()["zones"]] == ["shared"]  # untouched
        plan = c.post("/v1/plan", json={**PLAN, "costmap_id": cid, "num_samples": 6}).json()
        assert plan["costmap_id"] == cid

        named = c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "mine"})
        assert named.status_code == 201 and named.json()["id"] == "mine"
        again = c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "mine"})
        assert again.status_code == 409 and again.json()["error"]["field"] == "id"
        assert c.post("/v1/costmaps/nothing/copy").status_code == 404
        assert c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "bad id"}).json()["error"]["field"] == "id"

        refused = c.delete(f"/v1/costmaps/{DEFAULT}")
        assert refused.status_code == 409 and refused.json()["error"]["code"] == "default_costmap"
        etag = c.get("/v1/costmaps/mine").headers["etag"]
        assert c.delete("/v1/costmaps/mine", headers={"If-Match": '"mine-v7"'}).status_code == 412
        assert c.delete("/v1/costmaps/mine", headers={"If-Match": etag}).status_code == 204
        assert c.get("/v1/costmaps/mine").status_code == 404
        assert c.delete("/v1/costmaps/mine").status_code == 404
        # a new costmap of the deleted one's id starts past its versions: its old ETag never matches the new one
        again = c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "mine"}).json()
        assert again["version"] == 2 and again["etag"] != etag
        assert c.delete(f"/v1/costmaps/{cid}").status_code == 204
        assert [m["id"] for m in c.get("/v1/costmaps").json()].count(cid) == 0
