"""/v1/costmaps (``service.costmaps``): uploads in every format, zones with ETags and expiry, the installed
default."""

from __future__ import annotations

import dataclasses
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
from models.hazard import hazard_path

from .common import DEFAULT, PLAN, make_client


def _npy_of_shape(shape: str) -> bytes:
    """A .npy file whose header says this shape (numpy's parser takes any literal there), with 4 bytes of data."""
    header = f"{{'descr': '<u1', 'fortran_order': False, 'shape': {shape}, }}".encode()
    header += b" " * (-(10 + len(header) + 1) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + b"\x00" * 4


def test_costmap_upload_formats_and_errors(client: TestClient) -> None:
    grid = np.zeros((243, 243))
    grid[100:120, 100:120] = 0.5
    buf = io.BytesIO()
    np.save(buf, grid)
    r = client.put("/v1/costmaps/mine?domain=prisoner_escape", content=buf.getvalue(),
                   headers={"content-type": "application/x-npy"})
    assert r.status_code == 201 and r.json()["version"] == 1 and r.headers["ETag"] == '"mine-v1"'
    png = cv2.imencode(".png", (grid * 255).astype(np.uint8))[1].tobytes()
    r = client.put("/v1/costmaps/mine?domain=prisoner_escape", content=png, headers={"content-type": "image/png"})
    assert r.status_code == 200 and r.json()["version"] == 2
    r = client.put("/v1/costmaps/small?domain=prisoner_escape&resolution=100", content=json.dumps(
        {"grid": np.full((25, 25), 0.1).tolist()}), headers={"content-type": "application/json"})
    assert r.status_code == 201 and r.json()["resolution"] == 100
    bad = [("text/plain", b"x", "bad_content_type"), ("application/json", json.dumps([[2.0]]).encode(), "bad_grid"),
           ("application/json", json.dumps({"grid": [[[0.1]]]}).encode(), "bad_grid"),
           ("application/x-npy", b"not an array", "bad_grid"), ("application/x-npy", _npy_of_shape("(True, True)"),
                                                                   "bad_grid")]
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
    ring = np.arange(100) * 2 * np.pi / 100
    poly = {"shape": "polygon", "points": np.stack([1000 + 300 * np.cos(ring), 1000 + 300 * np.sin(ring)], 1).tolist()}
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
    from service.store import SqliteStore

    store = SqliteStore(tmp_path / "service.sqlite3")  # a store from before the learned costmap was shipped
    zone = Zone(id="keep", shape="circle", center=(1000, 1600), radius=100)
    store.put_costmap(Costmap(DEFAULT, "prisoner_escape", np.zeros((243, 243)), 10.0, source="obstacle-only old",
                              zones=[zone]))
    store.close()
    with make_client(tmp_path) as c:
        info = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert hazard_path("prisoner_escape").exists()  # shipped: it replaces the old obstacle-only grid
        assert info["source"].startswith("hazard: ") and info["measure"] == "hazard" and info["version"] == 2
        assert [z["id"] for z in info["zones"]] == ["keep"]
        paper = c.get("/v1/costmaps/prisoner_escape-paper").json()  # the paper's costmap, served beside it
        assert costmap_path("prisoner_escape").exists() and paper["source"].startswith("learned")
        assert paper["measure"] == "risk" and not paper["default"]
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
        assert copy["measure"] == "hazard"  # and the reading of the grid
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


def test_the_costmap_picture_draws_zones_the_plan_a_legend_and_a_colour_bar(tmp_path) -> None:
    def decode(r) -> np.ndarray:
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        return cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]

    def share(img: np.ndarray, colour: tuple[int, int, int]) -> int:
        return int((np.abs(img.astype(int) - colour).sum(axis=2) < 30).sum())

    with make_client(tmp_path) as c:
        c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "pic"})
        c.post("/v1/costmaps/pic/zones", json={"shape": "circle", "center": [1400, 1950], "radius": 250,
                                               "impassable": True, "label": "roadblock"})
        bare = decode(c.get("/v1/costmaps/pic/image.png"))
        plan = c.post("/v1/plan", json={**PLAN, "costmap_id": "pic", "planner": "diffusion"}).json()
        drawn = decode(c.get(f"/v1/costmaps/pic/image.png?plan_id={plan['plan_id']}"))
    assert bare.shape == drawn.shape == (800, 800 + 260, 3)  # the map, and the legend panel beside it
    scale = 800 / 2428
    east = (int(round((1400 + 250) * scale)), int(round((2427 - 1950) * scale)))  # the zone's east edge
    assert share(bare[east[1] - 2:east[1] + 3, east[0] - 2:east[0] + 3], (230, 30, 30)) > 0  # outlined in red
    assert share(bare[:, :800], (0, 220, 230)) == 0 and share(drawn[:, :800], (0, 220, 230)) > 500  # the path
    sx, sy = (int(round(v * scale)) for v in (2300, 2427 - 2200))
    assert share(drawn[sy - 2:sy + 3, sx - 2:sx + 3], (255, 255, 255)) > 0  # the start's white dot
    panel = drawn[:, 800:]
    assert share(panel, (245, 245, 240)) > 0.5 * panel.shape[0] * panel.shape[1]  # a paper-coloured legend
    assert share(panel[:200], (0, 220, 230)) > 20 and share(bare[:, 800:200 + 800], (0, 220, 230)) == 0
    bar = panel[:, 14:40]
    top = cv2.applyColorMap(np.array([[255]], np.uint8), cv2.COLORMAP_INFERNO)[0, 0, ::-1]
    bottom = cv2.applyColorMap(np.array([[0]], np.uint8), cv2.COLORMAP_INFERNO)[0, 0, ::-1]
    assert share(bar, tuple(int(v) for v in top)) > 0 and share(bar, tuple(int(v) for v in bottom)) > 0


