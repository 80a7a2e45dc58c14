"""``service.fastlane``: the hot routes answer as the documented FastAPI routes do, with the same limits and
metrics."""

from __future__ import annotations

import json

import sim

from .common import PLAN, episode_path, make_client


def test_step_fast_path_checks_like_the_documented_route(tmp_path) -> None:
    """The fast lane answers a step ahead of FastAPI; with ``fast_lane=False`` the documented FastAPI route does.
    Both get the same requests and must give the same status, error code, field and bytes."""
    path = [[2300.0 - 200 * i, 2300.0 - 20 * i] for i in range(10)]  # along the top, clear of the mountain
    obs = sim.make("prisoner_escape").reset(seed=2)[0].tolist()
    key = {"X-API-Key": "test-key-0123456789"}
    answers = {}
    for fast in (True, False):
        with make_client(tmp_path / str(fast), api_key="test-key-0123456789", fast_lane=fast) as c:
            eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path, "seed": 3},
                         headers=key).json()["episode_id"]
            url = f"/v1/episodes/{eid}/step"
            got = [c.post(url, json={"observation": obs}), c.post(url, json={"observation": obs},
                                                                    headers={"X-API-Key": "no"})]
            got += [c.post(url, json=body, headers=key) for body in (
                {"observation": "x"}, {"observation": [True] * 25}, {}, {"observation": obs[:3]})]
            got.append(c.post(url, content=b"{not json", headers={**key, "Content-Type": "application/json"}))
            got.append(c.post("/v1/episodes/nope/step", json={"observation": obs}, headers=key))
            got.append(c.post(f"/v1/episodes/{'f' * 32}/step", json={"observation": obs}, headers=key))
            got.append(c.post(url, json={"observation": obs}, headers=key))
            assert "/v1/episodes/{episode_id}/step" in c.get("/openapi.json").json()["paths"]
            answers[fast] = got
    fast_lane, documented = answers[True], answers[False]
    assert [r.status_code for r in documented] == [401, 403, 422, 422, 422, 422, 422, 422, 404, 200]
    assert [r.json()["error"]["field"].split(".")[0] for r in documented[2:6]] == ["observation"] * 4
    assert documented[6].json()["error"]["code"] == "invalid_request" and documented[9].json()["step"] == 1
    assert documented[7].json()["error"]["field"] == "episode_id"  # not an id at all: 422; an unknown one: 404
    for f, d in zip(fast_lane[:-1], documented[:-1], strict=True):  # errors: the same bytes
        assert (f.status_code, f.content) == (d.status_code, d.content)
    assert fast_lane[-1].json() == documented[-1].json()  # the same action for the same episode and step


def test_step_fast_path_limits_and_metrics(tmp_path) -> None:
    with make_client(tmp_path, max_body_bytes=2048) as c:
        obs, path = episode_path()
        eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
        url = f"/v1/episodes/{eid}/step"
        big = c.post(url, content=json.dumps({"observation": obs, "pad": "x" * 4000}),
                     headers={"Content-Type": "application/json"})
        assert big.status_code == 413 and big.json()["error"]["code"] == "body_too_large"
        assert c.post(url, json={"observation": obs}).json()["step"] == 1
        text = c.get("/metrics").text
        assert 'drp_requests_total{method="POST",route="/v1/episodes/{episode_id}/step",status="200"} 1.0' in text
        assert 'route="/v1/episodes/{episode_id}/step",status="413"} 1.0' in text


def test_fast_lane_answers_as_the_fastapi_routes(tmp_path) -> None:
    """The same plan, step and errors with the fast lane on and off (DRP_FAST_LANE routes them through FastAPI)."""
    obs, path = episode_path()
    bad_plans = [b"{not json", json.dumps({**PLAN, "start": [9000, 10]}).encode(),
                 json.dumps({k: v for k, v in PLAN.items() if k != "hideouts"}).encode(),
                 json.dumps({**PLAN, "num_samples": 0}).encode()]
    seen = []
    for fast in (True, False):
        with make_client(tmp_path / str(fast), fast_lane=fast) as c:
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
