"""The planning service: every route's happy path and errors, ETags, zones, persistence, API key, limits."""

from __future__ import annotations

import io
import itertools
import json
import time
import warnings
from datetime import UTC, datetime, timedelta

import cv2
import numpy as np
import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

import sim
from models.costmap import costmap_path
from models.sac import actor_path, load_actor, policy_noise
from service.app import create_app
from service.config import Settings

PLAN = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "seed": 0}
DEFAULT = "prisoner_escape-default"


def _client(tmp_path, **kw) -> TestClient:
    return TestClient(create_app(Settings(data_dir=tmp_path, **kw)))


def _episode_path(seed: int = 9) -> tuple[list[float], list[list[float]]]:
    """An observation of a fresh episode, and a straight path from its evader to a hideout."""
    obs, info = sim.make("prisoner_escape").reset(seed=seed)
    p = info["evader_position"]
    return obs.tolist(), np.stack([np.linspace(p[0], 323, 10), np.linspace(p[1], 1623, 10)], axis=1).round().tolist()


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with _client(tmp_path_factory.mktemp("svc")) as c:
        yield c


def test_health_ready_models_metrics(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz").json()
    assert ready["ready"] and ready["models"] == ["narco_interdiction", "prisoner_escape"]
    models = client.get("/v1/models").json()
    diff = [m for m in models if m["kind"] == "diffusion"]
    assert {m["domain"] for m in diff} == {"prisoner_escape", "narco_interdiction"}
    assert all(len(m["sha256"]) == 64 and m["parameters"] > 100_000 and m["trained"] for m in diff)
    policies = {m["name"]: m for m in models if m["kind"] == "policy"}
    for view in ("global", "local"):  # the shipped SAC low level (both views are in models/checkpoints/)
        assert actor_path("prisoner_escape", view).exists()
        p = policies[f"prisoner_escape_policy_{view}"]
        assert p["trained"] and len(p["sha256"]) == 64 and p["parameters"] > 70_000
    narco = policies["narco_interdiction_policy_global"]  # none shipped: the labelled stand-in
    assert not narco["trained"] and "stand-in" in narco["summary"]["policy"]
    assert costmap_path("prisoner_escape").exists()  # the shipped learned costmap is the default one
    assert any(m["kind"] == "costmap" and m["domain"] == "prisoner_escape" for m in models)
    assert client.get(f"/v1/costmaps/{DEFAULT}").json()["source"].startswith("learned")
    client.post("/v1/plan", json=PLAN)
    text = client.get("/metrics").text
    assert 'drp_requests_total{method="POST",route="/v1/plan",status="200"}' in text
    assert "drp_batch_size_bucket" in text and "drp_queue_depth" in text


def test_plan_happy_path_and_determinism(client: TestClient) -> None:
    r = client.post("/v1/plan", json={**PLAN, "return_candidates": True, "num_samples": 30})
    assert r.status_code == 200
    body = r.json()
    assert body["costmap_id"] == DEFAULT and body["costmap_version"] >= 1
    cands = body["candidates"]
    assert len(cands) == 30 and body["best"] == cands[0]
    costs = [c["cost"] for c in cands if c["valid"]]
    assert costs == sorted(costs)
    best = body["best"]
    assert best["waypoints"][0] == [2300.0, 2200.0] and best["waypoints"][-1] == PLAN["hideouts"][best["hideout_index"]]
    assert set(body["timings"]) == {"sample_ms", "score_ms", "total_ms", "batch_size"}
    again = client.post("/v1/plan", json={**PLAN, "return_candidates": True, "num_samples": 30}).json()
    assert again["best"] == best and again["plan_id"] != body["plan_id"]


@pytest.mark.parametrize(("change", "code", "field"), [
    ({"start": [9000, 10]}, "off_map", "start"),
    ({"start": [1600, 1800]}, "in_obstacle", "start"),
    ({"hideouts": [[323, 1623], [-5, 3]]}, "off_map", "hideouts.1"),
    ({"num_samples": 100_000}, "too_many_samples", "num_samples"),
    ({"num_samples": 0}, "invalid_request", "num_samples"),
    ({"hideouts": []}, "invalid_request", "hideouts"),
    ({"domain": "mars"}, "unknown_domain", "domain"),
    ({"costmap_id": "narco_interdiction-default"}, "costmap_domain", "costmap_id"),
    ({"start": [1, 2, 3]}, "invalid_request", "start"),
])
def test_plan_validation_errors(client: TestClient, change, code, field) -> None:
    r = client.post("/v1/plan", json={**PLAN, **change})
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["code"] == code and (err["field"] or "").startswith(field)


def test_unknown_costmap_is_404(client: TestClient) -> None:
    r = client.post("/v1/plan", json={**PLAN, "costmap_id": "nope"})
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
    assert client.get("/v1/nothing-here").json()["error"]["code"] == "not_found"
    wrong = client.get("/v1/plan")
    assert wrong.status_code == 405 and wrong.json()["error"]["code"] == "method_not_allowed"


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


def test_served_episode_follows_the_plan(client: TestClient) -> None:
    env = sim.make("prisoner_escape", reward="rl")
    obs, info = env.reset(seed=1_000_001)
    start = info["evader_position"].tolist()
    hideouts = env.engine.state.hideouts[0].tolist()
    plan = client.post("/v1/plan", json={"domain": "prisoner_escape", "start": start, "hideouts": hideouts,
                                         "seed": 1}).json()
    ep = client.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan["plan_id"], "seed": 5})
    assert ep.status_code == 201 and ep.json()["seed"] == 5
    eid = ep.json()["episode_id"]
    # The same run in-process: the plan's path in the engine, the shipped actor with the same noise.
    twin = sim.make("prisoner_escape", reward="piece", action_mode="vector")
    twin.reset(seed=1_000_001, options={"waypoints": plan["best"]["waypoints"]})
    local = load_actor("prisoner_escape")  # shipped; the served policy of this episode
    index, done, t = [], False, 0
    while not done:
        r = client.post(f"/v1/episodes/{eid}/step", json={"observation": obs.tolist()})
        assert r.status_code == 200
        body = r.json()
        index.append(body["waypoint_index"])
        want = local.act(twin.engine.obs, policy_noise(np.array([5]), np.array([t])))[0]
        np.testing.assert_array_equal(body["action"]["vector"], want)  # the same bits, served or not
        twin.step(want)
        obs, _, term, trunc, info = env.step(np.array([body["action"]["speed"], body["action"]["heading"]]))
        done, t = term or trunc, t + 1
    assert index == sorted(index) and (info["episode"]["success"] == 0.0 or index[-1] == 9)
    assert client.get(f"/v1/episodes/{eid}").json()["steps"] == len(index)
    bad = client.post(f"/v1/episodes/{eid}/step", json={"observation": [0.0] * 24})
    assert bad.status_code == 422 and bad.json()["error"]["code"] == "bad_observation"
    assert client.delete(f"/v1/episodes/{eid}").status_code == 204
    assert client.post(f"/v1/episodes/{eid}/step", json={"observation": obs.tolist()}).status_code == 404
    r = client.post("/v1/episodes", json={"domain": "prisoner_escape"})
    assert r.status_code == 422
    r = client.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": [[0, 0]] * 3})
    assert r.json()["error"]["code"] == "bad_waypoints"


