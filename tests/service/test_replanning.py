"""Replanning (``POST /v1/plan`` with ``from_plan_id``) and a served episode switching to the new plan
(``PUT /v1/episodes/{id}/plan``)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.config import Settings
from service.core import Services
from service.records import PlanRecord
from service.schemas.plan import Candidate

from .common import DEFAULT, PLAN, episode_path


def _plan(client: TestClient, **extra: object) -> dict:
    r = client.post("/v1/plan", json={**PLAN, "planner": "diffusion", **extra})
    assert r.status_code == 200, r.json()
    return r.json()


def test_a_replan_goes_on_from_here_around_a_new_zone_and_the_episode_follows_it(client: TestClient) -> None:
    old = _plan(client)
    obs, _ = episode_path()
    ep = client.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": old["plan_id"], "seed": 1}).json()
    assert client.post(f"/v1/episodes/{ep['episode_id']}/step", json={"observation": obs}).status_code == 200
    here = old["best"]["waypoints"][2]
    ahead = np.array(old["best"]["waypoints"][5])  # a checkpoint appears across the rest of the old path
    zone = {"id": "checkpoint", "shape": "circle", "center": ahead.tolist(), "radius": 80, "impassable": True}
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": [zone]}).status_code == 200
    try:
        new = client.post("/v1/plan", json={"domain": "prisoner_escape", "start": here,
                                            "from_plan_id": old["plan_id"], "waypoint_index": 3, "seed": 0}).json()
    finally:
        client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []})
    rest = new["replanned_from"]
    assert rest["plan_id"] == old["plan_id"] and rest["costmap_version"] == old["costmap_version"]
    assert rest["remaining"][0] == here and rest["remaining"][1:] == old["best"]["waypoints"][3:]
    assert not rest["remaining_valid"] and rest["remaining_cost"] is None  # the zone cuts the old path's rest
    assert new["costmap_version"] > old["costmap_version"]  # planned against the latest version
    wp = np.array(new["best"]["waypoints"])
    assert new["best"]["valid"] and wp[0].tolist() == here
    assert wp[-1].tolist() in PLAN["hideouts"]  # the old plan's hideouts, as none were given
    dense = np.concatenate([np.linspace(a, b, 50) for a, b in itertools.pairwise(wp)])
    assert np.hypot(*(dense - ahead).T).min() > 80  # around the checkpoint
    switched = client.put(f"/v1/episodes/{ep['episode_id']}/plan", json={"plan_id": new["plan_id"]})
    assert switched.status_code == 200
    body = switched.json()
    assert body["waypoints"] == new["best"]["waypoints"] and body["waypoint_index"] == 1
    assert body["steps"] == 1 and body["path_version"] == 1 and body["seed"] == 1  # the same episode goes on
    step = client.post(f"/v1/episodes/{ep['episode_id']}/step", json={"observation": obs})
    assert step.status_code == 200 and step.json()["step"] == 2


def test_a_step_read_before_a_switch_does_not_write_after_it(tmp_path) -> None:
    services = Services(Settings(data_dir=tmp_path))
    _, path = episode_path()
    eid = services.episodes.create("prisoner_escape", "global", None, path, seed=0).episode_id
    stale = services.store.get_episode(eid)  # what a step read before the switch
    best = Candidate(waypoints=[tuple(p) for p in path[::-1]], hideout_index=0, cost=1.0, length=1.0, valid=True)
    services.store.put_plans([PlanRecord(plan_id="a" * 32, domain="prisoner_escape", request={}, costmap_id=DEFAULT,
                                         costmap_version=1, best=best)])
    assert services.episodes.switch_plan(eid, "a" * 32).path_version == 1
    assert services.store.advance_episodes([(stale.steps, replace(stale, steps=stale.steps + 1))]) == [False]
    assert services.store.get_episode(eid).waypoints == [tuple(p) for p in path[::-1]]  # the switch stands


@pytest.mark.parametrize(("change", "status", "field"), [
    ({"from_plan_id": "0" * 32}, 404, "from_plan_id"),
    ({"from_plan_id": "not-a-plan"}, 422, "from_plan_id"),
    ({"waypoint_index": 2}, 422, "waypoint_index"),
    ({"hideouts": None}, 422, "hideouts"),
])
def test_bad_replanning_requests_name_their_field(client: TestClient, change: dict, status: int, field: str) -> None:
    r = client.post("/v1/plan", json={**PLAN, **change})
    assert r.status_code == status and r.json()["error"]["field"] == field


def test_a_replan_from_another_domain_or_past_the_path_is_refused(client: TestClient) -> None:
    old = _plan(client)
    other = client.post("/v1/plan", json={"domain": "narco_interdiction", "start": [7000, 3000],
                                          "hideouts": [[323, 1623]], "from_plan_id": old["plan_id"]})
    assert other.status_code == 422 and other.json()["error"]["field"] == "from_plan_id"
    past = client.post("/v1/plan", json={**PLAN, "from_plan_id": old["plan_id"], "waypoint_index": 10})
    assert past.status_code == 422 and past.json()["error"]["field"] == "waypoint_index"
    ep = client.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": old["plan_id"]}).json()
    bad = client.put(f"/v1/episodes/{ep['episode_id']}/plan", json={"plan_id": old["plan_id"], "waypoint_index": 0})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "waypoint_index"
    assert client.put("/v1/episodes/nope/plan", json={"plan_id": old["plan_id"]}).status_code == 422  # not an id
    assert client.put(f"/v1/episodes/{'f' * 32}/plan", json={"plan_id": old["plan_id"]}).status_code == 404
