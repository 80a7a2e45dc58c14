"""/v1/episodes and /v1/policy/act (``service.episodes``): a served episode is the in-process one, acting,
the step micro-batch, concurrent steps in one process and across worker processes."""

from __future__ import annotations

import asyncio
import warnings

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

import sim
from deploy.local import ServiceProcess
from models.trained_actor import load_actor, policy_noise
from service.config import Settings
from service.served_policy import FollowerPolicy
from sim.domains import PRISONER_ESCAPE
from sim.engine import BatchedEngine
from sim.policies.follower import WaypointFollower

from .common import episode_path, make_client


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
        want = local.act_vectors(twin.engine.obs, policy_noise(np.array([5]), np.array([t])))[0]
        np.testing.assert_array_equal(body["action"]["vector"], want)  # the same bits, served or not
        twin.step(want)
        obs, _, term, trunc, info = env.step(np.array([body["action"]["speed"], body["action"]["heading"]]))
        done, t = term or trunc, t + 1
    assert index == sorted(index) and (info["metrics"]["success"] == 0.0 or index[-1] == 9)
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


def test_steps_of_a_batched_policy_go_through_the_step_batcher(tmp_path) -> None:
    with make_client(tmp_path) as c:
        services = c.app.state.services
        services.served.domains["prisoner_escape"].policies["global"].batched = True  # as a learned actor would be
        obs, path = episode_path()
        eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
        r = c.post(f"/v1/episodes/{eid}/step", json={"observation": obs})
        assert r.status_code == 200 and 0 < r.json()["action"]["speed"] <= 15
        assert 'drp_batch_size_count{batcher="step"} 1.0' in c.get("/metrics").text


def test_concurrent_steps_commit_together_and_a_double_step_is_refused(tmp_path) -> None:
    """One micro-batch: eight episodes advance in one transaction; two steps of one episode at once count once."""
    import asyncio

    from service.core import Services
    from service.errors import HttpError

    services = Services(Settings(data_dir=tmp_path))
    obs, path = episode_path()
    eids = [services.episodes.create("prisoner_escape", "global", None, path, seed=k).episode_id for k in range(8)]
    sizes: list[int] = []
    services.episodes.batcher.on_batch = lambda _, n: sizes.append(n)

    async def run() -> list:
        await services.start()
        try:
            steps = [services.episodes.step(e, obs) for e in [*eids, eids[0]]]
            return await asyncio.gather(*steps, return_exceptions=True)
        finally:
            await services.stop()

    out = asyncio.run(run())
    assert sizes == [9]  # read in one loop iteration, run as one batch
    assert [r["step"] for r in out[:8]] == [1] * 8
    assert isinstance(out[8], HttpError) and out[8].status == 409 and out[8].code == "episode_conflict"
    reopened = Services(Settings(data_dir=tmp_path))  # what was acknowledged is in the file
    assert [reopened.episodes.get(e).steps for e in eids] == [1] * 8




def test_a_replicas_copy_of_an_episode_saves_the_read_and_a_stale_one_is_read_again(tmp_path) -> None:
    """With copies on (DRP_EPISODE_CACHE, the default), two processes' services on one store: a step
    through the process that made the episode reads nothing from the store; a step after another process stepped it
    (its copy is stale) is tried again from a fresh read and counts, as without copies; the same episode twice in
    one batch still gets its 409; and an episode ended elsewhere is a 404."""
    from service.core import Services
    from service.errors import HttpError

    here, there = (Services(Settings(data_dir=tmp_path, episode_cache=64)) for _ in range(2))
    obs, path = episode_path()
    eid = here.episodes.create("prisoner_escape", "global", None, path, seed=3).episode_id
    reads: list[list[str]] = []
    read = here.store.get_episodes
    here.store.get_episodes = lambda ids: reads.append(list(ids)) or read(ids)  # type: ignore[method-assign]

    async def run() -> list:
        for s in (here, there):
            await s.start()
        try:
            out = [await here.episodes.step(eid, obs) for _ in range(3)]
            assert reads == []  # every step started from the copy
            out.append(await there.episodes.step(eid, obs))
            out.append(await here.episodes.step(eid, obs))  # its copy says 3 steps, the store 4
            assert reads == [[eid]]  # read once, for the second try
            out += await asyncio.gather(here.episodes.step(eid, obs), here.episodes.step(eid, obs),
                                        return_exceptions=True)
            there.episodes.end(eid)
            try:
                await here.episodes.step(eid, obs)
            except HttpError as exc:
                out.append(exc)
            return out
        finally:
            for s in (here, there):
                await s.stop()

    out = asyncio.run(run())
    assert [a["step"] for a in out[:6]] == [1, 2, 3, 4, 5, 6]
    assert isinstance(out[6], HttpError) and out[6].code == "episode_conflict"
    assert isinstance(out[7], HttpError) and out[7].status == 404
    assert Services(Settings(data_dir=tmp_path, episode_cache=0)).episodes.known.size == 0