def test_policy_act_batch(client: TestClient) -> None:
    venv = sim.make_vec("prisoner_escape", num_envs=4, reward="piece")
    obs, _ = venv.reset(seed=3)
    r = client.post("/v1/policy/act", json={"domain": "prisoner_escape", "observations": obs.tolist()})
    assert r.status_code == 200
    acts = r.json()["actions"]
    assert len(acts) == 4 and all(0 <= a["speed"] <= 15 for a in acts)
    wp = obs[:, venv.engine.layout.slice("waypoint")]
    heading = np.array([a["heading"] for a in acts])
    off = np.abs(np.angle(np.exp(1j * (heading - np.arctan2(wp[:, 1], wp[:, 0])))))
    assert (off < 1.0).all()  # at the start the low level heads roughly for its waypoint (nothing chases yet)
    again = client.post("/v1/policy/act", json={"domain": "prisoner_escape", "observations": obs.tolist()})
    assert again.json()["actions"] == acts  # without seeds: the deterministic action
    seeded = {"domain": "prisoner_escape", "observations": obs.tolist(), "seeds": [1, 2, 3, 4], "steps": [0] * 4}
    s1 = client.post("/v1/policy/act", json=seeded).json()["actions"]
    assert s1 == client.post("/v1/policy/act", json=seeded).json()["actions"] and s1 != acts
    for bad in ({"seeds": [1, 2, 3, 4]}, {"seeds": [1], "steps": [0]}, {"seeds": [-1] * 4, "steps": [0] * 4}):
        r = client.post("/v1/policy/act", json={"domain": "prisoner_escape", "observations": obs.tolist(), **bad})
        assert r.status_code == 422, bad
    short = client.post("/v1/policy/act", json={"domain": "prisoner_escape", "observations": [obs[0, :25].tolist()]})
    assert short.status_code == 422 and short.json()["error"]["field"] == "observations.0"


