"""The typed client against the real app served by uvicorn on loopback."""

from __future__ import annotations

import asyncio
import threading
import time

import httpx
import numpy as np
import pytest
import uvicorn

import sim
from clients import (
    AsyncPlannerClient,
    AuthError,
    ConflictError,
    NotFoundError,
    PlannerClient,
    PreconditionFailedError,
    ValidationError,
    result_of,
)
from deploy.local import free_port
from service.app import create_app
from service.config import Settings
from service.schemas.plan import PlanResponse
from sim.domains import DOMAINS
from sim.policies.common import ObservationReader

HIDEOUTS = [(323, 1623), (376, 1190), (909, 510)]




@pytest.fixture(scope="module")
def server(tmp_path_factory):
    port = free_port()
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("live"), api_key="test-key-0123456789"))
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.time() + 60
    while not srv.started:
        if time.time() > deadline:
            raise RuntimeError("server did not start")
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    thread.join(timeout=10)


def test_sync_client_round_trip(server: str) -> None:
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        assert c.health() == {"status": "ok"} and c.ready()["ready"]
        plan = c.plan("prisoner_escape", start=(2300, 2200), hideouts=HIDEOUTS, seed=3, return_candidates=True,
                      planner="diffusion")
        assert isinstance(plan, PlanResponse) and len(plan.candidates or []) == 30 and plan.planner == "diffusion"
        classical = c.plan("prisoner_escape", start=(2300, 2200), hideouts=HIDEOUTS, planner="classical",
                           return_candidates=True)
        assert classical.planner == "classical" and len(classical.candidates or []) == len(HIDEOUTS)
        here = plan.best.waypoints[3]
        again = c.replan("prisoner_escape", plan.plan_id, here, waypoint_index=4, seed=0)
        assert again.replanned_from is not None and again.replanned_from.plan_id == plan.plan_id
        assert tuple(again.best.waypoints[0]) == tuple(here) and again.replanned_from.remaining_valid
        info = c.costmap(plan.costmap_id)
        added = c.add_zone(info.id, {"shape": "circle", "center": (1000, 1600), "radius": 300}, if_match=info.etag)
        assert added.version == info.version + 1
        with pytest.raises(ConflictError) as dup:
            c.add_zone(info.id, {"id": added.zones[0].id, "shape": "circle", "center": (900, 900), "radius": 50})
        assert dup.value.code == "duplicate_zone_id"
        with pytest.raises(PreconditionFailedError) as err:
            c.put_zones(info.id, [], if_match=info.etag)
        assert err.value.field == "If-Match"
        zone = c.get_zone(info.id, added.zones[0].id)
        assert zone.etag == added.zones[0].etag
        c.delete_zone(info.id, zone.id, if_match=zone.etag)
        env = sim.make("prisoner_escape")
        obs, _ = env.reset(seed=5)
        ep = c.create_episode("prisoner_escape", plan_id=plan.plan_id)
        step = c.step(ep.episode_id, obs.tolist())
        assert 0 <= step.action.speed <= 15 and step.step == 1
        moved = c.switch_plan(ep.episode_id, again.plan_id)
        assert moved.path_version == 1 and moved.waypoints == again.best.waypoints and moved.steps == 1
        c.end_episode(ep.episode_id)
        with pytest.raises(NotFoundError):
            c.step(ep.episode_id, obs.tolist())
        scored = c.score_path("prisoner_escape", plan.best.waypoints)
        assert scored.valid and abs(scored.cost - (plan.best.cost or 0.0)) < 1e-6 * max(1.0, scored.cost)
        assert {d.name for d in c.domains()} >= {"prisoner_escape", "narco_interdiction"}
        assert c.domain("prisoner_escape").extent.width == 2428
        assert c.reload_domain("prisoner_escape").name == "prisoner_escape"
        with pytest.raises(NotFoundError):
            c.domain("atlantis")
        with pytest.raises(ValidationError) as err:
            c.plan("prisoner_escape", start=(9999, 0), hideouts=HIDEOUTS)
        assert err.value.code == "off_map" and err.value.field == "start"
    with PlannerClient(server) as anonymous, pytest.raises(AuthError):
        anonymous.plan("prisoner_escape", start=(2300, 2200), hideouts=HIDEOUTS)


