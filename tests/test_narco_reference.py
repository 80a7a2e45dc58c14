"""Narco Interdiction as its reference's code has it (narco_interdiction.md §0; docs/sim.md, Narco): no sensors and
no fix at reset, c_v = wave height / 15 and 0 on land, the probabilistic fall-off of the detection radius, and a
plane kept off land that recharges and keeps looking."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim.domains import NARCO_INTERDICTION, get_domain
from sim.engine import BatchedEngine, kernels
from sim.world import get_world

from .conftest import frozen_pursuers, polar, uniform_prisoner

N = 4000  # episodes per distance: a share's standard error is at most 0.008


def _seen_at(distance: float, falloff: bool = True, seeds: np.ndarray | None = None) -> np.ndarray:
    """Whether the helicopter (beta 0.75) sees the evader, which moved 15 cells east on c_v = 1 (r0 = 138, so
    b = 46), with the helicopter waiting ``distance`` cells beyond its new cell; one flag per episode."""
    cfg = frozen_pursuers(uniform_prisoner(start_camera=False, detection_falloff=falloff))
    seeds = np.arange(N) if seeds is None else seeds
    engine = BatchedEngine(cfg, len(seeds))
    engine.reset(seeds=seeds)
    s = engine.state
    s.evader_pos[:] = (1000.0, 300.0)
    s.pursuer_pos[:, 0] = (1015.0 + distance, 300.0)
    s.pursuer_pos[:, 1] = (100.0, 2300.0)
    s.pobs_has[:] = False
    kernels.refresh_obs(engine.W, engine.P, s, np.arange(len(seeds)))
    engine.step(polar(15.0, 0.0, len(seeds)))
    assert (s.evader_pos == (1015.0, 300.0)).all()
    return s.detected_pursuer[:, 0].copy()


@pytest.mark.parametrize(("distance", "share"), [
    (0.0, 1.0), (45.0, 1.0),  # certain within b = 46
    (69.0, 0.75), (92.0, 0.5), (115.0, 0.25),  # 1 - (d - b) / (2 b)
    (139.0, 0.0), (400.0, 0.0),  # never beyond r0 = 138
])
def test_the_fall_off_sees_with_the_references_probability(distance: float, share: float) -> None:
    seen = _seen_at(distance)
    assert seen.mean() == pytest.approx(share, abs=0.03)


def test_without_the_fall_off_the_radius_is_a_hard_edge() -> None:
    assert _seen_at(137.0, falloff=False).all() and not _seen_at(139.0, falloff=False).any()
    assert _seen_at(92.0, falloff=False).all()


def test_the_fall_off_draws_from_the_episodes_own_stream() -> None:
    seeds = np.arange(10_000, 10_400)
    a, b = _seen_at(92.0, seeds=seeds), _seen_at(92.0, seeds=seeds)
    np.testing.assert_array_equal(a, b)  # a seed replays its draws
    shifted = _seen_at(92.0, seeds=seeds[::-1])  # and its position in the batch does not matter
    np.testing.assert_array_equal(a, shifted[::-1])
    assert (a != _seen_at(92.0, seeds=seeds + 1)).any()


def test_narco_has_no_sensors_and_sees_nothing_at_reset() -> None:
    assert NARCO_INTERDICTION.cameras == () and NARCO_INTERDICTION.seeded_cameras is None
    assert not NARCO_INTERDICTION.start_camera
    engine = BatchedEngine(NARCO_INTERDICTION, 64)
    engine.reset(seeds=np.arange(64))
    s = engine.state
    assert not s.pobs_has.any() and not s.detected_hs.any() and not s.detected_camera.any()
    # a smuggler at rest is seen by nothing: the radius has no constant term
    before = s.detections.copy()
    engine.step(polar(0.0, 0.0, 64))
    assert not s.detected_hs.any()
    np.testing.assert_array_equal(s.detections, before)


def test_narco_visibility_is_the_wave_height_over_15_and_zero_on_land() -> None:
    world = get_world(NARCO_INTERDICTION)
    assert world.land is not None
    water = world.land == 0
    assert (world.visibility[~water] == 0.0).all()
    h = world.wave_height()
    assert h is not None and np.isnan(h[~water]).all()
    np.testing.assert_allclose(h[water], world.visibility[water].astype(np.float64) * 15.0)
    lo, hi = NARCO_INTERDICTION.terrain.wave_range
    assert lo - 1e-5 <= h[water].min() and h[water].max() <= hi + 1e-5
    # about the reference's c_v over water at t = 0: median 0.148, p10 0.118, p90 0.186
    p10, p50, p90 = np.percentile(world.visibility[water], [10, 50, 90])
    assert abs(p10 - 0.118) < 0.01 and abs(p50 - 0.148) < 0.01 and abs(p90 - 0.186) < 0.01


def test_the_plane_spawns_and_flies_on_water_only() -> None:
    world = get_world(NARCO_INTERDICTION)
    assert world.land is not None
    plane = [p.name for p in NARCO_INTERDICTION.pursuers].index("plane")
    engine = BatchedEngine(NARCO_INTERDICTION, 32)
    engine.reset(seeds=np.arange(200, 232))
    rng = np.random.default_rng(0)
    for _ in range(NARCO_INTERDICTION.horizon):
        x, y = np.rint(engine.state.pursuer_pos[:, plane]).astype(int).T
        assert not world.land[x, y].any()
        engine.step_live(np.stack([np.full(32, 30.0), rng.uniform(-np.pi, np.pi, 32)], axis=1))


@pytest.mark.parametrize("keeps_looking", [True, False])
def test_a_recharging_plane_stands_still_and_keeps_looking_as_the_reference_does(keeps_looking: bool) -> None:
    cfg = NARCO_INTERDICTION
    plane = [p.name for p in cfg.pursuers].index("plane")
    assert (cfg.pursuers[plane].battery, cfg.pursuers[plane].recharge) == (200, 40)
    if not keeps_looking:
        cfg = cfg.with_options(pursuers=tuple(replace(p, detects_while_recharging=False) for p in cfg.pursuers))
    engine = BatchedEngine(cfg, 1)
    engine.reset(seeds=[7])
    s = engine.state
    s.t[0] = 210  # the next step, 211, lies in the recharge window [200, 240)
    ex, ey = s.evader_pos[0]
    s.pursuer_pos[0, plane] = (ex + 30.0, ey + 5.0)  # 5 cells from where the evader steps: well inside b
    for u in range(len(cfg.pursuers)):
        if u != plane:
            s.pursuer_pos[0, u] = (7000.0, 100.0)
    parked = s.pursuer_pos[0, plane].copy()
    engine.step(polar(30.0, 0.0))
    assert s.evader_pos[0].tolist() == [ex + 30.0, ey]  # open sea around the start box: nothing deflects it
    np.testing.assert_array_equal(s.pursuer_pos[0, plane], parked)
    assert bool(s.detected_pursuer[0, plane]) is keeps_looking


def test_the_first_build_is_kept_as_a_variant() -> None:
    first = get_domain("narco_interdiction_sensors")
    assert first.start_camera and first.seeded_cameras is not None and first.seeded_cameras.count == 40
    assert not first.detection_falloff and first.detection_offset == 3.0
    assert first.model_domain == "narco_interdiction"
    assert not first.pursuers[0].avoids_land and first.pursuers[0].battery is None
