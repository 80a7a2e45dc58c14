"""Narco's rendezvous option (narco_interdiction.md §2, §3.4): a hideout counts only after a rendezvous point."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from sim.domains import NARCO_INTERDICTION, NARCO_INTERDICTION_RENDEZVOUS, PRISONER_ESCAPE, DomainConfig, get_domain
from sim.engine import BatchedEngine, kernels
from sim.world import get_world

from .conftest import frozen_pursuers, polar, stage

# The four points of the earlier release, as the spec gives them (narco_interdiction.md §2).
SPEC_POINTS = ((3000.0, 1500.0), (2000.0, 2500.0), (5000.0, 1000.0), (6300.0, 500.0))
FAR = [(100.0, 3400.0), (200.0, 3400.0), (300.0, 3400.0)]  # pursuers parked in the far north-west corner


def _engine(cfg: DomainConfig, reward: str = "none") -> BatchedEngine:
    e = BatchedEngine(frozen_pursuers(cfg), 1, reward=reward)  # type: ignore[arg-type]
    e.reset(seeds=[7])
    return e


def _at_hideout(e: BatchedEngine, steps: int) -> None:
    """Stand 50 cells east of the episode's first hideout (inside the 120 reach radius) for ``steps`` steps."""
    h = e.state.hideouts[0, 0]
    stage(e, (h[0] + 50.0, h[1]), FAR)
    for _ in range(steps):
        e.step(polar(0.0, 0.0))


def _visit(e: BatchedEngine, point: tuple[float, float]) -> None:
    stage(e, point, FAR)
    e.step(polar(0.0, 0.0))


def test_the_option_is_off_by_default_and_on_in_the_rendezvous_variant() -> None:
    assert NARCO_INTERDICTION.rendezvous == () and PRISONER_ESCAPE.rendezvous == ()
    on = get_domain("narco_interdiction_rendezvous")
    assert on.rendezvous == SPEC_POINTS and on.rendezvous_radius == 120.0
    assert on.with_options(rendezvous=(), name="narco_interdiction", models_from=None,
                           description=NARCO_INTERDICTION.description) == NARCO_INTERDICTION  # nothing else differs


def test_the_rendezvous_points_lie_on_water() -> None:
    # §3.4 says all four are on water in our map; a point on land could never be visited.
    world = get_world(NARCO_INTERDICTION_RENDEZVOUS)
    assert world.land is not None
    for x, y in SPEC_POINTS:
        assert world.land[int(x), int(y)] == 0, (x, y)


def test_the_observation_layout_is_unchanged() -> None:
    # §3.5: 35 values in the global view, 37 with a waypoint; the option adds none.
    for waypoints, size in ((False, 35), (True, 37)):
        assert BatchedEngine(NARCO_INTERDICTION_RENDEZVOUS, 1, waypoints=waypoints).layout.size == size


def test_without_the_option_a_hideout_ends_the_episode() -> None:
    e = _engine(NARCO_INTERDICTION)
    _at_hideout(e, 2)
    assert e.state.done[0] and e.state.success[0] and e.state.reached[0] == 0


def test_a_hideout_reached_without_a_visit_does_not_end_the_episode() -> None:
    e = _engine(NARCO_INTERDICTION_RENDEZVOUS, reward="rl")
    _at_hideout(e, 5)
    s = e.state
    assert not s.done[0] and not s.success[0] and not s.latch[0] and s.reached[0] == -1 and not s.visited[0]
    assert s.reward[0] <= 0.0  # no goal bonus for a hideout that does not count


def test_after_a_visit_the_hideout_ends_the_episode() -> None:
    e = _engine(NARCO_INTERDICTION_RENDEZVOUS, reward="rl")
    _at_hideout(e, 3)  # first without a visit: nothing
    assert not e.state.done[0]
    _visit(e, SPEC_POINTS[2])
    assert e.state.visited[0] and not e.state.done[0]
    _at_hideout(e, 1)  # the latch: the first counted contact
    assert e.state.latch[0] and not e.state.done[0]
    assert e.state.reward[0] >= 50.0 - 3.0  # the goal bonus (at most the 3 pursuers' detections off it)
    _at_hideout(e, 1)
    s = e.state
    assert s.done[0] and s.terminated[0] and s.success[0] and s.reached[0] == 0
    assert s.score[0] == 50.0 - s.detections[0]


