"""POST /v1/plan (``service.planning``): the happy path, determinism, every refusal."""

from __future__ import annotations

import warnings

import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from .common import DEFAULT, PLAN


def test_plan_happy_path_and_determinism(client: TestClient) -> None:
    r = client.post("/v1/plan", json={**PLAN, "return_candidates": True, "num_samples": 30, "planner": "diffusion"})
    assert r.status_code == 200
    body = r.json()
    assert body["planner"] == "diffusion" and body["reason"] is None
    assert body["costmap_id"] == DEFAULT and body["costmap_version"] >= 1
    cands = body["candidates"]
    assert len(cands) == 30 and body["best"] == cands[0]
    costs = [c["cost"] for c in cands if c["valid"]]
    assert costs == sorted(costs)
    best = body["best"]
    assert best["waypoints"][0] == [2300.0, 2200.0] and best["waypoints"][-1] == PLAN["hideouts"][best["hideout_index"]]
    assert set(body["timings"]) == {"sample_ms", "score_ms", "total_ms", "batch_size", "fallback_ms"}
    again = client.post("/v1/plan", json={**PLAN, "return_candidates": True, "num_samples": 30,
                                          "planner": "diffusion"}).json()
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