def test_api_key_and_body_limit(tmp_path) -> None:
    with _client(tmp_path, api_key="s3cret", max_body_bytes=4096) as c:
        assert c.post("/v1/plan", json=PLAN).status_code == 401
        assert c.post("/v1/plan", json=PLAN, headers={"X-API-Key": "wrong"}).status_code == 403
        assert c.post("/v1/plan", json=PLAN, headers={"X-API-Key": "s3cret"}).status_code == 200
        assert c.get(f"/v1/costmaps/{DEFAULT}").status_code == 200  # reads stay open
        big = c.put("/v1/costmaps/x?domain=prisoner_escape", content=b"0" * 10_000,
                    headers={"content-type": "application/json", "X-API-Key": "s3cret"})
        assert big.status_code == 413 and big.json()["error"]["code"] == "body_too_large"


def test_everything_acknowledged_survives_a_restart(tmp_path) -> None:
    with _client(tmp_path) as c:
        r = c.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": "keep", "shape": "circle", "center": [900, 900],
                                                          "radius": 100, "cost": 0.7})
        version = r.json()["version"]
        plan = c.post("/v1/plan", json=PLAN).json()
        ep = c.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan["plan_id"]}).json()
    with _client(tmp_path) as c:  # a new process would see the same file
        cm = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert cm["version"] == version and [z["id"] for z in cm["zones"]] == ["keep"]
        assert c.get(f"/v1/episodes/{ep['episode_id']}").json()["waypoints"] == plan["best"]["waypoints"]
        assert c.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan["plan_id"]}).status_code == 201


def test_micro_batcher_collects_concurrent_items_and_propagates_errors() -> None:
    import asyncio

    from service.batching import MicroBatcher

    sizes: list[int] = []

    def double(items: list[int]) -> list[int]:
        if -1 in items:
            raise ValueError("bad item")
        return [2 * i for i in items]

    async def run(enabled: bool) -> list[int]:
        b = MicroBatcher("t", double, max_size=8, max_wait_ms=20, enabled=enabled,
                         on_batch=lambda _, n: sizes.append(n))
        await b.start()
        try:
            out = await asyncio.gather(*[b.submit(i) for i in range(10)])
            with pytest.raises(ValueError, match="bad item"):
                await b.submit(-1)
            assert await b.submit(5) == 10  # the batcher lives on after an error
            return list(out)
        finally:
            await b.stop()

    assert asyncio.run(run(True)) == [2 * i for i in range(10)]
    assert max(sizes) == 8  # batched up to max_size
    sizes.clear()
    assert asyncio.run(run(False)) == [2 * i for i in range(10)]
    assert set(sizes) == {1}  # switched off: one at a time


def test_steps_of_a_batched_policy_go_through_the_step_batcher(tmp_path) -> None:
    with _client(tmp_path) as c:
        services = c.app.state.services
        services.domains["prisoner_escape"].policies["global"].batched = True  # as a learned actor would be
        obs, path = _episode_path()
        eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
        r = c.post(f"/v1/episodes/{eid}/step", json={"observation": obs})
        assert r.status_code == 200 and 0 < r.json()["action"]["speed"] <= 15
        assert 'drp_batch_size_count{batcher="step"} 1.0' in c.get("/metrics").text


