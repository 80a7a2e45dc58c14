"""Scripted evaders (baselines.md) and the benchmark's bookkeeping."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace

import numpy as np
import pytest

import sim
from sim.bench import normalise, pooled_ranges
from sim.domains import PRISONER_ESCAPE
from sim.engine import kernels
from sim.policies.astar import AStarGrid, plan_astar, walk_actions
from sim.policies.common import window_counts
from sim.policies.straight import StraightToNearestHideout
from sim.runner import prepare, run_episodes
from sim.world import get_world

SEEDS = [1_000_001, 1_000_002, 1_000_003, 1_000_004]


def _no_pursuers_near():
    """Pursuers that never move, parked in the south-west corner (far from the north-east start), no start camera."""
    cfg = PRISONER_ESCAPE.with_options(start_camera=False,
                                       pursuers=tuple(replace(p, max_speed=0.0, spawn="anywhere")
                                                      for p in PRISONER_ESCAPE.pursuers))
    return cfg


@pytest.mark.parametrize("method", ["a_star", "rrt_star", "vo", "straight", "waypoint_follower"])
def test_each_baseline_reaches_a_hideout_when_no_pursuer_is_near(method: str) -> None:
    engine, policy = prepare(_no_pursuers_near(), "global", method, SEEDS)
    engine.state.pursuer_pos[:] = [(2427.0, 0.0), (2427.0, 10.0)]  # parked in a corner >= 400 from any hideout
    kernels.refresh_obs(engine.W, engine.P, engine.state, np.arange(len(SEEDS)))
    while not engine.state.done.all():
        engine.step_live(policy.act(engine.obs))
    assert engine.state.success.all()
    assert engine.state.detections.max() == 0


def test_astar_grid_and_path() -> None:
    world = get_world(PRISONER_ESCAPE)
    grid = AStarGrid.from_world(world)
    assert grid.value.shape == (122, 122)
    assert (grid.value <= 0).sum() > 0  # the mountain blocks nodes
    start, goal = np.array([2300.0, 2300.0]), np.array([323.0, 1623.0])
    path = plan_astar(grid, start, goal)
    assert path[0].tolist() == start.tolist() and path[-1].tolist() == goal.tolist()
    for x, y in path[1:-1]:
        i, j = grid.node_of(np.array([x, y]))
        assert grid.value[i, j] > 0
    # Centres are (20 i + 10, 20 j + 10).
    assert all(x in (20 * i + 10, 2427) and y in (20 * j + 10, 2427)
               for (x, y), (i, j) in zip(path[1:-1], map(grid.node_of, path[1:-1]), strict=True))
    # The 1000 x c_v term makes the path darker than the straight segment.
    def mean_cv(points):
        dense = np.concatenate([np.linspace(a, b, 20) for a, b in itertools.pairwise(points)])
        return world.visibility[dense[:, 0].astype(int), dense[:, 1].astype(int)].mean()
    assert mean_cv(path) < mean_cv(np.stack([start, goal]))
    with pytest.raises(ValueError, match="blocked"):
        plan_astar(grid, start, np.array([1600.0, 1800.0]))


def test_walk_actions_lands_on_every_waypoint() -> None:
    path = np.array([[0.0, 0.0], [40.0, 3.0], [40.0, 50.0]])
    acts = walk_actions(path, path[0], 15.0)
    p = np.zeros(2)
    visited = []
    for speed, heading in acts:
        assert 0 < speed <= 15
        p = np.rint(p + speed * np.array([math.cos(heading), math.sin(heading)]))
        visited.append(tuple(p))
    assert (40.0, 3.0) in visited and visited[-1] == (40.0, 50.0)


def test_window_counts_match_brute_force() -> None:
    world = get_world(PRISONER_ESCAPE)
    counts = window_counts(world)
    dark = world.visibility < 0.4
    rng = np.random.default_rng(0)
    for x, y in rng.integers(3, 2420, size=(50, 2)):
        assert counts[x, y] == dark[x - 3:x + 3, y - 3:y + 3].sum()
    assert counts[0, 0] == dark[0:3, 0:3].sum()


def test_benchmark_metrics_agree_with_the_engine_info() -> None:
    bench = run_episodes("prisoner_escape", "global", "straight", SEEDS)
    for seed, row in zip(SEEDS, bench, strict=True):
        env = sim.make("prisoner_escape", reward="rl")
        policy = StraightToNearestHideout(env.engine)
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(policy.act(obs[None])[0])
            done = term or trunc
        assert info["metrics"] == {k: v for k, v in row.items() if k != "seed"}


def test_normalisation_on_a_hand_made_example() -> None:
    def ep(score, det, success, time, closest):
        return {"score": score, "detections": det, "success": success, "time": time, "closest_distance": closest}

    results = {"a": [ep(50, 0, 1, 100, 10), ep(-50, 100, 0, 400, 30)], "b": [ep(0, 50, 1, 250, 20)]}
    assert pooled_ranges(results)["score"] == (-50, 50)
    n = normalise(results)
    assert n["a"]["score"] == pytest.approx((0.5, 0.5))
    assert n["b"]["score"] == pytest.approx((0.5, 0.0))
    assert n["a"]["detections"] == pytest.approx((0.5, 0.5)) and n["b"]["detections"] == pytest.approx((0.5, 0.0))
    assert n["b"]["time"] == pytest.approx((0.5, 0.0))
    assert normalise({"a": [ep(50, 0, 1, 100, 10)], "b": [ep(40, 10, 1, 110, 10)]})["a"]["success"] == (1.0, 0.0)


def test_benchmark_is_reproducible_and_independent_of_batching() -> None:
    a = run_episodes("prisoner_escape", "global", "vo", SEEDS)
    b = run_episodes("prisoner_escape", "global", "vo", SEEDS[:2]) + run_episodes("prisoner_escape", "global", "vo",
                                                                                  SEEDS[2:])
    assert a == b


def test_bench_cli_writes_its_outputs(tmp_path) -> None:
    import json

    from sim.bench import main

    out = tmp_path / "run"
    assert main(["--methods", "vo,straight", "--episodes", "3", "--batch", "2", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["boxplot.png", "episodes.csv", "episodes.json", "summary.json",
                                                     "table.md"]
    data = json.loads((out / "episodes.json").read_text())
    assert data["seeds"] == [1_000_001, 1_000_002, 1_000_003]
    assert [e["seed"] for e in data["episodes"]["vo"]] == data["seeds"]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"vo", "straight"}
    assert set(summary["vo"]) == {"score", "detections", "success", "time", "closest_distance"}
    scores = [e["score"] for e in data["episodes"]["straight"]]
    assert summary["straight"]["score"]["mean"] == pytest.approx(np.mean(scores))
    assert len((out / "episodes.csv").read_text().splitlines()) == 1 + 6


def _seen(position, pursuers, velocities, last_speed=15.0, last_heading=0.0):
    from sim.policies.common import Seen

    return Seen(np.asarray(position, float), np.array([[300.0, 300.0], [400.0, 300.0], [500.0, 300.0]]),
                np.array([True, False, False]), last_speed, last_heading, np.asarray(pursuers, float),
                np.asarray(velocities, float))


def test_velocity_obstacle_cones() -> None:
    from sim.policies.vo import VelocityObstaclePolicy

    engine = sim.BatchedEngine(PRISONER_ESCAPE, 1)
    vo = VelocityObstaclePolicy(engine)
    # A search party 600 cells east, closing head-on at 35 cells/step: tau = 17 steps > 15, no cone yet.
    far = vo.cones(_seen((1000, 1000), [(100, 100), (1600, 1000)], [(0, 0), (-20, 0)]))
    assert far == []
    # 400 cells east at 35 cells/step: collision in ~11 steps, miss 0: a cone around east, half-width asin(300/400)
    cones = vo.cones(_seen((1000, 1000), [(100, 100), (1400, 1000)], [(0, 0), (-20, 0)]))
    assert cones == [pytest.approx((0.0, math.asin(0.75)))]
    # Passing well to the side (miss >= 300): no cone.
    assert vo.cones(_seen((1000, 1000), [(100, 100), (1400, 1400)], [(0, 0), (-20, 0)])) == []
    # Already within 300: the cone set is emptied (follow A*).
    assert vo.cones(_seen((1000, 1000), [(100, 100), (1200, 1000)], [(0, 0), (-20, 0)])) is None


def test_escape_tree_starts_evading_toward_a_dark_patch() -> None:
    from sim.policies.escape import astar_escape

    engine = sim.BatchedEngine(PRISONER_ESCAPE, 1)
    engine.reset(seeds=[1])
    policy = astar_escape(engine)
    policy.reset(engine, np.array([0]), np.array([1]))
    ep = policy.episodes[0]
    p = np.array([1200.0, 1200.0])
    assert not policy.dense[1200, 1200]  # open ground here on the default map
    heli_close = _seen(p, [(1260, 1200), (100, 2300)], [(0, 0), (0, 0)])
    for _ in range(6):  # not yet tracked 7 of the last 10 steps: follow the planner
        policy._act_one(ep, heli_close)
        assert not ep.evading
    speed, heading = policy._act_one(ep, heli_close)
    assert ep.evading and speed == 5.0
    from sim.policies.common import nearest_in_box

    patch = nearest_in_box(policy.patch, p, 250)
    target = patch + 3.0 if patch is not None else np.array([1500.0, 1500.0])
    assert heading == pytest.approx(math.atan2(target[1] - p[1], target[0] - p[0]))
    # Once evading, later steps keep the remembered heading at 7.5.
    speed, heading2 = policy._act_one(ep, heli_close)
    assert speed == 7.5 and heading2 == pytest.approx(heading)


def test_observation_reader_decodes_and_inserts_the_waypoint_as_the_engine_does() -> None:
    """One decoder (``ObservationReader``) serves the scripted evaders and the service: its position is the engine's,
    and the waypoint it inserts into a plain observation gives exactly the engine's observation with waypoints."""
    from sim.engine import BatchedEngine
    from sim.policies.common import ObservationReader

    plain, full = BatchedEngine(PRISONER_ESCAPE, 4), BatchedEngine(PRISONER_ESCAPE, 4, waypoints=True)
    plain.reset(seeds=SEEDS)
    full.reset(seeds=SEEDS)
    rng = np.random.default_rng(0)
    paths = rng.integers(100, 2300, (4, PRISONER_ESCAPE.num_waypoints, 2)).astype(np.float64)
    full.set_waypoints(np.arange(4), paths)
    reader = ObservationReader.for_domain(PRISONER_ESCAPE)
    assert (reader.size, reader.size_with_waypoint) == (plain.layout.size, full.layout.size)
    obs_plain, obs_full = plain.obs, full.obs
    for i in range(4):
        assert np.array_equal(reader.position(obs_plain[i]), plain.state.evader_pos[i])
        current = paths[i, full.state.wp_index[i]]
        assert np.array_equal(reader.with_waypoint(obs_plain[i], current), obs_full[i])
    with pytest.raises(ValueError, match="already has a waypoint"):
        ObservationReader.for_engine(full).with_waypoint(obs_full[0], paths[0, 1])