@pytest.mark.parametrize(("offset", "visited"), [(120.0, True), (121.0, False)])
def test_the_visit_radius_is_120(offset: float, visited: bool) -> None:
    e = _engine(NARCO_INTERDICTION_RENDEZVOUS)
    x, y = SPEC_POINTS[3]
    _visit(e, (x - offset, y))
    assert bool(e.state.visited[0]) is visited
    _at_hideout(e, 2)
    assert bool(e.state.done[0]) is visited


def test_any_of_the_points_counts() -> None:
    for point in SPEC_POINTS:
        e = _engine(NARCO_INTERDICTION_RENDEZVOUS)
        _visit(e, point)
        _at_hideout(e, 2)
        assert e.state.done[0] and e.state.success[0], point


def test_a_new_episode_must_visit_again() -> None:
    e = _engine(NARCO_INTERDICTION_RENDEZVOUS)
    _visit(e, SPEC_POINTS[0])
    assert e.state.visited[0]
    e.reset(seeds=[8])
    assert not e.state.visited[0]
    _at_hideout(e, 3)
    assert not e.state.done[0]


def test_the_rendezvous_follower_reaches_a_hideout_through_a_point() -> None:
    from sim.runner import run_episodes

    # The pursuers cannot end an episode (capture is off) and the route is planned on water through a point, so
    # every episode must end at a hideout, which with the option on is only possible after a visit.
    results = run_episodes(NARCO_INTERDICTION_RENDEZVOUS, "global", "rendezvous_follower", [1_000_001, 1_000_002])
    assert all(r["success"] == 1.0 for r in results)


def test_the_rendezvous_follower_needs_rendezvous_points() -> None:
    from sim.runner import run_episodes

    with pytest.raises(ValueError, match="no rendezvous points"):
        run_episodes(NARCO_INTERDICTION, "global", "rendezvous_follower", [1])


def _run(cfg: DomainConfig, step, reset, steps: int) -> tuple[BatchedEngine, np.ndarray]:
    e = BatchedEngine(cfg, 64)
    e.fix_kernels(step, reset)
    seeds = np.arange(5_000_000, 5_000_064)
    e.reset(seeds=seeds)
    visits = np.zeros(steps, np.int64)
    for t in range(steps):
        heading = -math.pi / 2 - (seeds % 7) * 0.2 + 0.5 * math.sin(t / 2.5)
        e.step_live(np.stack([np.full(64, 15.0), heading], axis=1))
        visits[t] = e.state.visited.sum()
        if e.state.done.any():
            e.reset(np.flatnonzero(e.state.done))
    return e, visits


def test_serial_and_parallel_kernels_agree_with_the_option_on() -> None:
    # Prisoner with one point on the way south from the spawn corner: some episodes pass it, some do not.
    cfg = PRISONER_ESCAPE.with_options(rendezvous=((2250.0, 1300.0),), rendezvous_radius=150.0)
    fresh_step = njit(parallel=True, _nrt=False)(kernels.step_parallel.py_func)
    fresh_reset = njit(parallel=True, _nrt=False)(kernels.reset_parallel.py_func)
    serial, v_serial = _run(cfg, kernels.step_serial, kernels.reset_serial, cfg.horizon + 40)
    parallel, v_parallel = _run(cfg, fresh_step, fresh_reset, cfg.horizon + 40)
    assert v_serial.max() > 0  # the option was exercised: some episodes visited the point
    np.testing.assert_array_equal(v_serial, v_parallel)
    for name in serial.state._fields:
        np.testing.assert_array_equal(getattr(serial.state, name), getattr(parallel.state, name), err_msg=name)
