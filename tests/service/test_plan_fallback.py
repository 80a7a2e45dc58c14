"""``POST /v1/plan``: who answers, the diffusion planner or the classical one, and why (``service.planning``,
``models.planners``): every candidate ranked by the costmap's one objective, the cheapest valid one wins."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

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
    assert plan["planner"] == "classical" and "training distribution" in plan["reason"] and why in plan["reason"]
    wp = np.array(plan["best"]["waypoints"])
    straight = float(np.hypot(*(wp[-1] - wp[0])))
    line = np.linspace(wp[0], wp[-1], len(wp)).tolist()
    scored = client.post("/v1/paths/score", json={"domain": body["domain"], "waypoints": line}).json()
    # no dearer than the straight line, and no wild detour: on the hazard a detour buys fewer expected detections
    assert plan["best"]["valid"] and plan["best"]["cost"] <= scored["cost"] and plan["best"]["length"] < 1.6 * straight
    assert wp.min() > 100  # no run to the map's corner at (0, 0)
    episode = client.post("/v1/episodes", json={"domain": body["domain"], "plan_id": plan["plan_id"]})
    assert episode.status_code == 201 and episode.json()["waypoints"] == plan["best"]["waypoints"]  # a plan like any


def test_auto_answers_with_the_cheapest_of_both_planners_on_one_objective(client: TestClient) -> None:
    """``auto`` pools the diffusion samples and the classical routes: its best is the cheaper of the two planners'
    bests (the same seed draws the same samples), labelled with who drew it. A costly band over the straight way
    west makes the classical route, which goes round its southern end, the cheaper one."""
    band = {"id": "band", "shape": "polygon", "cost": 1.0,
            "points": [[1000, 1500], [1700, 1500], [1700, 2427], [1000, 2427]]}
    body = {**PLAN, "hideouts": [[323, 1623]], "seed": 3}
    for zones in ([], [band]):
        assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": zones}).status_code == 200
        try:
            answers = {p: client.post("/v1/plan", json={**body, "planner": p}).json()
                       for p in ("diffusion", "classical", "auto")}
        finally:
            client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []})
        sampled, routed, auto = answers["diffusion"], answers["classical"], answers["auto"]
        cheaper = min((sampled, routed), key=lambda a: a["best"]["cost"])
        assert auto["best"]["cost"] == cheaper["best"]["cost"]
        assert auto["planner"] == auto["best"]["planner"] == cheaper["planner"]
        assert auto["measure"].startswith("hazard") and auto["timings"]["classical_ms"] > 0
        if auto["planner"] == "classical":
            assert "cheaper" in auto["reason"]
    assert auto["planner"] == "classical"  # with the band
    assert min(y for x, y in auto["best"]["waypoints"] if 1000 <= x <= 1700) < 1500  # south of the band


def test_every_candidate_of_auto_is_ranked_by_the_one_objective(client: TestClient) -> None:
    body = client.post("/v1/plan", json={**PLAN, "seed": 5, "return_candidates": True}).json()
    valid = [c for c in body["candidates"] if c["valid"]]
    assert {c["planner"] for c in valid} == {"diffusion", "classical"}  # both planners' paths, in one list
    costs = [c["cost"] for c in valid]
    assert costs == sorted(costs) and body["best"] == body["candidates"][0]


def test_the_planner_can_be_chosen_and_a_bad_choice_is_named(client: TestClient) -> None:
    for name in ("classical", "fallback"):  # fallback: the old name, still accepted
        forced = client.post("/v1/plan", json={**PLAN, "planner": name, "best_per_hideout": True}).json()
        assert forced["planner"] == "classical" and f"asked for (planner: {name})" in forced["reason"]
        assert [c["hideout_index"] for c in forced["best_per_hideout"]] == [0, 1, 2]  # one route per hideout
        assert {c["planner"] for c in forced["best_per_hideout"]} == {"classical"}
    r = client.post("/v1/plan", json={**PLAN, "planner": "astar"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "planner"


@pytest.mark.parametrize("planner", ["auto", "classical"])
def test_a_start_on_a_hideout_is_a_plan_of_zero_length(client: TestClient, planner: str) -> None:
    # the classical route of zero length had fewer points than waypoints: a 500
    r = client.post("/v1/plan", json={"domain": "prisoner_escape", "start": [323, 1623], "hideouts": [[323, 1623]],
                                      "planner": planner, "seed": 0})
    assert r.status_code == 200, r.json()
    wp = np.array(r.json()["best"]["waypoints"])
    assert wp.shape[1] == 2 and np.allclose(wp, [323, 1623], atol=1.0)