def test_a_costmap_keeps_its_domain_and_ids_are_never_dots_alone(tmp_path) -> None:
    with make_client(tmp_path) as c:
        moved = c.put("/v1/costmaps/harbour-default?domain=prisoner_escape", json=[[0.1]])
        assert moved.status_code == 409 and moved.json()["error"] == {
            "code": "costmap_domain", "field": "domain", "message": moved.json()["error"]["message"]}
        assert c.get("/v1/costmaps/harbour-default").json()["domain"] == "harbour"  # untouched
        for dots in (".", ".."):
            r = c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": dots})
            assert r.status_code == 422 and r.json()["error"]["field"] == "id", dots
            assert c.put(f"/v1/costmaps/{'%2e' * len(dots)}?domain=prisoner_escape", json=[[0.1]]).status_code == 422
        assert c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": ".a."}).status_code == 201  # dots among others


def test_if_match_compares_strongly_takes_lists_and_star_needs_an_existing_costmap(tmp_path) -> None:
    zone = {"shape": "circle", "center": [1000, 1600], "radius": 300}
    with make_client(tmp_path) as c:
        etag = c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "im"}).headers["etag"]  # "im-v1"
        weak = c.put("/v1/costmaps/im/zones", json=[zone], headers={"If-Match": f"W/{etag}"})
        assert weak.status_code == 412 and "weak" in weak.json()["error"]["message"]
        listed = c.put("/v1/costmaps/im/zones", json=[zone], headers={"If-Match": f'"im-v7", {etag}'})
        assert listed.status_code == 200 and listed.json()["version"] == 2
        stale = c.put("/v1/costmaps/im/zones", json=[], headers={"If-Match": f'"other-v2", {etag}'})
        assert stale.status_code == 412 and stale.json()["error"]["field"] == "If-Match"
        star = c.put("/v1/costmaps/nothing-yet?domain=prisoner_escape", json=[[0.1]], headers={"If-Match": "*"})
        assert star.status_code == 412 and c.get("/v1/costmaps/nothing-yet").status_code == 404
        assert c.delete("/v1/costmaps/im", headers={"If-Match": 'W/"im-v2"'}).status_code == 412
        assert c.delete("/v1/costmaps/im", headers={"If-Match": "*"}).status_code == 204


def test_a_zone_with_fields_of_the_other_shape_or_no_area_is_refused(client: TestClient) -> None:
    cases = [({"shape": "circle", "center": [900, 900], "radius": 50, "points": [[0, 0], [9, 0], [0, 9]]},
              "points"),
             ({"shape": "polygon", "points": [[0, 0], [90, 0], [0, 90]], "radius": 5}, "radius"),
             ({"shape": "polygon", "points": [[0, 0], [90, 0], [0, 90]], "center": [1, 1]}, "center"),
             ({"shape": "polygon", "points": [[0, 0], [0, 0], [0, 0]]}, "points"),
             ({"shape": "polygon", "points": [[0, 0], [50, 50], [100, 100]]}, "points")]
    for zone, field in cases:
        r = client.post(f"/v1/costmaps/{DEFAULT}/zones", json=zone)
        assert (r.status_code, r.json()["error"]["field"]) == (422, field), zone
    assert client.get(f"/v1/costmaps/{DEFAULT}").json()["zones"] == []


def test_a_resolution_past_its_bounds_or_a_radius_past_the_map_is_a_422(client: TestClient) -> None:
    for resolution in ("5e-324", "1e-310", "0.0001", "1e7"):  # 5e-324 made the map's width in pixels infinite
        r = client.put("/v1/costmaps/tiny", params={"domain": "prisoner_escape", "resolution": resolution},
                       json=[[0.5]])
        assert (r.status_code, r.json()["error"]["field"]) == (422, "resolution"), resolution
    r = client.post(f"/v1/costmaps/{DEFAULT}/zones", json={"shape": "circle", "center": [1000, 1000], "radius": 1e300})
    assert (r.status_code, r.json()["error"]["field"]) == (422, "zone.radius")
    assert client.get(f"/v1/costmaps/{DEFAULT}").json()["zones"] == []