def test_async_client_concurrent_plans_match_single_ones(server: str) -> None:
    async def run() -> list[PlanResponse]:
        async with AsyncPlannerClient(server, api_key="test-key-0123456789") as c:
            return await asyncio.gather(*[c.plan("prisoner_escape", start=(2300, 2200 - 10 * i), hideouts=HIDEOUTS,
                                                 seed=i) for i in range(8)])

    together = asyncio.run(run())
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        for i, plan in enumerate(together):
            alone = c.plan("prisoner_escape", start=(2300, 2200 - 10 * i), hideouts=HIDEOUTS, seed=i)
            assert alone.best.waypoints == plan.best.waypoints  # micro-batching changes no result
    assert max(p.timings.batch_size for p in together) > 1  # and it did batch


def test_retries_on_503_then_gives_up() -> None:
    calls = {"n": 0}

    def handler(request: httpx.Request) -> httpx.Response:
        calls["n"] += 1
        if calls["n"] < 3:
            return httpx.Response(503, json={"error": {"code": "busy", "message": "try later", "field": None}})
        return httpx.Response(200, json={"status": "ok"})

    with PlannerClient("http://test", transport=httpx.MockTransport(handler), backoff=0.001) as c:
        assert c.health() == {"status": "ok"} and calls["n"] == 3
    always = httpx.MockTransport(lambda r: httpx.Response(503, json={"error": {"code": "busy", "message": "no"}}))
    with PlannerClient("http://test", transport=always, retries=2, backoff=0.001) as c:
        from clients import ServiceUnavailableError

        with pytest.raises(ServiceUnavailableError):
            c.health()


def test_benchmark_through_the_server_matches_in_process(server: str, monkeypatch) -> None:
    from sim.runner import run_episodes

    monkeypatch.setenv("DRP_BENCH_SERVER", server)
    monkeypatch.setenv("DRP_API_KEY", "test-key-0123456789")
    seeds = [1_000_001, 1_000_002]
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        before = {e.episode_id for e in c.all_episodes()}
    for method in ("diffusion_rl", "diffusion_rl_map", "diffusion_rl_hazard", "auto_rl_hazard"):
        served = run_episodes("prisoner_escape", "global", f"served_{method}", seeds,
                              plugins=["clients.served_methods"])
        local = run_episodes("prisoner_escape", "global", method, seeds, plugins=["models.learned_methods"])
        assert served == local, method
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        assert {e.episode_id for e in c.all_episodes()} == before  # the benchmark deleted the episodes it made


