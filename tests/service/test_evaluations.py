"""``POST /v1/plans/{id}/evaluations`` and ``/v1/evaluations/{id}``: rollouts of a stored plan on the server."""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.evaluations import evaluation_id
from service.job_rows import stamp
from service.records import EvaluationRecord
from service.schemas.evaluation import Evaluation, EvaluationTrail
from sim.bench import run_benchmark
from sim.runner import Placement

from .common import PLAN, make_client


def _plan(client: Any, **changes: Any) -> dict[str, Any]:
    r = client.post("/v1/plan", json={**PLAN, **changes})
    assert r.status_code == 200, r.text
    return client.get(f"/v1/plans/{r.json()['plan_id']}").json()


def _evaluate(client: Any, plan: dict[str, Any], **body: Any) -> Any:
    # long enough for a first evaluation on a fresh machine, which compiles the engine's kernels
    return client.post(f"/v1/plans/{plan['plan_id']}/evaluations", json={"wait_s": 60, **body})


def test_an_evaluation_is_sim_bench_playing_the_plan_on_the_same_seeds(client: Any) -> None:
    """The issue's rule: success rate and mean detections as ``sim.bench --plan`` gives on the same seeds, exactly.
    Episode by episode too, with the service's batches (of 100) and the benchmark's (of 7) cut differently."""
    plan = _plan(client)
    r = _evaluate(client, plan, episodes=24, first_seed=3_000_001)
    assert r.status_code == 200, r.text
    ev = Evaluation.model_validate(r.json())
    assert ev.status == "done" and ev.episodes_done == 24 and r.headers["Location"].endswith(ev.evaluation_id)
    bench = run_benchmark("prisoner_escape", "global", ["diffusion_rl"], list(range(3_000_001, 3_000_025)), batch=7,
                          plugins=["models.learned_methods"], progress=False,
                          placement=Placement.from_plan(plan))["diffusion_rl"]
    assert ev.summary is not None and ev.results is not None
    assert ev.summary.success_rate == np.mean([e["success"] for e in bench])
    assert ev.summary.detections.mean == np.mean([e["detections"] for e in bench])
    assert [(e.seed, e.detections, e.steps, e.success) for e in ev.results] == [
        (e["seed"], e["detections"], e["time"], bool(e["success"])) for e in bench]
    assert len({e.detections for e in ev.results}) > 1  # the seeds do differ: fresh pursuers and luck
    assert ev.summary.expected_detections == plan["best"]["expected_detections"]
    histogram = {h.detections: h.episodes for h in ev.summary.detections.histogram}
    assert sum(histogram.values()) == 24 and histogram == {
        d: sum(e.detections == d for e in ev.results) for d in histogram}


def test_an_episode_replayed_alone_is_the_episode_evaluated(tmp_path: Path) -> None:
    """Batches of 5 and 13 episodes, the last batch short: each episode is its own row of its batch, and replayed
    alone from its seed it is the same episode."""
    with make_client(tmp_path, evaluation_batch=5) as client:
        plan = _plan(client, seed=4)
        ev = _evaluate(client, plan, episodes=13, first_seed=77).json()
        replays = {k: client.get(f"/v1/evaluations/{ev['evaluation_id']}/episodes/{k}") for k in (0, 5, 11, 12)}
        beyond = client.get(f"/v1/evaluations/{ev['evaluation_id']}/episodes/13")
    assert [e["seed"] for e in ev["results"]] == list(range(77, 90))
    assert beyond.json()["error"]["field"] == "index"
    for k, r in replays.items():
        assert r.status_code == 200, r.text
        trail = EvaluationTrail.model_validate(r.json())
        played = ev["results"][k]
        assert (trail.seed, trail.detections, trail.steps, trail.success) == (
            played["seed"], played["detections"], played["steps"], played["success"])
        assert len(trail.evader) == trail.steps + 1 and len(trail.pursuers) == trail.steps + 1
        assert trail.evader[0] == tuple(plan["request"]["start"])
        assert len(trail.detections_at) == trail.detections
        assert all(e.pursuers for e in trail.detections_at)  # a counted detection names who saw the evader
        for e in trail.detections_at:  # and each of them was within its detection radius of the evader then
            for u in e.pursuers:
                gap = np.hypot(*(np.array(trail.pursuers[e.step][u]) - np.array(trail.evader[e.step])))
                assert 0 < gap <= trail.radii[e.step][u]
        if trail.detections_at:
            assert trail.detections_at[0].step == played["first_detection_step"]


def test_asked_again_an_evaluation_is_answered_from_the_store(client: Any) -> None:
    """The id is a digest of what decides the episodes: the same request (a retry, another user) gets the same
    evaluation, unplayed; another seed or view is another evaluation."""
    plan = _plan(client, seed=5)
    first = _evaluate(client, plan, episodes=10).json()
    again = _evaluate(client, plan, episodes=10)
    assert again.status_code == 200 and again.json() == first  # not played again: the same row, the same times
    other = _evaluate(client, plan, episodes=10, first_seed=2).json()
    assert other["evaluation_id"] != first["evaluation_id"]
    local = _evaluate(client, plan, episodes=10, view="local").json()
    assert local["evaluation_id"] not in (first["evaluation_id"], other["evaluation_id"])
    assert local["policy"] != first["policy"]