def test_in_a_world_with_walls_the_escape_baselines_route_around_them(monkeypatch: pytest.MonkeyPatch) -> None:
    """The reference's straight moves ignore obstacles (the paper domains keep that); in the harbour they pinned
    A*(escape) against the breakwater. There a blocked straight line becomes the planner's route."""
    from sim.policies import escape

    seeds = list(range(2_000_001, 2_000_013))
    engine, _ = prepare("prisoner_escape", "global", "a_star", seeds[:1])
    assert not escape.EscapeConfig.for_engine(engine, 3).detour_blocked_straight  # the reference's, in the paper's
    routed = [e["success"] for e in run_episodes("harbour", "global", "a_star", seeds)]
    assert np.mean(routed) >= 0.9
    original = escape.EscapeConfig.for_engine
    monkeypatch.setattr(escape.EscapeConfig, "for_engine", classmethod(
        lambda cls, engine, n: replace(original(engine, n), detour_blocked_straight=False)))
    pinned = [e["success"] for e in run_episodes("harbour", "global", "a_star", seeds)]
    assert np.mean(pinned) < np.mean(routed) - 0.3


def test_the_benchmark_writes_step_by_step_trails_of_the_same_episodes(tmp_path) -> None:
    from sim.bench import main

    assert main(["--methods", "straight", "--episodes", "3", "--trails", "2", "--out", str(tmp_path)]) == 0
    trails = json.loads((tmp_path / "trails.json").read_text())
    played = json.loads((tmp_path / "episodes.json").read_text())["episodes"]["straight"]
    assert [e["seed"] for e in trails["episodes"]["straight"]] == [1_000_001, 1_000_002]
    for trail, episode in zip(trails["episodes"]["straight"], played, strict=False):
        assert trail["time"] == episode["time"] and trail["detections"] == episode["detections"]  # the same one
        assert len(trail["evader"]) == len(trail["pursuers"]) == episode["time"] + 1  # the start, then each step
        assert len(trail["pursuers"][0]) == 2  # the helicopter and the search party
        step = np.hypot(*np.diff(np.array(trail["evader"]), axis=0).T)
        # it moves, never faster than the evader can (positions are whole cells: up to half a diagonal of rounding)
        assert step.max() <= 15 + math.sqrt(0.5) + 1e-6 and step.mean() > 5