def test_overlapping_steps_from_a_stale_copy_count_one_and_refuse_the_rest(tmp_path) -> None:
    """Another process stepped the episode, so this one's copy is stale; then the episode comes twice in one batch,
    or as overlapping single steps. None of them lost to another here, so they are read again: one counts, the rest
    get 409 (they all got 409, and none counted)."""
    from service.core import Services
    from service.errors import HttpError

    here, there = (Services(Settings(data_dir=tmp_path, episode_cache=64)) for _ in range(2))
    obs, path = episode_path()
    eid = here.episodes.create("prisoner_escape", "global", None, path, seed=3).episode_id

    async def run() -> tuple[list, list]:
        for s in (here, there):
            await s.start()
        try:
            await here.episodes.step(eid, obs)
            await there.episodes.step(eid, obs)  # here's copy is stale now
            batch = await here.episodes.step_many([(eid, obs), (eid, obs)])
            await there.episodes.step(eid, obs)
            single = await asyncio.gather(*(here.episodes.step(eid, obs) for _ in range(4)), return_exceptions=True)
            assert here.store.get_episode(eid).steps == 5  # type: ignore[union-attr]
            return batch, single
        finally:
            for s in (here, there):
                await s.stop()

    batch, single = asyncio.run(run())
    assert [e["status"] for e in batch] == [200, 409] and batch[0]["step"]["step"] == 3
    counted = [a["step"] for a in single if isinstance(a, dict)]
    refused = [a for a in single if isinstance(a, HttpError)]
    assert counted == [5] and len(refused) == 3 and all(a.code == "episode_conflict" for a in refused)


def test_worker_processes_never_lose_or_double_count_a_step(tmp_path) -> None:
    """Two server processes on one store (what DRP_WORKERS=2 runs), one client each, released together by a
    barrier and stepping one episode as fast as they can through the served route. Whether the read-modify-writes
    overlap (a 409 ``episode_conflict``) or one process's stale copy is read again is up to the scheduler; what
    must hold either way, and is asserted: only 200s and 409s, every 2xx is one step of the stored count with its
    own step number, and nothing acknowledged is missing. (That a lost compare-and-swap counts nothing is shown
    without a race, by construction: tests/service/test_store_contract.py.)"""
    import threading

    import httpx

    obs, path = episode_path()
    servers = [ServiceProcess(tmp_path, DRP_ACCESS_LOG="false") for _ in range(2)]
    try:
        for server in servers:
            server.wait_ready()
        urls = [server.url for server in servers]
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
        for server in servers:
            server.stop()
    every = [a for per in answers for a in per]
    assert {code for code, _ in every} <= {200, 409}
    conflicts = [body for code, body in every if code == 409]
    assert all(b["error"]["code"] == "episode_conflict" for b in conflicts)
    assert all(any(code == 200 for code, _ in per) for per in answers)  # and both processes committed steps
    steps = sorted(body["step"] for code, body in every if code == 200)
    assert steps == list(range(1, len(steps) + 1))  # no step number acknowledged twice, none skipped
    assert final["steps"] == len(steps)  # and the store counts exactly the acknowledged ones