def test_the_client_covers_every_route(server: str) -> None:
    """Each route of the OpenAPI document has its client method (the names below), with pages and errors."""
    covered = {("GET", "/healthz"): "health", ("GET", "/readyz"): "ready", ("GET", "/metrics"): None,
               ("GET", "/v1/models"): "models", ("GET", "/v1/domains"): "domains",
               ("GET", "/v1/domains/{name}"): "domain", ("POST", "/v1/domains/{name}/reload"): "reload_domain",
               ("POST", "/v1/plan"): "plan", ("GET", "/v1/plans"): "plans", ("GET", "/v1/plans/{plan_id}"): "get_plan",
               ("POST", "/v1/paths/score"): "score_path", ("GET", "/v1/costmaps"): "costmaps",
               ("GET", "/v1/costmaps/{costmap_id}"): "costmap", ("PUT", "/v1/costmaps/{costmap_id}"): "upload_grid",
               ("DELETE", "/v1/costmaps/{costmap_id}"): "delete_costmap",
               ("POST", "/v1/costmaps/{costmap_id}/copy"): "copy_costmap",
               ("PUT", "/v1/costmaps/{costmap_id}/zones"): "put_zones",
               ("POST", "/v1/costmaps/{costmap_id}/zones"): "add_zone",
               ("DELETE", "/v1/costmaps/{costmap_id}/zones/{zone_id}"): "delete_zone",
               ("GET", "/v1/costmaps/{costmap_id}/zones/{zone_id}"): "get_zone",
               ("POST", "/v1/costmaps/{costmap_id}/reports"): "report",
               ("GET", "/v1/costmaps/{costmap_id}/reports"): "reports",
               ("DELETE", "/v1/costmaps/{costmap_id}/reports/{report_id}"): "delete_report",
               ("GET", "/v1/costmaps/{costmap_id}/image.png"): "image", ("POST", "/v1/episodes"): "create_episode",
               ("GET", "/v1/costmaps/{costmap_id}/heat.png"): "heat_image",
               ("GET", "/v1/domains/{name}/map.png"): "map_image",
               ("GET", "/v1/episodes/{episode_id}/trail"): "episode_trail",
               ("GET", "/v1/episodes"): "episodes", ("GET", "/v1/episodes/{episode_id}"): "get_episode",
               ("DELETE", "/v1/episodes/{episode_id}"): "end_episode",
               ("POST", "/v1/episodes/{episode_id}/step"): "step", ("POST", "/v1/episodes/step"): "step_many",
               ("PUT", "/v1/episodes/{episode_id}/plan"): "switch_plan", ("POST", "/v1/policy/act"): "act",
               ("POST", "/v1/plans/{plan_id}/evaluations"): "evaluate",
               ("GET", "/v1/evaluations/{evaluation_id}"): "evaluation",
               ("DELETE", "/v1/evaluations/{evaluation_id}"): "delete_evaluation",
               ("GET", "/v1/evaluations/{evaluation_id}/episodes/{index}"): "evaluation_trail",
               ("POST", "/v1/worlds"): "upload_world", ("GET", "/v1/worlds"): "worlds",
               ("GET", "/v1/worlds/{name}"): "world", ("POST", "/v1/fits"): "fit", ("GET", "/v1/fits"): "fits",
               ("GET", "/v1/fits/{fit_id}"): "fit_status", ("DELETE", "/v1/fits/{fit_id}"): "cancel_fit"}
    routes = {(m.upper(), p) for p, ops in httpx.get(f"{server}/openapi.json").json()["paths"].items() for m in ops}
    assert routes == set(covered)  # a new route needs its client method (or None, for /metrics' scrapers)
    assert all(hasattr(PlannerClient, name) for name in covered.values() if name)

    with PlannerClient(server, api_key="test-key-0123456789") as c:
        made = [c.plan("prisoner_escape", start=(2300, 2200), hideouts=HIDEOUTS, num_samples=4, seed=s)
                for s in (11, 12, 13)]
        assert c.get_plan(made[0].plan_id).best == made[0].best
        page = c.plans("prisoner_escape", limit=2)
        assert len(page.items) == 2 and page.next_cursor is not None
        listed = [p.plan_id for p in c.all_plans("prisoner_escape", limit=2)]
        assert listed[:3] == [p.plan_id for p in reversed(made)] and len(listed) == len(set(listed))
        with pytest.raises(NotFoundError):
            c.get_plan("0" * 32)
        with pytest.raises(ValidationError) as bad:
            c.plans(cursor="nonsense")
        assert bad.value.field == "cursor"

        copy = c.copy_costmap("prisoner_escape-default", "client-scratch")
        assert copy.id == "client-scratch" and not copy.default
        trail = {"id": "client-run", "trail": [[2300.0, 2200.0], [2290.0, 2190.0]], "detected": [False, True]}
        first = c.report("client-scratch", [trail], if_match=copy.etag)
        assert first.added == ["client-run"] and first.costmap.version == copy.version + 1
        assert c.report("client-scratch", [trail]).already == ["client-run"]  # a retry counts nothing twice
        assert [r.id for r in c.reports("client-scratch").items] == ["client-run"]
        copy = c.delete_report("client-scratch", "client-run")
        assert c.reports("client-scratch").items == []
        with pytest.raises(ConflictError):
            c.copy_costmap("prisoner_escape-default", "client-scratch")
        grid = np.zeros((copy.rows, copy.cols))
        grid[: copy.rows // 2] = 0.5  # the north half, row 0 being the north edge
        up = c.upload_grid("client-scratch", "prisoner_escape", grid, resolution=copy.resolution,
                           if_match=copy.etag)
        assert up.version == copy.version + 1 and up.source == "uploaded"
        png = c.image("client-scratch", plan_id=made[0].plan_id)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        c.delete_costmap("client-scratch", if_match=up.etag)
        with pytest.raises(NotFoundError):
            c.costmap("client-scratch")
        with pytest.raises(ConflictError):
            c.delete_costmap("prisoner_escape-default")

        assert c.map_image("prisoner_escape", size=300)[:4] == b"\x89PNG"
        assert c.heat_image("prisoner_escape-default")[:4] == b"\x89PNG"
        ep = c.create_episode("prisoner_escape", plan_id=made[0].plan_id, seed=1)
        assert c.get_episode(ep.episode_id).waypoints == ep.waypoints
        obs, info = sim.make("prisoner_escape").reset(seed=4)
        c.step(ep.episode_id, obs.tolist())
        trail = c.episode_trail(ep.episode_id)
        assert trail.positions == [tuple(map(float, info["evader_position"]))] and trail.episode.steps == 1
        assert c.episode_trail(ep.episode_id, after=0).positions == []
        assert ep.episode_id in {e.episode_id for e in c.all_episodes("prisoner_escape")}
        c.end_episode(ep.episode_id)
        with pytest.raises(NotFoundError):
            c.get_episode(ep.episode_id)

        ev = c.evaluate(made[0].plan_id, episodes=6, poll_s=0.0)  # answered 202, then polled to the end
        assert ev.status == "done" and ev.summary is not None and len(ev.results or []) == 6
        assert c.evaluate(made[0].plan_id, episodes=6) == ev  # answered from the store
        replay = c.evaluation_trail(ev.evaluation_id, 2)
        assert (replay.seed, replay.detections) == (ev.results[2].seed, ev.results[2].detections)
        assert c.evaluation(ev.evaluation_id).episodes_done == 6
        c.delete_evaluation(ev.evaluation_id)
        with pytest.raises(NotFoundError):
            c.evaluation(ev.evaluation_id)
        with pytest.raises(ValidationError) as bad:
            c.evaluate(made[0].plan_id, episodes=10**6)
        assert bad.value.field == "episodes"


def _walk_obs(k: int) -> np.ndarray:
    """An observation of the evader at a position that moves with k (the rest zeros): steps see new positions."""
    obs = np.zeros(25)
    reader = ObservationReader.for_domain(DOMAINS["prisoner_escape"])
    obs[reader.position_slice] = np.array([2300 - 7 * k, 2200 - 3 * k]) / reader.scale
    return obs


def test_batched_and_streamed_steps_answer_as_single_steps_do(server: str) -> None:
    """The same seed and observations give the same actions, waypoint bookkeeping and step counts whether stepped
    one call per step, many episodes per call, or over the stream; each entry's error stays its own."""
    wps = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        single, batched, streamed = ([c.create_episode("prisoner_escape", waypoints=wps, seed=40 + k).episode_id
                                      for k in range(3)] for _ in range(3))
        want = [[c.step(e, _walk_obs(t)) for e in single] for t in range(4)]
        got_batched = [c.step_many([(e, _walk_obs(t)) for e in batched]) for t in range(4)]
        with c.stream() as s:
            got_streamed = [s.step_many([(e, _walk_obs(t)) for e in streamed]) for t in range(4)]
            with pytest.raises(NotFoundError):
                s.step("0" * 32, _walk_obs(0))
            bad = s.step_many([(streamed[0], [0.0] * 3), (streamed[1], _walk_obs(4))])
            assert [b.status for b in bad] == [422, 200] and bad[0].error.field == "observation"
        for t in range(4):
            assert [r.step for r in got_batched[t]] == want[t] == [r.step for r in got_streamed[t]]
        assert [c.get_episode(e).steps for e in batched] == [4, 4, 4]
        mixed = c.step_many([(batched[0], _walk_obs(4)), ("0" * 32, _walk_obs(4)), (batched[1], [1.0] * 24),
                             (batched[0], _walk_obs(5)), (batched[2], _walk_obs(4))])
        assert [m.status for m in mixed] == [200, 404, 422, 409, 200]
        assert mixed[2].error.field == "steps.2.observation" and mixed[3].error.code == "episode_conflict"
        assert [c.get_episode(e).steps for e in batched] == [5, 4, 5]  # the refused entries did not count
        with pytest.raises(ValidationError) as too_many:
            c.step_many([(batched[0], _walk_obs(0))] * 257)
        assert too_many.value.field == "steps"
    with PlannerClient(server) as anonymous, pytest.raises(AuthError), anonymous.stream() as s:
        s.step(batched[0], _walk_obs(6))
    with PlannerClient(server) as anonymous, pytest.raises(AuthError):
        anonymous.step_many([(batched[0], _walk_obs(6))])


def test_a_stream_message_sent_again_with_its_sequence_number_counts_once(server: str) -> None:
    wps = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        eid = c.create_episode("prisoner_escape", waypoints=wps, seed=5).episode_id
        with c.stream() as s:
            s.send(eid, _walk_obs(0), expected_step=0)
            first = s.receive()
        with c.stream() as s:  # a new connection, as after a drop: the same message again
            s.send(eid, _walk_obs(0), expected_step=0)
            again = s.receive()
            s.send(eid, _walk_obs(1), expected_step=3)
            ahead = s.receive()
        assert first.step == again.step and first.step.step == 1 and c.get_episode(eid).steps == 1
        assert ahead.status == 409 and ahead.error.code == "step_mismatch"


def test_a_stream_numbers_its_messages_itself_so_a_resent_one_counts_once(server: str) -> None:
    """No expected_step passed: once an answer told the stream an episode's count, its messages carry it. The
    answer to the third step is "lost"; a new stream opened with the old one's counts, set back by one, sends that
    step again and gets its stored answer, not a fourth step. A refused message leaves the count where it was."""
    wps = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        eid = c.create_episode("prisoner_escape", waypoints=wps, seed=6).episode_id
        with c.stream() as s:
            answers = [s.step(eid, _walk_obs(t)) for t in range(3)]
            assert [a.step for a in answers] == [1, 2, 3] and s.counts == {eid: 3}
            refused = s.step_many([(eid, [0.0] * 3)])[0]  # a bad observation: no step, the count stays
            assert refused.status == 422 and s.counts == {eid: 3}
        with c.stream(counts={eid: 2}) as again:
            resent = again.step(eid, _walk_obs(2))
            assert resent == answers[2] and again.counts == {eid: 3}
            fourth = again.step(eid, _walk_obs(3))
        assert fourth.step == 4 and c.get_episode(eid).steps == 4


def test_async_stream_keeps_the_order_of_its_messages(server: str) -> None:
    wps = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()

    async def run() -> list[int]:
        async with AsyncPlannerClient(server, api_key="test-key-0123456789") as c:
            eps = [(await c.create_episode("prisoner_escape", waypoints=wps, seed=k)).episode_id for k in range(4)]
            async with c.stream() as s:
                for t in range(5):  # every episode's five steps sent before any answer is read
                    for e in eps:
                        await s.send(e, _walk_obs(t))
                answers = [await s.receive() for _ in range(20)]
            assert [a.episode_id for a in answers] == eps * 5
            return [a.step.step for a in answers]

    assert asyncio.run(run()) == [t + 1 for t in range(5) for _ in range(4)]


def test_the_stepping_connection_outlives_the_servers_keep_alive(server: str) -> None:
    """step and step_many use one kept-alive connection (clients.keepalive); when the server closes it while idle
    (uvicorn: after 5 s), the next call opens another instead of failing."""
    wps = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        eid = c.create_episode("prisoner_escape", waypoints=wps, seed=1).episode_id
        assert c.step(eid, _walk_obs(0)).step == 1
        first = c._fast._conn
        time.sleep(5.5)
        assert c.step_many([(eid, _walk_obs(1))])[0].step.step == 2
        assert c.step(eid, _walk_obs(2)).step == 3 and c._fast._conn is not first
        twice = c.step_many([(eid, _walk_obs(3)), (eid, _walk_obs(3))])
        assert [t.status for t in twice] == [200, 409]
        with pytest.raises(ConflictError):  # result_of raises an entry's error as step would
            result_of(twice[1])
        with pytest.raises(NotFoundError):  # and step's own errors are typed through this connection too
            c.step("0" * 32, _walk_obs(0))


def test_step_bodies_carry_exactly_the_numbers_json_would_and_refused_values_stay_refused(server: str) -> None:
    """The step bodies are written by orjson from numpy (clients.wire): the same numbers as json.dumps of the lists,
    for float32 and float64 arrays and plain lists; NaN and infinity go through json.dumps (orjson would write
    null), so the server still refuses the call naming the number."""
    import json as std_json

    from clients.wire import step_body, step_many_body, step_message

    rng = np.random.default_rng(0)
    rows = [rng.normal(size=25) * 10.0 ** rng.integers(-8, 8), rng.normal(size=25).astype(np.float32),
            [0.1, 1e-300, -2.5e300, 3.0, 0.0, -0.0]]
    entries = [(f"{k:032x}", r) for k, r in enumerate(rows)]
    plain = [np.asarray(r, dtype=np.float64).tolist() for r in rows]
    assert std_json.loads(step_many_body(entries)) == {
        "steps": [{"episode_id": e, "observation": p} for (e, _), p in zip(entries, plain, strict=True)]}
    assert std_json.loads(step_body(rows[1])) == {"observation": plain[1]}
    assert std_json.loads(step_message("ab", rows[2])) == {"episode_id": "ab", "observation": plain[2]}
    assert b"NaN" in step_many_body([("ab", [1.0, float("nan")])])  # not orjson's null
    wps = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()
    with PlannerClient(server, api_key="test-key-0123456789") as c:
        eid = c.create_episode("prisoner_escape", waypoints=wps, seed=2).episode_id
        bad = _walk_obs(0)
        bad[3] = np.inf
        with pytest.raises(ValidationError) as many:
            c.step_many([(eid, _walk_obs(0)), (eid, bad)])
        assert many.value.field == "steps.1.observation.3" and "finite" in str(many.value)
        with pytest.raises(ValidationError) as single:
            c.step(eid, bad)
        assert single.value.field == "observation.3"
        assert c.get_episode(eid).steps == 0  # neither call counted a step