def test_openapi_document_lists_every_route_with_examples(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    paths = set(doc["paths"])
    assert {"/v1/plan", "/v1/costmaps", "/v1/costmaps/{costmap_id}", "/v1/costmaps/{costmap_id}/zones",
            "/v1/costmaps/{costmap_id}/zones/{zone_id}", "/v1/costmaps/{costmap_id}/image.png", "/v1/episodes",
            "/v1/episodes/{episode_id}/step", "/v1/policy/act", "/v1/models", "/healthz", "/readyz",
            "/metrics"} <= paths
    schemas = doc["components"]["schemas"]
    assert schemas["PlanRequest"].get("examples") and schemas["ZoneIn"].get("examples")
    assert "ErrorResponse" in schemas


def test_two_workers_sharing_the_store_stay_consistent(tmp_path) -> None:
    """DRP_WORKERS > 1 runs several apps on one SQLite file: a write through one is what the other serves next."""
    with _client(tmp_path) as a, _client(tmp_path) as b:
        info = a.get(f"/v1/costmaps/{DEFAULT}").json()
        r = a.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": "z", "shape": "circle", "center": [1000, 1600],
                                                          "radius": 300}, headers={"If-Match": info["etag"]})
        assert r.status_code == 201
        assert b.post("/v1/plan", json=PLAN).json()["costmap_version"] == info["version"] + 1
        stale = b.delete(f"/v1/costmaps/{DEFAULT}/zones/z", headers={"If-Match": info["etag"]})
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


def test_a_new_default_costmap_replaces_the_stored_one_and_keeps_the_zones(tmp_path) -> None:
    from service.costmaps import Costmap
    from service.schemas.costmap import Zone
    from service.store import Store

    store = Store(tmp_path / "service.sqlite3")  # a store from before the learned costmap was shipped
    zone = Zone(id="keep", shape="circle", center=(1000, 1600), radius=100)
    store.put_costmap(Costmap(DEFAULT, "prisoner_escape", np.zeros((243, 243)), 10.0, source="obstacle-only old",
                              zones=[zone]))
    store.close()
    with _client(tmp_path) as c:
        info = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert costmap_path("prisoner_escape").exists()  # shipped: it replaces the old obstacle-only grid
        assert info["source"].startswith("learned") and info["version"] == 2
        assert [z["id"] for z in info["zones"]] == ["keep"]
    with _client(tmp_path) as c:  # an unchanged checkpoint is not a new version
        assert c.get(f"/v1/costmaps/{DEFAULT}").json()["version"] == 2


def test_step_fast_path_checks_like_the_documented_route(tmp_path) -> None:
    """The fast lane answers a step ahead of FastAPI; with ``fast_lane=False`` the documented FastAPI route does.
    Both get the same requests and must give the same status, error code, field and bytes."""
    path = [[2300.0 - 200 * i, 2300.0 - 20 * i] for i in range(10)]  # along the top, clear of the mountain
    obs = sim.make("prisoner_escape").reset(seed=2)[0].tolist()
    key = {"X-API-Key": "k"}
    answers = {}
    for fast in (True, False):
        with _client(tmp_path / str(fast), api_key="k", fast_lane=fast) as c:
            eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path, "seed": 3},
                         headers=key).json()["episode_id"]
            url = f"/v1/episodes/{eid}/step"
            got = [c.post(url, json={"observation": obs}), c.post(url, json={"observation": obs},
                                                                    headers={"X-API-Key": "no"})]
            got += [c.post(url, json=body, headers=key) for body in (
                {"observation": "x"}, {"observation": [True] * 25}, {}, {"observation": obs[:3]})]
            got.append(c.post(url, content=b"{not json", headers={**key, "Content-Type": "application/json"}))
            got.append(c.post("/v1/episodes/nope/step", json={"observation": obs}, headers=key))
            got.append(c.post(url, json={"observation": obs}, headers=key))
            assert "/v1/episodes/{episode_id}/step" in c.get("/openapi.json").json()["paths"]
            answers[fast] = got
    fast_lane, documented = answers[True], answers[False]
    assert [r.status_code for r in documented] == [401, 403, 422, 422, 422, 422, 422, 404, 200]
    assert [r.json()["error"]["field"].split(".")[0] for r in documented[2:6]] == ["observation"] * 4
    assert documented[6].json()["error"]["code"] == "invalid_request" and documented[8].json()["step"] == 1
    for f, d in zip(fast_lane[:-1], documented[:-1], strict=True):  # errors: the same bytes
        assert (f.status_code, f.content) == (d.status_code, d.content)
    assert fast_lane[-1].json() == documented[-1].json()  # the same action for the same episode and step


