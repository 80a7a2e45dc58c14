"""The progress watchdog: a stalled episode gets a new path from where it stands; others are played untouched."""

from __future__ import annotations

import numpy as np
import pytest

from sim.domains import PRISONER_ESCAPE
from sim.engine import BatchedEngine
from sim.policies.follower import WaypointFollower
from sim.policies.watchdog import ProgressWatchdog, replan_seed

SEEDS = np.array([11, 12], dtype=np.int64)


def straight_path(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
    """Waypoints evenly along the line to the first hideout (a stand-in for a planner)."""
    return np.linspace(start, hideouts[0], PRISONER_ESCAPE.num_waypoints)


class Recorder:
    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, int]] = []

    def __call__(self, start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        self.calls.append((start.copy(), seed))
        return straight_path(start, hideouts, seed)


class StandStillFirst:
    """Episode 0 stands still (a low level that hides); the others follow their path."""

    def __init__(self, engine: BatchedEngine) -> None:
        self.follower = WaypointFollower(engine)

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        action = self.follower.act(obs)
        action[0, 0] = 0.0
        return action


def engine_with_paths() -> BatchedEngine:
    engine = BatchedEngine(PRISONER_ESCAPE, len(SEEDS), view="global", waypoints=True)
    engine.reset(seeds=SEEDS)
    s = engine.state
    engine.set_waypoints(np.arange(len(SEEDS)), np.stack([straight_path(s.evader_pos[i], s.hideouts[i], 0)
                                                          for i in range(len(SEEDS))]))
    return engine


def test_a_stalled_episode_is_replanned_from_where_it_stands_and_the_count_starts_again() -> None:
    engine = engine_with_paths()
    recorder = Recorder()
    policy = ProgressWatchdog(engine, StandStillFirst(engine), recorder, patience=20)
    policy.reset(engine, np.arange(len(SEEDS)), SEEDS)
    s = engine.state
    engine.state.waypoints[0, 1:] += 300.0  # moves the stalled episode's path, so a replan visibly replaces it
    where = s.evader_pos[0].copy()
    for _ in range(20):  # the act at t = 20 is the first to see 20 steps without a waypoint
        engine.step_live(policy.act(engine.obs))
    assert recorder.calls == []
    engine.step_live(policy.act(engine.obs))
    assert len(recorder.calls) == 1
    start, seed = recorder.calls[0]
    np.testing.assert_allclose(start, where)
    assert seed == replan_seed(int(SEEDS[0]), 1)
    np.testing.assert_allclose(s.waypoints[0], straight_path(where, s.hideouts[0], 0))
    for _ in range(20):
        engine.step_live(policy.act(engine.obs))
    assert [c[1] for c in recorder.calls] == [replan_seed(int(SEEDS[0]), 1), replan_seed(int(SEEDS[0]), 2)]
    assert policy.replans.tolist() == [2, 0]  # the follower's episode kept reaching waypoints


def test_an_episode_that_never_stalls_is_played_exactly_as_by_the_inner_policy() -> None:
    results = []
    for watched in (False, True):
        engine = engine_with_paths()
        inner = WaypointFollower(engine)
        policy = ProgressWatchdog(engine, inner, Recorder(), patience=60) if watched else inner
        policy.reset(engine, np.arange(len(SEEDS)), SEEDS)
        while not engine.state.done.all():
            engine.step_live(policy.act(engine.obs))
        results.append([engine.metrics(i) for i in range(len(SEEDS))])
    assert results[0] == results[1]
    assert all(m["success"] for m in results[0])


def test_replan_seeds_differ_by_count_and_by_episode() -> None:
    seeds = {replan_seed(e, k) for e in (1, 2, 1_000_001) for k in (1, 2, 3)}
    assert len(seeds) == 9
    assert replan_seed(5, 1) == replan_seed(5, 1)


def test_the_watchdog_refuses_a_patience_below_one_step() -> None:
    engine = engine_with_paths()
    with pytest.raises(ValueError, match="patience"):
        ProgressWatchdog(engine, WaypointFollower(engine), straight_path, patience=0)


def test_diffusion_rl_that_replans_reaches_the_hideout_where_the_shipped_one_hides_until_the_time_out() -> None:
    # Validation seed 2,000,005, local view: the shipped low level turns off its one path and hides for the rest of
    # the episode (benchmarks/results/replan_patience); replanning where it stalls gets it to a hideout.
    from sim.runner import run_episodes

    plain, = run_episodes("prisoner_escape", "local", "diffusion_rl", [2_000_005], plugins=["models.learned_methods"])
    replanned, = run_episodes("prisoner_escape", "local", "diffusion_rl_replan", [2_000_005])
    assert plain["success"] == 0.0 and plain["time"] == PRISONER_ESCAPE.horizon
    assert replanned["success"] == 1.0