def test_the_service_stand_in_is_the_simulators_waypoint_follower() -> None:
    """The served stand-in acts with the simulator's follower: the same heading, and as a vector the same fraction
    of full speed the follower's (speed, heading) action gives."""
    engine = BatchedEngine(PRISONER_ESCAPE, 4, waypoints=True)
    engine.reset(seeds=[1_000_001, 1_000_002, 1_000_003, 1_000_004])
    engine.set_waypoints(np.arange(4), np.random.default_rng(1).integers(100, 2300, (4, 10, 2)).astype(np.float64))
    obs = engine.obs.copy()
    obs[0, engine.layout.slice("waypoint")] = 0.0  # at the waypoint: the follower stops
    polar = WaypointFollower(engine).act(obs)
    vectors = FollowerPolicy(PRISONER_ESCAPE).act_vectors(obs)
    speed = np.hypot(vectors[:, 0], vectors[:, 1]) * PRISONER_ESCAPE.evader_speed
    np.testing.assert_allclose(speed, polar[:, 0], rtol=1e-12, atol=1e-12)
    assert polar[0, 0] == 0.0 and (polar[1:, 0] > 0).all()
    moving = polar[1:, 0] > 0
    np.testing.assert_allclose(np.arctan2(vectors[1:, 1], vectors[1:, 0])[moving], polar[1:, 1][moving], atol=1e-12)


def test_episodes_list_newest_first_by_page(tmp_path) -> None:
    _, path = episode_path()
    with make_client(tmp_path) as c:
        made = [c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path, "seed": s})
                for s in range(3)]
        assert made[0].headers["location"] == f"/v1/episodes/{made[0].json()['episode_id']}"
        first = c.get("/v1/episodes", params={"limit": 2}).json()
        rest = c.get("/v1/episodes", params={"limit": 2, "cursor": first["next_cursor"]}).json()
        listed = [e["episode_id"] for e in first["items"] + rest["items"]]
        assert listed == [m.json()["episode_id"] for m in reversed(made)] and rest["next_cursor"] is None
        assert first["items"][0]["created_at"] is not None
        assert c.get("/v1/episodes", params={"domain": "narco_interdiction"}).json()["items"] == []
        assert c.delete(f"/v1/episodes/{listed[0]}").status_code == 204
        assert [e["episode_id"] for e in c.get("/v1/episodes").json()["items"]] == listed[1:]


def test_an_episode_trail_keeps_each_steps_position_and_goes_with_the_episode(tmp_path) -> None:
    env = sim.make("prisoner_escape")
    obs, info = env.reset(seed=9)
    _, path = episode_path(9)
    with make_client(tmp_path) as c:
        eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path,
                                           "deterministic": True}).json()["episode_id"]
        seen = []
        for _ in range(4):
            seen.append(tuple(float(v) for v in env.engine.state.evader_pos[0]))
            step = c.post(f"/v1/episodes/{eid}/step", json={"observation": obs.tolist()}).json()
            obs, *_ = env.step(np.array([step["action"]["speed"], step["action"]["heading"]]))
        trail = c.get(f"/v1/episodes/{eid}/trail").json()
        assert [tuple(p) for p in trail["positions"]] == seen and trail["episode"]["steps"] == 4
        assert seen[0] == tuple(map(float, info["evader_position"])) and seen[3] != seen[0]  # it moved
        later = c.get(f"/v1/episodes/{eid}/trail", params={"after": 1}).json()
        assert later["first_step"] == 2 and [tuple(p) for p in later["positions"]] == seen[2:]
        assert c.get(f"/v1/episodes/{eid}/trail", params={"after": -2}).status_code == 422
        c.delete(f"/v1/episodes/{eid}")
        assert c.get(f"/v1/episodes/{eid}/trail").status_code == 404
        store = c.app.state.services.store
        assert store.episode_positions(eid) == []  # they went with the episode