def test_concurrent_steps_commit_together_and_a_double_step_is_refused(tmp_path) -> None:
    """One micro-batch: eight episodes advance in one transaction; two steps of one episode at once count once."""
    import asyncio

    from service.core import Services
    from service.errors import ApiError

    services = Services(Settings(data_dir=tmp_path))
    obs, path = _episode_path()
    eids = [services.create_episode("prisoner_escape", "global", None, path, seed=k).episode_id for k in range(8)]
    sizes: list[int] = []
    services.step_batcher.on_batch = lambda _, n: sizes.append(n)

    async def run() -> list:
        await services.start()
        try:
            return await asyncio.gather(*[services.step(e, obs) for e in [*eids, eids[0]]], return_exceptions=True)
        finally:
            await services.stop()

    out = asyncio.run(run())
    assert sizes == [9]  # read in one loop iteration, run as one batch
    assert [r.step for r in out[:8]] == [1] * 8
    assert isinstance(out[8], ApiError) and out[8].status == 409 and out[8].code == "episode_conflict"
    reopened = Services(Settings(data_dir=tmp_path))  # what was acknowledged is in the file
    assert [reopened.episode(e)["steps"] for e in eids] == [1] * 8


def test_micro_batcher_without_a_wait_batches_one_loop_iteration() -> None:
    import asyncio

    from service.batching import MicroBatcher

    sizes: list[int] = []

    async def run() -> None:
        for inline in (True, False):
            b = MicroBatcher("t", lambda items: [2 * i for i in items], max_size=8, max_wait_ms=0, inline=inline,
                             on_batch=lambda _, n: sizes.append(n))
            await b.start()
            assert await asyncio.gather(*[b.submit(i) for i in range(10)]) == [2 * i for i in range(10)]
            assert await b.submit(3) == 6  # alone: runs at once, no timer
            await b.stop()

    asyncio.run(run())
    assert sizes == [8, 2, 1] * 2


def test_step_fast_path_limits_and_metrics(tmp_path) -> None:
    with _client(tmp_path, max_body_bytes=2048) as c:
        obs, path = _episode_path()
        eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
        url = f"/v1/episodes/{eid}/step"
        big = c.post(url, content=json.dumps({"observation": obs, "pad": "x" * 4000}),
                     headers={"Content-Type": "application/json"})
        assert big.status_code == 413 and big.json()["error"]["code"] == "body_too_large"
        assert c.post(url, json={"observation": obs}).json()["step"] == 1
        text = c.get("/metrics").text
        assert 'drp_requests_total{method="POST",route="/v1/episodes/{episode_id}/step",status="200"} 1.0' in text
        assert 'route="/v1/episodes/{episode_id}/step",status="413"} 1.0' in text


def test_micro_batcher_gathers_the_clients_it_answered() -> None:
    """After a batch the batcher waits (up to ``gather_ms``) for the clients it answered, so a closed loop of
    clients that come back at different moments still forms whole batches; a lone client is not kept waiting."""
    import asyncio
    import time as clock

    from service.batching import MicroBatcher

    def slow(items: list[int]) -> list[int]:
        clock.sleep(0.005)
        return [2 * i for i in items]

    async def closed_loop(gather_ms: float) -> list[int]:
        sizes: list[int] = []
        b = MicroBatcher("t", slow, max_size=8, max_wait_ms=0, gather_ms=gather_ms,
                         on_batch=lambda _, n: sizes.append(n))
        await b.start()

        async def client(k: int) -> None:
            for _ in range(3):
                assert await b.submit(k) == 2 * k
                await asyncio.sleep(0.002 * k)  # the clients come back one after another

        await asyncio.gather(*[client(k) for k in range(4)])
        await b.stop()
        return sizes

    async def lone() -> bool:
        b = MicroBatcher("t", slow, max_size=8, max_wait_ms=0, gather_ms=10_000)
        await b.start()
        await b.submit(1)
        nxt = asyncio.ensure_future(b.submit(2))
        await asyncio.sleep(0)
        started = b._running  # the one client it answered is back: no wait
        assert await nxt == 4
        await b.stop()
        return started

    assert asyncio.run(closed_loop(1000.0)) == [4, 4, 4]
    assert min(asyncio.run(closed_loop(0.0))) < 4
    assert asyncio.run(lone())


