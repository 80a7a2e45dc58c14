"""Batching, seeding, bad input and the Narco Interdiction domain."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.domains import NARCO_INTERDICTION, PRISONER_ESCAPE
from sim.engine import BatchedEngine
from sim.world import get_world

from .conftest import frozen_pursuers, polar, stage


def _policy(obs_t: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Actions that depend only on the episode (its seed) and its time: comparable across batch positions."""
    heading = -math.pi / 2 - (seeds % 7) * 0.2 + 0.5 * np.sin(obs_t * 40)
    return np.stack([np.full(len(seeds), 15.0), heading], axis=1)


def _trajectory(cfg, seeds: np.ndarray, steps: int, b: int) -> list[np.ndarray]:
    engine = BatchedEngine(cfg, len(seeds))
    engine.reset(seeds=seeds)
    out = [engine.obs[b].copy()]
    for _ in range(steps):
        engine.step_live(_policy(engine.obs[:, 0], seeds))
        out.append(np.concatenate([engine.obs[b], engine.state.pursuer_pos[b].ravel(), [engine.state.score[b]]]))
    return out


@pytest.mark.parametrize("cfg", [PRISONER_ESCAPE, NARCO_INTERDICTION], ids=lambda c: c.name)
def test_episode_depends_only_on_its_seed(cfg) -> None:
    seed = 1_000_017
    alone = _trajectory(cfg, np.array([seed]), 150, 0)  # B = 1: the serial kernel
    seeds = np.arange(1_000_000, 1_000_000 + 64)  # B = 64: the parallel kernel, seed at position 17
    batched = _trajectory(cfg, seeds, 150, 17)
    for a, b in zip(alone, batched, strict=True):
        np.testing.assert_array_equal(a, b)


def _run_kernels(cfg, step_kernel, reset_kernel, steps: int) -> BatchedEngine:
    """64 episodes past the horizon with the given kernels, ended ones restarted from their own streams."""
    e = BatchedEngine(cfg, 64)
    e.fix_kernels(step_kernel, reset_kernel)
    seeds = np.arange(3_000_000, 3_000_064)
    e.reset(seeds=seeds)
    for t in range(steps):
        e.step_live(_policy(np.full(64, t / 100.0), seeds))
        if e.state.done.any():
            e.reset(np.flatnonzero(e.state.done))
    return e


def test_serial_and_parallel_kernels_agree_bit_for_bit() -> None:
    from numba import njit

    from sim.engine import kernels

    # numba's disk cache keys an entry by function and signature, not by `parallel`: the variants must be two
    # functions, or one silently runs the other's code. The parallel variant is compiled here without the cache,
    # so what runs is what parfor lowering makes of the current code.
    assert kernels.step_parallel.py_func is not kernels.step_serial.py_func
    assert kernels.reset_parallel.py_func is not kernels.reset_serial.py_func
    fresh_step = njit(parallel=True, _nrt=False)(kernels.step_parallel.py_func)
    fresh_reset = njit(parallel=True, _nrt=False)(kernels.reset_parallel.py_func)
    for cfg in (PRISONER_ESCAPE, NARCO_INTERDICTION):
        steps = cfg.horizon + 40  # past the horizon: truncations and restarts happen in both runs
        serial = _run_kernels(cfg, kernels.step_serial, kernels.reset_serial, steps)
        parallel = _run_kernels(cfg, fresh_step, fresh_reset, steps)
        assert (serial.state.t < steps).all()  # every episode was restarted at least once
        for name in serial.state._fields:
            np.testing.assert_array_equal(getattr(serial.state, name), getattr(parallel.state, name),
                                          err_msg=f"{cfg.name}: {name}")


def state_digest(engine: BatchedEngine) -> str:
    """sha256 of every state array of an engine."""
    digest = hashlib.sha256()
    for name in engine.state._fields:
        digest.update(name.encode() + np.ascontiguousarray(getattr(engine.state, name)).tobytes())
    return digest.hexdigest()


