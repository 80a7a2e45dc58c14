"""``POST /v1/plan``: who answers, the diffusion planner or the classical one, and why (``service.planning``)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from models.costmap_planner import COST_RATIO

from .common import DEFAULT, PLAN


@pytest.mark.parametrize(("body", "why"), [
    # the two requests: each was answered with an absurd path marked valid
    ({"domain": "prisoner_escape", "start": [200, 200], "hideouts": [[2300, 2300]]}, "start (200, 200)"),
    ({"domain": "narco_interdiction", "start": [200, 200], "hideouts": [[323, 1623]]}, "hideouts.0 (323, 1623)"),
])
def test_requests_unlike_the_training_data_get_a_sensible_classical_route(client: TestClient, body: dict,
                                                                          why: str) -> None:
    r = client.post("/v1/plan", json={**body, "seed": 0})
    assert r.status_code == 200, r.json()
    plan = r.json()
    assert plan["planner"] == "fallback" and "training distribution" in plan["reason"] and why in plan["reason"]
    wp = np.array(plan["best"]["waypoints"])
    straight = float(np.hypot(*(wp[-1] - wp[0])))
    assert plan["best"]["valid"] and plan["best"]["length"] < 1.1 * straight
    assert wp.min() > 100  # no run to the map's corner at (0, 0)
    episode = client.post("/v1/episodes", json={"domain": body["domain"], "plan_id": plan["plan_id"]})
    assert episode.status_code == 201 and episode.json()["waypoints"] == plan["best"]["waypoints"]  # a plan like any


def test_inside_the_distribution_a_good_sample_answers_and_a_bad_one_is_replaced(client: TestClient) -> None:
    first = client.post("/v1/plan", json={**PLAN, "hideouts": [[323, 1623]]}).json()
    assert first["planner"] == "diffusion" and first["reason"] is None and first["timings"]["fallback_ms"] > 0
    # A costly band over the straight way west, open to the south: the samples cross it, the classical route goes
    # round its southern end, and the sampled best is now dearer than the bound allows.
    band = {"id": "band", "shape": "polygon", "cost": 1.0,
            "points": [[1000, 1500], [1700, 1500], [1700, 2427], [1000, 2427]]}
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": [band]}).status_code == 200
    try:
        sampled = client.post("/v1/plan", json={**PLAN, "hideouts": [[323, 1623]], "planner": "diffusion"}).json()
        auto = client.post("/v1/plan", json={**PLAN, "hideouts": [[323, 1623]]}).json()
    finally:
        client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []})
    assert auto["planner"] == "fallback" and f"bound {COST_RATIO:g}" in auto["reason"]
    assert auto["best"]["cost"] < sampled["best"]["cost"]
    assert min(y for x, y in auto["best"]["waypoints"] if 1000 <= x <= 1700) < 1500  # south of the band


def test_the_planner_can_be_chosen_and_a_bad_choice_is_named(client: TestClient) -> None:
    forced = client.post("/v1/plan", json={**PLAN, "planner": "fallback", "best_per_hideout": True}).json()
    assert forced["planner"] == "fallback" and "asked for" in forced["reason"]
    assert [c["hideout_index"] for c in forced["best_per_hideout"]] == [0, 1, 2]  # one classical route per hideout
    r = client.post("/v1/plan", json={**PLAN, "planner": "astar"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "planner"


@pytest.mark.parametrize("planner", ["auto", "fallback"])
def test_a_start_on_a_hideout_is_a_plan_of_zero_length(client: TestClient, planner: str) -> None:
    # the classical route of zero length had fewer points than waypoints: a 500
    r = client.post("/v1/plan", json={"domain": "prisoner_escape", "start": [323, 1623], "hideouts": [[323, 1623]],
                                      "planner": planner, "seed": 0})
    assert r.status_code == 200, r.json()
    wp = np.array(r.json()["best"]["waypoints"])
    assert wp.shape[1] == 2 and np.allclose(wp, [323, 1623], atol=1.0)
