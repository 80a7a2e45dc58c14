"""Detection model (prisoner_escape.md §10) and the start camera (§5, §8)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.engine import BatchedEngine, kernels
from sim.world import World, build_world

from .conftest import frozen_pursuers, polar, stage, uniform_prisoner

# (beta, speed, c_v) -> r0, the spec's worked table.
TABLE = [
    (0.5, 15, 1.0, 93), (0.5, 15, 0.45, 43.5), (0.5, 15, 0.2, 21),
    (0.5, 7.5, 1.0, 48), (0.5, 7.5, 0.45, 23.25), (0.5, 7.5, 0.2, 12),
    (0.75, 15, 1.0, 138), (0.75, 15, 0.45, 63.75), (0.75, 15, 0.2, 30),
    (0.75, 7.5, 1.0, 70.5), (0.75, 7.5, 0.45, 33.375), (0.75, 7.5, 0.2, 16.5),
    (0.75, 0, 1.0, 3), (0.5, 0, 0.2, 3),
]


@pytest.fixture(scope="module")
def engine() -> BatchedEngine:
    return BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False)), 1)


@pytest.mark.parametrize(("beta", "speed", "cv", "r0"), TABLE)
def test_detection_radius_matches_the_spec_table(engine: BatchedEngine, beta, speed, cv, r0) -> None:
    assert kernels.detection_radius(engine.W, beta, cv, speed) == pytest.approx(r0)


def _lit_world(cfg, cv: float) -> World:
    """The same map with c_v = ``cv`` everywhere."""
    base = build_world(cfg)
    return World(cfg, np.full_like(base.visibility, cv), base.blocked, None, None, base.cameras)


# The spec's radii (prisoner_escape.md §12): helicopter 1073 / 486 / 219, search party 846 / 384 / 174 at
# c_v 1.0 / 0.45 / 0.2. A pursuer 2 cells inside its radius is seen, 2 cells outside it is not (the exact values,
# 1072.8 / 486.1 / 219.4 and 846 / 384 / 174, are more than 1 cell from either distance).
@pytest.mark.parametrize(("cv", "heli", "sp"), [(1.0, 1073, 846), (0.45, 486, 384), (0.2, 219, 174)])
@pytest.mark.parametrize("margin", [-2.0, 2.0], ids=["inside", "outside"])
def test_local_view_radii(cv: float, heli: int, sp: int, margin: float) -> None:
    cfg = frozen_pursuers(uniform_prisoner(start_camera=False))
    engine = BatchedEngine(cfg, 1, view="local", world=_lit_world(cfg, cv))
    engine.reset(seeds=[0])
    e = (100.0, 100.0)  # the helicopter due east, the search party due north: both stay on the map
    stage(engine, e, [(e[0] + heli + margin, e[1]), (e[0], e[1] + sp + margin)])
    engine.step(polar(0.0, 0.0))
    o, lay = engine.obs[0], engine.layout
    for unit, dx, dy in (("helicopter", heli + margin, 0.0), ("search_party", 0.0, sp + margin)):
        block = o[lay.slice(unit)]
        if margin < 0:
            assert block[:2] == pytest.approx([dx / 2428, dy / 2428], abs=1e-6), unit
        else:
            assert (block == -1).all(), unit


@pytest.mark.parametrize(("distance", "detected"), [(137.0, True), (138.0, True), (139.0, False)])
def test_pursuer_detects_within_r0_at_commanded_speed(engine: BatchedEngine, distance, detected) -> None:
    engine.reset(seeds=[3])
    # Evader moves 15 cells east (commanded speed 15: r0 = 138 on c_v 1); the helicopter waits at the given
    # distance from the evader's new cell, the search party far away.
    stage(engine, (1000.0, 300.0), [(1015.0 + distance, 300.0), (100.0, 2300.0)])
    engine.step(polar(15.0, 0.0))
    assert engine.state.evader_pos[0].tolist() == [1015.0, 300.0]
    assert bool(engine.state.detected_pursuer[0, 0]) is detected
    assert bool(engine.state.detected_hs[0]) is detected


def test_slowing_down_shrinks_the_radius(engine: BatchedEngine) -> None:
    engine.reset(seeds=[3])
    stage(engine, (1000.0, 300.0), [(1100.0, 300.0), (100.0, 2300.0)])
    engine.step(polar(7.5, np.pi / 2))  # r0 = 70.5 < ~100
    assert not engine.state.detected_hs[0]


def _half_dark_world(cfg) -> World:
    """c_v = 0.2 for x < 1200, 1.0 elsewhere."""
    base = build_world(cfg)
    vis = np.ones_like(base.visibility)
    vis[:1200, :] = 0.2
    return World(cfg, vis, base.blocked, None, None, base.cameras)


@pytest.mark.parametrize("at_detector", [True, False])
def test_cv_is_read_at_the_detectors_cell(at_detector: bool) -> None:
    cfg = frozen_pursuers(uniform_prisoner(start_camera=False, cv_at_detector=at_detector))
    engine = BatchedEngine(cfg, 1, world=_half_dark_world(cfg))
    engine.reset(seeds=[5])
    # Evader on a bright cell, search party on a dark one 40 cells away: r0 = 30 (dark detector) or 138.
    stage(engine, (1220.0, 300.0), [(100.0, 2300.0), (1180.0, 300.0)])
    engine.step(polar(15.0, np.pi / 2))  # moves to (1220, 315): 42.7 from the search party
    assert bool(engine.state.detected_pursuer[0, 1]) is (not at_detector)


def test_start_camera_detects_at_reset_and_feeds_the_pursuers() -> None:
    engine = BatchedEngine(uniform_prisoner(), 4)
    engine.reset(seeds=[1, 2, 3, 4])
    s = engine.state
    assert s.detected_camera.all()
    assert s.pobs_has.all()
    np.testing.assert_array_equal(s.pobs, s.evader_pos)
    np.testing.assert_array_equal(s.start_camera, s.evader_pos)
    assert (s.detections == 0).all()  # camera detections never count


def test_start_camera_can_be_switched_off() -> None:
    engine = BatchedEngine(uniform_prisoner(start_camera=False), 4)
    engine.reset(seeds=[1, 2, 3, 4])
    assert not engine.state.detected_camera.any()


def test_fleeing_start_camera_sees_for_about_six_steps() -> None:
    engine = BatchedEngine(frozen_pursuers(uniform_prisoner()), 1)
    engine.reset(seeds=[11])
    stage(engine, (2200.0, 2100.0), [(100.0, 100.0), (100.0, 200.0)], clear_detection=False)
    seen = []
    for _ in range(10):
        engine.step(polar(15.0, np.pi))  # west, away from the start camera (r0 = 93 at c_v 1)
        seen.append(bool(engine.state.detected_camera[0]))
    assert seen == [True] * 6 + [False] * 4
