"""``service.app``: the API key and body limit, persistence across restarts, two apps on one store."""

from __future__ import annotations

import numpy as np

import sim

from .common import DEFAULT, PLAN, make_client
from .common import episode_path as _episode


def test_api_key_and_body_limit(tmp_path) -> None:
    with make_client(tmp_path, api_key="s3cret-s3cret-s3cret", max_body_bytes=4096) as c:
        assert c.post("/v1/plan", json=PLAN).status_code == 401
        assert c.post("/v1/plan", json=PLAN, headers={"X-API-Key": "wrong"}).status_code == 403
        assert c.post("/v1/plan", json=PLAN, headers={"X-API-Key": "s3cret-s3cret-s3cret"}).status_code == 200
        assert c.get(f"/v1/costmaps/{DEFAULT}").status_code == 200  # reads stay open
        big = c.put("/v1/costmaps/x?domain=prisoner_escape", content=b"0" * 10_000,
                    headers={"content-type": "application/json", "X-API-Key": "s3cret-s3cret-s3cret"})
        assert big.status_code == 413 and big.json()["error"]["code"] == "body_too_large"


def test_everything_acknowledged_survives_a_restart(tmp_path) -> None:
    with make_client(tmp_path) as c:
        r = c.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": "keep", "shape": "circle", "center": [900, 900],
                                                          "radius": 100, "cost": 0.7})
        version = r.json()["version"]
        plan = c.post("/v1/plan", json=PLAN).json()
        ep = c.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan["plan_id"]}).json()
    with make_client(tmp_path) as c:  # a new process would see the same file
        cm = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert cm["version"] == version and [z["id"] for z in cm["zones"]] == ["keep"]
        assert c.get(f"/v1/episodes/{ep['episode_id']}").json()["waypoints"] == plan["best"]["waypoints"]
        assert c.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan["plan_id"]}).status_code == 201


def test_two_workers_sharing_the_store_stay_consistent(tmp_path) -> None:
    """DRP_WORKERS > 1 runs several apps on one SQLite file: a write through one is what the other serves next."""
    with make_client(tmp_path) as a, make_client(tmp_path) as b:
        info = a.get(f"/v1/costmaps/{DEFAULT}").json()
        r = a.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": "z", "shape": "circle", "center": [1000, 1600],
                                                          "radius": 300}, headers={"If-Match": info["etag"]})
        assert r.status_code == 201
        assert b.post("/v1/plan", json=PLAN).json()["costmap_version"] == info["version"] + 1
        stale = b.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": "y", "shape": "circle", "center": [900, 1600],
                                                              "radius": 100}, headers={"If-Match": info["etag"]})
        assert stale.status_code == 412  # b knows the version a wrote
        env = sim.make("prisoner_escape")
        obs, info_ = env.reset(seed=9)
        path = np.stack([np.linspace(info_["evader_position"][0], 323, 10),
                         np.linspace(info_["evader_position"][1], 1623, 10)], axis=1).round().tolist()
        eid = a.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
        for k in range(6):  # alternate the workers, as a load balancer would
            body = (a if k % 2 else b).post(f"/v1/episodes/{eid}/step", json={"observation": obs.tolist()}).json()
            assert body["step"] == k + 1
            obs, *_ = env.step(np.array([body["action"]["speed"], body["action"]["heading"]]))


def test_a_streamed_body_past_the_limit_is_a_413_on_every_json_route(tmp_path) -> None:
    """A chunked body declares no length: the limit is met while it streams in, and every route answers that
    with the 413, as it does for a declared length (FastAPI turned it into a 400 on the routes it parses)."""
    _, path = _episode()
    with make_client(tmp_path, max_body_bytes=4096) as c:
        ep = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
        routes = [("post", f"/v1/costmaps/{DEFAULT}/copy"), ("put", f"/v1/costmaps/{DEFAULT}/zones"),
                  ("post", "/v1/episodes"), ("post", "/v1/paths/score"), ("post", "/v1/plan"),
                  ("post", f"/v1/episodes/{ep}/step"), ("put", f"/v1/episodes/{ep}/plan")]
        for method, url in routes:
            chunks = (b'{"pad": "' + b"x" * 1000 + b'"' if i == 0 else b"x" * 1000 for i in range(8))
            r = c.request(method.upper(), url, content=chunks, headers={"content-type": "application/json"})
            assert (r.status_code, r.json()["error"]["code"]) == (413, "body_too_large"), url


def test_json_routes_refuse_a_body_that_says_it_is_not_json_and_slashes_do_not_redirect(client) -> None:
    for url, body in ((f"/v1/costmaps/{DEFAULT}/copy", b'{"id": "x"}'),
                      ("/v1/episodes", b'{"domain": "prisoner_escape", "waypoints": []}'),
                      (f"/v1/costmaps/{DEFAULT}/zones", b"[]"), ("/v1/plan", b"{}")):
        method = "PUT" if url.endswith("zones") else "POST"
        r = client.request(method, url, content=body, headers={"content-type": "text/plain"})
        assert (r.status_code, r.json()["error"]["field"]) == (422, "Content-Type"), url
    r = client.get(f"/v1/costmaps/{DEFAULT}/", follow_redirects=False)
    assert r.status_code == 404 and "location" not in r.headers