# Run in a fresh interpreter, where NUMBA_NUM_THREADS takes effect (numba reads it once, at import).
_THREADED_RUN = """
import numba
from sim.domains import PRISONER_ESCAPE
from sim.engine import BatchedEngine, kernels
from tests.test_engine import _run_kernels, state_digest
assert BatchedEngine(PRISONER_ESCAPE, 64).kernels.next()  # a batch of 64 starts on the parallel kernel
engine = _run_kernels(PRISONER_ESCAPE, kernels.step_parallel, kernels.reset_parallel, 200)
print(numba.get_num_threads(), state_digest(engine))
"""


def test_an_episode_is_the_same_on_one_numba_thread_or_two() -> None:
    """README: an episode is the same on one thread or two. The parallel kernel on 1 and on 2 numba threads (each
    in its own process) ends in exactly the state of the serial kernel here: 64 episodes, 200 steps, those that
    ended (9) restarted from their own streams."""
    from sim.engine import kernels

    serial_engine = _run_kernels(PRISONER_ESCAPE, kernels.step_serial, kernels.reset_serial, 200)
    assert (serial_engine.state.t < 200).any()  # some did end and restart
    serial = state_digest(serial_engine)
    root = Path(__file__).resolve().parents[1]
    for threads in (1, 2):
        env = {**os.environ, "NUMBA_NUM_THREADS": str(threads)}
        env.pop("DRP_PARALLEL_MIN_BATCH", None)
        done = subprocess.run([sys.executable, "-c", _THREADED_RUN], cwd=root, env=env, capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        assert done.stdout.split() == [str(threads), serial], threads


@pytest.mark.parametrize("batch", [1, 64], ids=["serial", "parallel"])
def test_a_step_clears_the_previous_steps_end_flags(batch: int) -> None:
    e = BatchedEngine(NARCO_INTERDICTION, batch)
    e.reset(seeds=list(range(batch)))
    e.state.terminated[:] = True
    e.state.truncated[:] = True
    e.step_live(np.tile([[1.0, 0.0]], (batch, 1)))
    assert not e.state.terminated.any() and not e.state.truncated.any() and (e.state.t == 1).all()


def test_same_seed_same_episode_and_different_seeds_differ() -> None:
    a = _trajectory(PRISONER_ESCAPE, np.array([5, 6]), 50, 0)
    b = _trajectory(PRISONER_ESCAPE, np.array([5, 9]), 50, 0)
    c = _trajectory(PRISONER_ESCAPE, np.array([6, 5]), 50, 0)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


@pytest.fixture(scope="module")
def engine() -> BatchedEngine:
    e = BatchedEngine(PRISONER_ESCAPE, 2)
    e.reset(seeds=[1, 2])
    return e


@pytest.mark.parametrize(("actions", "message"), [
    (np.array([[np.nan, 0.0], [1.0, 0.0]]), "finite"),
    (np.array([[np.inf, 0.0], [1.0, 0.0]]), "finite"),
    (np.array([[1.0, -np.inf], [1.0, 0.0]]), "finite"),
    (np.array([[-1.0, 0.0], [1.0, 0.0]]), "speed must be >= 0"),
    (np.zeros((3, 2)), "shape"),
    (np.zeros(2), "shape"),
])
def test_bad_actions_are_refused(engine: BatchedEngine, actions, message) -> None:
    before = engine.state.evader_pos.copy()
    with pytest.raises(ValueError, match=message):
        engine.step(actions)
    np.testing.assert_array_equal(engine.state.evader_pos, before)  # nothing moved


def test_overspeed_is_clipped_and_headings_wrapped() -> None:
    e = BatchedEngine(PRISONER_ESCAPE, 1)
    e.reset(seeds=[3])
    stage(e, (1000.0, 1000.0))
    e.step(np.array([[100.0, 2 * math.pi]]))
    assert e.state.evader_pos[0].tolist() == [1015.0, 1000.0]
    assert e.state.last_action[0].tolist() == pytest.approx([15.0, 0.0])


def test_narco_land_is_impassable_for_the_smuggler_and_the_boats() -> None:
    world = get_world(NARCO_INTERDICTION)
    assert world.land is not None and 0.05 < world.land.mean() < 0.4
    e = BatchedEngine(NARCO_INTERDICTION, 32, reward="rl")
    e.reset(seeds=np.arange(32))
    rng = np.random.default_rng(0)
    blocked_seen = False
    for _ in range(400):
        # Head north-east toward the coast, with jitter, so the land rule is exercised.
        e.step_live(np.stack([np.full(32, 30.0), rng.uniform(0.2, 1.2, 32)], axis=1))
        ex, ey = e.state.evader_pos[:, 0].astype(int), e.state.evader_pos[:, 1].astype(int)
        assert not world.land[ex, ey].any()
        for u in (1, 2):  # boats
            bx, by = e.state.pursuer_pos[:, u, 0].astype(int), e.state.pursuer_pos[:, u, 1].astype(int)
            assert not world.land[bx, by].any()
        blocked_seen |= bool(e.state.land_hit.any())
        if e.state.done.all():
            break
    assert blocked_seen


def test_narco_observation_layout() -> None:
    e = BatchedEngine(NARCO_INTERDICTION, 1, waypoints=True)
    assert BatchedEngine(NARCO_INTERDICTION, 1).layout.size == 35 and e.layout.size == 37
    e.reset(seeds=[0])
    rays = e.obs[0][e.layout.slice("land_rays")]
    assert ((rays >= 0) & (rays <= 1)).all()
    assert rays.tolist() == [1.0] * 8  # the south-west start box is far from any land


def test_narco_capture_rule() -> None:
    # Frozen pursuers: with nothing seen at reset (the reference's Narco) the boats would head for random
    # destinations and could leave the radius before the check.
    cfg = frozen_pursuers(NARCO_INTERDICTION.with_options(
        capture_radius=100.0,
        pursuers=tuple(p if p.name == "plane" else p.__class__(**{**p.__dict__, "can_capture": True})
                       for p in NARCO_INTERDICTION.pursuers),
    ))
    e = BatchedEngine(cfg, 1)
    e.reset(seeds=[1])
    stage(e, (1000.0, 1000.0), [(3000.0, 3000.0), (1000.0, 1080.0), (2000.0, 300.0)])
    e.step(polar(0.0, 0.0))
    s = e.state
    assert s.done[0] and s.terminated[0] and s.captured[0] and not s.success[0]
    assert e.metrics(0)["score"] == -50.0 - s.detections[0]
    # Off by default: the same situation goes on.
    e2 = BatchedEngine(frozen_pursuers(NARCO_INTERDICTION), 1)
    e2.reset(seeds=[1])
    stage(e2, (1000.0, 1000.0), [(3000.0, 3000.0), (1000.0, 1080.0), (2000.0, 300.0)])
    e2.step(polar(0.0, 0.0))
    assert not e2.state.done[0]


def test_narco_spawn_box_and_boats_on_water() -> None:
    world = get_world(NARCO_INTERDICTION)
    e = BatchedEngine(NARCO_INTERDICTION, 128)
    e.reset(seeds=np.arange(128))
    assert e.state.evader_pos.min() >= 0 and e.state.evader_pos.max() <= 349
    units = e.state.pursuer_pos.reshape(-1, 2).astype(int)  # the plane spawns on water too, as the reference's
    assert not world.land[units[:, 0], units[:, 1]].any()
    assert len(world.cameras) == 0


def test_splitmix64_is_one_formula_in_the_kernels_the_seeding_and_numpy() -> None:
    """The engine's streams, the episode seeding and the policies' action noise share one SplitMix64 (sim.engine.rng):
    the kernel's draw equals numpy's, and the seeding is pinned to the values every shipped result was made with."""
    from sim.engine import kernels
    from sim.engine.rng import seed_state, splitmix64

    states = np.array([0, 1, 123, 2**63, 2**64 - 1], dtype=np.uint64)
    expected = splitmix64(states)
    rng = states.copy()
    drawn = np.array([kernels.rng_next(rng, b) for b in range(len(rng))], dtype=np.uint64)
    assert np.array_equal(drawn, expected) and not np.array_equal(rng, states)  # the kernel also advanced the state
    assert [seed_state(s) for s in (0, 1, 1_000_001, 2**64 - 1)] == [
        10112171489718117281, 8048182928030738112, 17195522703981569519, 868122718253658421]


def test_the_kernel_is_chosen_by_measured_time_and_chosen_again_as_the_load_changes() -> None:
    from sim.engine.kernel_choice import MAX_PERIOD, PERIOD, TRIALS, KernelChoice

    def run(choice: KernelChoice, steps: int, parallel_s: float, serial_s: float) -> list[bool]:
        used = []
        for _ in range(steps):
            parallel = choice.next()
            used.append(parallel)
            choice.took(parallel, parallel_s if parallel else serial_s)
        return used

    assert set(run(KernelChoice(8), 50, 1.0, 1.0)) == {False}  # a small batch: always serial, never timed
    choice = KernelChoice(64)
    trials = 2 * (TRIALS + 1)
    used = run(choice, PERIOD, parallel_s=5e-3, serial_s=1e-3)  # a loaded machine: parallel 5x slower
    assert used[:trials] == [True, False] * (TRIALS + 1)  # both timed, alternately
    assert not any(used[trials:]) and choice.period == 2 * PERIOD  # serial, and the next comparison comes later
    used = run(choice, 2 * PERIOD, parallel_s=5e-3, serial_s=1e-3)
    assert sum(used) == TRIALS + 1 and choice.period == 4 * PERIOD  # one comparison in twice the steps
    used = run(choice, 3 * MAX_PERIOD, parallel_s=5e-3, serial_s=1e-3)  # the load lasts
    assert choice.period == MAX_PERIOD and sum(used) < 10 * (TRIALS + 1)  # comparisons ever rarer, up to the cap
    used = run(choice, MAX_PERIOD + trials, parallel_s=1e-4, serial_s=1e-3)  # the load is gone
    assert choice.parallel and choice.period == PERIOD
    assert sum(used[-PERIOD:]) >= PERIOD - (TRIALS + 1)  # parallel again, but for the serial trials


def test_a_placed_episode_starts_where_asked_with_its_pursuers_from_its_stream() -> None:
    """``reset(starts=, hideouts=)``: the evader stands at the given start, the hideouts are the given ones (the
    last repeated into the spare slots), the pursuers spawn from the seed's stream as they would unplaced, and the
    same seed and placement replay the same episode while another seed gives other pursuers."""
    e = BatchedEngine(PRISONER_ESCAPE, 3)
    e.reset(seeds=[5, 6, 7])
    drawn_pursuers = e.state.pursuer_pos.copy()
    start = np.array([1200.0, 600.0])
    targets = np.array([[300.0, 2000.0], [2100.0, 2200.0]])
    e.reset(seeds=[5, 6, 7], starts=np.repeat(start[None], 3, 0), hideouts=np.repeat(targets[None], 3, 0))
    np.testing.assert_array_equal(e.state.evader_pos, np.repeat(start[None], 3, 0))
    slots = e.state.hideouts.shape[1]
    want = np.concatenate([targets, np.repeat(targets[-1:], slots - 2, 0)])
    np.testing.assert_array_equal(e.state.hideouts[1], want)
    np.testing.assert_array_equal(e.state.pursuer_pos, drawn_pursuers)  # the pursuers' draws are the seed's
    assert not np.array_equal(e.state.pursuer_pos[0], e.state.pursuer_pos[1])
    first = [e.obs.copy()]
    for _ in range(30):
        e.step_live(np.tile([10.0, 1.0], (3, 1)))
        first.append(e.obs.copy())
    e.reset(seeds=[5, 6, 7], starts=np.repeat(start[None], 3, 0), hideouts=np.repeat(targets[None], 3, 0))
    again = [e.obs.copy()]
    for _ in range(30):
        e.step_live(np.tile([10.0, 1.0], (3, 1)))
        again.append(e.obs.copy())
    np.testing.assert_array_equal(np.stack(first), np.stack(again))


@pytest.mark.parametrize(("starts", "hideouts", "message"), [
    (np.zeros((1, 2)), None, "give both or neither"),
    (np.full((1, 2), np.nan), np.ones((1, 1, 2)), "finite"),
    (np.array([[-1.0, 5.0]]), np.ones((1, 1, 2)), "on the map"),
    (np.ones((1, 2)), np.ones((1, 9, 2)), "1 to"),
    (np.ones((2, 2)), np.ones((2, 1, 2)), "2 starts for 1"),
])
def test_a_bad_placement_is_refused(starts, hideouts, message) -> None:
    e = BatchedEngine(PRISONER_ESCAPE, 1)
    with pytest.raises(ValueError, match=message):
        e.reset(seeds=[1], starts=starts, hideouts=hideouts)