def test_fast_lane_answers_as_the_fastapi_routes(tmp_path) -> None:
    """The same plan, step and errors with the fast lane on and off (DRP_FAST_LANE routes them through FastAPI)."""
    obs, path = _episode_path()
    bad_plans = [b"{not json", json.dumps({**PLAN, "start": [9000, 10]}).encode(),
                 json.dumps({k: v for k, v in PLAN.items() if k != "hideouts"}).encode(),
                 json.dumps({**PLAN, "num_samples": 0}).encode()]
    seen = []
    for fast in (True, False):
        with _client(tmp_path / str(fast), fast_lane=fast) as c:
            plan = c.post("/v1/plan", json={**PLAN, "return_candidates": True}).json()
            eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path, "seed": 5}).json()
            step = c.post(f"/v1/episodes/{eid['episode_id']}/step", json={"observation": obs}).json()
            errors = []
            for raw in bad_plans:
                r = c.post("/v1/plan", content=raw, headers={"Content-Type": "application/json"})
                errors.append((r.status_code, r.json()["error"]["code"], r.json()["error"]["field"]))
            off_map = c.post("/v1/plan", json={**PLAN, "start": [9000, 10]}).content
            metrics = c.get("/metrics").text
            assert 'drp_requests_total{method="POST",route="/v1/plan",status="200"} 1.0' in metrics
        for k in ("plan_id", "timings"):
            plan.pop(k)
        seen.append((plan, step, errors, off_map))
    assert seen[0][0] == seen[1][0] and seen[0][1] == seen[1][1]
    assert [e[:2] for e in seen[0][2]] == [e[:2] for e in seen[1][2]]
    assert [e[2] for e in seen[0][2][1:]] == [e[2] for e in seen[1][2][1:]]  # a broken body has no field to name
    assert seen[0][2][1] == (422, "off_map", "start") and seen[0][2][2][1:] == ("invalid_request", "hideouts")
    assert seen[0][3] == seen[1][3]  # an error's bytes too


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _serve(data_dir, port: int):
    """``python -m service`` in a subprocess on ``port`` with the store in ``data_dir``, once /readyz answers."""
    import os
    import subprocess
    import sys
    import time

    import httpx

    env = {**os.environ, "DRP_DATA_DIR": str(data_dir), "DRP_ACCESS_LOG": "false"}
    proc = subprocess.Popen([sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(port)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 180  # numba and torch load from cold caches on a busy machine
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server on port {port} exited: {proc.stderr.read().decode()[-2000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError(f"server on port {port} not ready in 180 s")


def test_worker_processes_never_lose_or_double_count_a_step(tmp_path) -> None:
    """Two server processes on one store (what DRP_WORKERS=2 runs), one client each, released together by a
    barrier and stepping one episode as fast as they can through the served route: the two read-modify-writes
    overlap, so some steps must come back 409 ``episode_conflict``; every 2xx is one step of the stored count,
    with its own step number, and nothing acknowledged is missing."""
    import threading

    import httpx

    obs, path = _episode_path()
    servers = [_serve(tmp_path, _free_port()) for _ in range(2)]
    try:
        urls = [f"http://127.0.0.1:{proc.args[-1]}" for proc in servers]
        eid = httpx.post(f"{urls[0]}/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()[
            "episode_id"]
        barrier = threading.Barrier(len(urls))
        answers: list[list[tuple[int, dict]]] = [[] for _ in urls]

        def client(k: int) -> None:
            with httpx.Client(base_url=urls[k], timeout=30) as http:
                http.get("/healthz")  # connected before the race starts
                barrier.wait()
                for _ in range(300):
                    r = http.post(f"/v1/episodes/{eid}/step", json={"observation": obs})
                    answers[k].append((r.status_code, r.json()))

        threads = [threading.Thread(target=client, args=(k,)) for k in range(len(urls))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        final = httpx.get(f"{urls[1]}/v1/episodes/{eid}").json()
    finally:
        for proc in servers:
            proc.terminate()
            proc.wait(timeout=30)
    every = [a for per in answers for a in per]
    assert {code for code, _ in every} <= {200, 409}
    conflicts = [body for code, body in every if code == 409]
    assert conflicts and all(b["error"]["code"] == "episode_conflict" for b in conflicts)  # they did race
    assert all(any(code == 200 for code, _ in per) for per in answers)  # and both processes committed steps
    steps = sorted(body["step"] for code, body in every if code == 200)
    assert steps == list(range(1, len(steps) + 1))  # no step number acknowledged twice, none skipped
    assert final["steps"] == len(steps)  # and the store counts exactly the acknowledged ones