@pytest.mark.parametrize(("body", "field"), [
    ('{"episodes": 1001}', "episodes"), ('{"episodes": 0}', "episodes"), ('{"horizon": 1000000}', "horizon"),
    (f'{{"first_seed": {2**53 - 1}, "episodes": 2}}', "first_seed"), ('{"first_seed": -1}', "first_seed"),
    ('{"episodes": "5"}', "episodes"), ('{"wait_s": 1e999}', "wait_s"), ('{"episode": 5}', "episode"),
    ('{"view": "top"}', "view"), ('{"deterministic": 1}', "deterministic")])
def test_an_evaluation_out_of_bounds_is_refused_naming_its_field(client: Any, body: str, field: str) -> None:
    plan = _plan(client, seed=6)
    r = client.post(f"/v1/plans/{plan['plan_id']}/evaluations", content=body,
                    headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"].split(".")[-1] == field


def test_an_unknown_plan_or_evaluation_is_a_404_and_a_bad_id_a_422(client: Any) -> None:
    assert client.post(f"/v1/plans/{'0' * 32}/evaluations", json={}).status_code == 404
    assert client.get(f"/v1/evaluations/{'0' * 32}").status_code == 404
    assert client.delete(f"/v1/evaluations/{'0' * 32}").status_code == 404
    assert client.get("/v1/evaluations/nope").status_code == 422
    assert client.post("/v1/plans/nope/evaluations", json={}).status_code == 422


def test_a_long_evaluation_answers_202_shows_its_progress_and_can_be_cancelled(tmp_path: Path) -> None:
    with make_client(tmp_path, evaluation_batch=5) as client:
        plan = _plan(client)
        r = _evaluate(client, plan, episodes=400, wait_s=0)
        assert r.status_code == 202 and r.json()["status"] == "running"
        where = r.headers["Location"]
        seen = []
        deadline = time.monotonic() + 60  # a fresh machine compiles the engine's kernels first
        while time.monotonic() < deadline:
            now = client.get(where).json()
            seen.append(now["episodes_done"])
            if now["episodes_done"] >= 10:
                break
            time.sleep(0.02)
        assert 0 < seen[-1] < 400 and now["summary"] is None  # part way, and said so
        assert client.delete(where).status_code == 204
        assert client.get(where).status_code == 404
        time.sleep(0.3)  # the worker stopped: it writes no more (a write would need the row it no longer has)
        assert client.get(where).status_code == 404
        # asked again, it is played anew and can be waited for
        r = _evaluate(client, plan, episodes=20, wait_s=0)
        done = client.get(r.headers["Location"], params={"wait_s": 60}).json()
        assert done["status"] == "done" and done["episodes_done"] == 20


def test_any_replica_answers_and_a_dead_workers_evaluation_is_taken_over(tmp_path: Path) -> None:
    """Two apps on one store, as two replicas. One plays; the other sees its progress and its result. An evaluation
    whose worker died (its row running, not updated since) is played by the next worker asked for it."""
    with make_client(tmp_path, evaluation_batch=10) as a, make_client(tmp_path) as b:
        plan = _plan(a)
        r = _evaluate(a, plan, episodes=60, wait_s=0)
        assert r.status_code == 202
        done = b.get(r.headers["Location"], params={"wait_s": 60}).json()
        assert done["status"] == "done" and done["episodes_done"] == 60
        # a row left running by a worker that died two minutes ago
        services = b.app.state.services
        from service.schemas.evaluation import EvaluationRequest

        spec = services.evaluations.spec(services.planning.get(plan["plan_id"]), EvaluationRequest(episodes=8))
        eid = evaluation_id(spec)
        old = stamp(datetime.now(UTC) - timedelta(minutes=2))
        services.evaluations.rows.claim(EvaluationRecord(
            evaluation_id=eid, plan_id=plan["plan_id"], domain="prisoner_escape", status="running", owner="dead",
            spec=spec, created_at=old, updated_at=old), stale_before=old)
        assert b.get(f"/v1/evaluations/{eid}").json()["status"] == "running"
        taken = _evaluate(b, plan, episodes=8)
        assert taken.status_code == 200 and taken.json()["status"] == "done"
        assert services.evaluations.rows.get(eid).owner == services.evaluations.owner


def test_a_flood_of_distinct_evaluations_is_refused_past_the_queue(tmp_path: Path) -> None:
    """One worker plays one evaluation at a time: past DRP_MAX_QUEUED_EVALUATIONS held, a new one gets a 429 with
    Retry-After, while one already held is still answered."""
    with make_client(tmp_path, max_queued_evaluations=2, evaluation_batch=5) as client:
        plan = _plan(client)
        held = [_evaluate(client, plan, episodes=500, first_seed=k, wait_s=0) for k in (1, 2)]
        assert [r.status_code for r in held] == [202, 202]
        refused = _evaluate(client, plan, episodes=500, first_seed=3, wait_s=0)
        assert refused.status_code == 429 and refused.headers["Retry-After"] == "1"
        assert refused.json()["error"]["code"] == "too_many_evaluations"
        assert _evaluate(client, plan, episodes=500, first_seed=1, wait_s=0).status_code == 202  # held: answered
        for r in held:
            assert client.delete(r.headers["Location"]).status_code == 204