def test_a_stored_zone_far_wider_than_the_map_still_draws(tmp_path) -> None:
    # stored before the radius had a bound: OpenCV took its pixel radius as a C int, and every image was a 500
    with make_client(tmp_path) as c:
        store = c.app.state.services.store
        from service.schemas.costmap import Zone

        zone = Zone(id="wide", shape="circle", center=(1000, 1000), radius=1e300)
        store.update_costmap(DEFAULT, lambda cm: dataclasses.replace(cm, zones=[zone]))
        assert c.get(f"/v1/costmaps/{DEFAULT}").json()["zones"][0]["radius"] == 1e300
        png = c.get(f"/v1/costmaps/{DEFAULT}/image.png")
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"



def test_pixels_kept_per_upload_resolution_stay_within_their_budget(client: TestClient) -> None:
    # keyed by a resolution that uploads choose: a plain dict grew by a grid's pixels with every new one
    from service.served_models import PIXEL_CACHE_BYTES

    dom = client.app.state.services.served.domain("prisoner_escape")
    shape = (2048, 2048)  # 4 MiB of pixels each
    first = dom.obstacle_pixels(shape, 1.2).copy()
    for k in range(1, 24):
        dom.obstacle_pixels(shape, 1.2 + k * 1e-4)
        dom.route_blocked(shape, 1.2 + k * 1e-4)
    assert dom._obstacles.nbytes <= PIXEL_CACHE_BYTES and dom._blocked.nbytes <= PIXEL_CACHE_BYTES
    assert 0 < len(dom._obstacles) < 24
    assert np.array_equal(dom.obstacle_pixels(shape, 1.2), first)  # computed again after it went: the same pixels


def test_a_bow_tie_zone_is_refused_naming_where_it_crosses(client: TestClient) -> None:
    for points, message in (([[0, 0], [100, 100], [100, 0], [0, 100]], "vertex 0 meets the edge from vertex 2 at "
                                                                          "(50, 50)"),
                            ([[0, 0], [100, 0], [100, 100], [50, 0], [0, 100]], "at (50, 0)")):
        r = client.post(f"/v1/costmaps/{DEFAULT}/zones", json={"shape": "polygon", "points": points})
        assert r.status_code == 422 and r.json()["error"]["field"] == "points"
        assert "crosses itself" in r.json()["error"]["message"] and message in r.json()["error"]["message"]
    assert client.get(f"/v1/costmaps/{DEFAULT}").json()["zones"] == []


def test_if_none_match_gets_a_304_while_the_etag_is_current(client: TestClient) -> None:
    r = client.get(f"/v1/costmaps/{DEFAULT}")
    etag = r.headers["etag"]
    same = client.get(f"/v1/costmaps/{DEFAULT}", headers={"If-None-Match": f'W/{etag}, "other"'})
    assert same.status_code == 304 and same.content == b"" and same.headers["etag"] == etag
    assert client.get(f"/v1/costmaps/{DEFAULT}", headers={"If-None-Match": '"other"'}).status_code == 200
    zone = client.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": "cached", "shape": "circle",
                                                             "center": [900, 900], "radius": 30})
    assert client.get(f"/v1/costmaps/{DEFAULT}", headers={"If-None-Match": etag}).status_code == 200  # changed
    zone_etag = client.get(zone.headers["location"]).headers["etag"]
    assert client.get(zone.headers["location"], headers={"If-None-Match": zone_etag}).status_code == 304
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}).status_code == 200


def test_the_heat_layer_leaves_obstacles_and_land_to_the_terrain(client) -> None:
    """A grid holds 1 on land and obstacles, which the colour map would draw as the greatest risk: the heat layer
    leaves those pixels clear (Narco's land, Prisoner's mountain), and draws the sea's and the fields' values."""
    for domain in ("narco_interdiction", "prisoner_escape"):
        dom = client.app.state.services.served.domain(domain)
        info = client.get(f"/v1/costmaps/{domain}-default").json()
        png = client.get(f"/v1/costmaps/{domain}-default/heat.png")
        assert png.status_code == 200
        rgba = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert rgba.shape == (info["rows"], info["cols"], 4)
        blocked = dom.obstacle_pixels(rgba.shape[:2], info["resolution"])
        assert blocked.sum() > 100, domain  # there is land (a mountain) to leave clear
        assert (rgba[blocked, 3] == 0).all()
        assert (rgba[~blocked, 3] > 0).mean() > 0.3  # and the rest is drawn
