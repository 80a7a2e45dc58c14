"""Motion, termination, spawn, hideouts, observation and reward rules (prisoner_escape.md §3, §5-§7, §12, §14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.domains import PRISONER_ESCAPE
from sim.engine import BatchedEngine, kernels

from .conftest import frozen_pursuers, polar, stage, uniform_prisoner

M = (1600.0, 1800.0)


@pytest.fixture(scope="module")
def still() -> BatchedEngine:
    return BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False)), 1)


def _move(engine: BatchedEngine, p, heading, speed=15.0):
    return kernels.move(engine.W, p[0], p[1], math.cos(heading), math.sin(heading), speed, 15.0, False)


def test_mountain_outside_band_keeps_heading(still: BatchedEngine) -> None:
    nx, ny, vx, vy, _ = _move(still, (M[0] + 200.0, M[1]), math.pi)  # q at 185 from the centre
    assert (nx, ny) == (M[0] + 185.0, M[1])
    assert (vx, vy) == pytest.approx((-15.0, 0.0))


def test_mountain_inner_band_steps_straight_away(still: BatchedEngine) -> None:
    nx, ny, vx, vy, _ = _move(still, (M[0], M[1] + 145.0), -math.pi / 2)  # q at 130 < 140
    assert (nx, ny) == (M[0], M[1] + 160.0)
    assert (vx, vy) == pytest.approx((0.0, -15.0))  # observations report the undeflected vector


def test_mountain_outer_band_slides_along_the_tangent(still: BatchedEngine) -> None:
    # From 165 east of the centre heading west-north-west: q lands in [140, 160) heading inward -> tangent.
    p = (M[0] + 165.0, M[1])
    heading = math.pi - 0.3
    nx, ny, _, _, _ = _move(still, p, heading)
    assert (nx, ny) == (p[0], p[1] + 15.0)  # tangent closest to the heading is +y (pi/2)


def test_mountain_band_moving_outward_is_not_deflected(still: BatchedEngine) -> None:
    p = (M[0] + 141.0, M[1])
    nx, ny, _, _, _ = _move(still, p, 0.2)  # q is still within 160 but heads away
    assert (nx, ny) == (round(p[0] + 15 * math.cos(0.2)), round(p[1] + 15 * math.sin(0.2)))


def test_positions_round_and_clip_to_the_map(still: BatchedEngine) -> None:
    nx, ny, _, _, _ = _move(still, (2420.0, 5.0), -math.pi / 4)
    assert (nx, ny) == (2427.0, 0.0)


@pytest.mark.parametrize(("offset", "near"), [(61.0, True), (62.0, False)])
def test_reach_radius_is_61(still: BatchedEngine, offset: float, near: bool) -> None:
    still.reset(seeds=[1])
    h = still.state.hideouts[0, 1].copy()
    stage(still, (h[0] + offset, h[1]), [(2400.0, 2400.0), (2400.0, 10.0)])
    still.step(polar(0.0, 0.0))
    assert bool(still.state.latch[0]) is near
    assert not still.state.done[0]


def test_hideout_ends_the_episode_on_the_second_contact(still: BatchedEngine) -> None:
    still.reset(seeds=[2])
    h = still.state.hideouts[0, 2].copy()
    stage(still, (h[0] + 50.0, h[1]), [(2400.0, 2400.0), (2400.0, 10.0)])
    still.step(polar(0.0, 0.0))
    assert still.state.latch[0] and not still.state.done[0]
    still.step(polar(0.0, 0.0))
    s = still.state
    assert s.done[0] and s.terminated[0] and not s.truncated[0]
    assert s.success[0] and s.reached[0] == 2
    # Nothing moves. §15: the closest distance sums the nearer pursuer's distance over the non-final steps (one
    # here) and divides by T = 2.
    e = (h[0] + 50.0, h[1])
    nearest = min(math.hypot(e[0] - 2400.0, e[1] - 2400.0), math.hypot(e[0] - 2400.0, e[1] - 10.0))
    assert still.metrics(0) == {"score": 50.0, "detections": 0, "success": 1.0, "time": 2,
                                "closest_distance": pytest.approx(nearest / 2, rel=1e-12)}


def test_without_the_latch_the_first_contact_ends_it() -> None:
    engine = BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False, hideout_latch=False)), 1)
    engine.reset(seeds=[2])
    h = engine.state.hideouts[0, 0].copy()
    stage(engine, (h[0] + 50.0, h[1]), [(2400.0, 2400.0), (2400.0, 10.0)])
    engine.step(polar(0.0, 0.0))
    assert engine.state.done[0] and engine.state.success[0]


def test_timeout_at_400(still: BatchedEngine) -> None:
    still.reset(seeds=[4])
    stage(still, (1200.0, 1200.0), [(2400.0, 2400.0), (2400.0, 10.0)])
    for t in range(1, 401):
        assert not still.state.done[0]
        still.step(polar(0.0, 0.0))
        assert still.state.t[0] == t
    s = still.state
    assert s.done[0] and s.truncated[0] and not s.terminated[0] and not s.success[0]
    assert still.metrics(0)["score"] == -50.0 - s.detections[0]
    with pytest.raises(RuntimeError, match="reset"):
        still.step(polar(0.0, 0.0))


def test_spawn_box_and_hideout_draws() -> None:
    engine = BatchedEngine(PRISONER_ESCAPE, 256)
    engine.reset(seeds=np.arange(256))
    s = engine.state
    assert s.evader_pos.min() >= 2078 and s.evader_pos.max() <= 2427
    assert len(np.unique(s.evader_pos[:, 0])) > 100  # uniform integers, not a fixed point
    known = set(PRISONER_ESCAPE.hideouts_known)
    unknown = set(PRISONER_ESCAPE.hideouts_unknown)
    assert len(known) == len(unknown) == 10 and (323.0, 1623.0) in known and (279.0, 477.0) in unknown
    seen_known: set[tuple[float, float]] = set()
    for b in range(256):
        hs = [tuple(h) for h in s.hideouts[b]]
        assert hs[0] in known and hs[1] in unknown and hs[2] in unknown and hs[1] != hs[2]
        assert s.hideout_known[b].tolist() == [1.0, 0.0, 0.0]
        seen_known.add(hs[0])
    assert seen_known == known
    lay = engine.layout
    assert (s.obs[:, lay.slice("hideout_0")][:, 0] == 1).all() and (s.obs[:, lay.slice("hideout_1")][:, 0] == 0).all()


def test_cameras_keep_the_duplicate_and_add_the_start_camera() -> None:
    positions = [(c.x, c.y) for c in PRISONER_ESCAPE.cameras]
    assert len(positions) == 49 and positions.count((2200.0, 2200.0)) == 2
    engine = BatchedEngine(PRISONER_ESCAPE, 1)
    assert engine.W.cameras.shape == (49, 2) and engine.W.start_camera


def test_observation_matches_the_worked_example() -> None:
    engine = BatchedEngine(uniform_prisoner(), 1)
    engine.reset(seeds=[0])
    s = engine.state
    s.hideouts[0] = [(1304, 624), (279, 477), (376, 1190)]
    s.pursuer_pos[0] = [(416, 577), (2036, 1099)]
    s.pursuer_vel[0] = 0.0
    stage(engine, (2116.0, 2335.0), clear_detection=False)
    expected = [0, 1, -0.334, -0.705, 0, -0.757, -0.765, 0, -0.717, -0.472, -0.2125, -0.2203, 0.8715, 0.9617, 0, 0,
                -0.700, -0.724, 0, 0, -0.033, -0.509, 0, 0, 1.0]
    np.testing.assert_allclose(s.obs[0], expected, atol=6e-4)
    assert engine.layout.size == 25
    assert BatchedEngine(PRISONER_ESCAPE, 1, waypoints=True).layout.size == 27


def test_local_view_hides_pursuers_beyond_the_evaders_radius() -> None:
    engine = BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False)), 1, view="local")
    engine.reset(seeds=[0])
    # Helicopter radius 1073 (seen at 1000), search party 846 (hidden at 900).
    stage(engine, (1200.0, 1200.0), [(1200.0, 2200.0), (300.0, 1200.0)])
    engine.step(polar(0.0, 0.0))
    o, lay = engine.obs[0], engine.layout
    assert (o[lay.slice("search_party")] == -1).all()
    assert o[lay.slice("helicopter")][:2] == pytest.approx([0.0, 1000 / 2428], abs=1e-6)


def test_rl_reward_pays_the_bonus_on_latch_and_final_steps() -> None:
    for every, total in [(True, 100.0), (False, 50.0)]:
        cfg = frozen_pursuers(uniform_prisoner(start_camera=False))
        cfg = cfg.with_options(reward=cfg.reward.__class__(bonus_on_every_near_step=every))
        engine = BatchedEngine(cfg, 1, reward="rl")
        engine.reset(seeds=[2])
        h = engine.state.hideouts[0, 0].copy()
        stage(engine, (h[0] + 40.0, h[1]), [(2400.0, 2400.0), (2400.0, 10.0)])
        rewards = []
        while not engine.state.done[0]:
            engine.step(polar(0.0, 0.0))
            rewards.append(engine.state.reward[0])
        assert sum(rewards) == total


def test_rl_reward_penalises_the_mountain_and_the_timeout() -> None:
    engine = BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False)), 1, reward="rl")
    engine.reset(seeds=[2])
    stage(engine, (1600.0, 1950.0), [(2400.0, 2400.0), (2400.0, 10.0)])  # 150 from the centre
    engine.step(polar(0.0, 0.0))
    assert engine.state.reward[0] == -1.0
    stage(engine, (1000.0, 1000.0))
    engine.state.t[0] = 399
    engine.step(polar(0.0, 0.0))
    assert engine.state.truncated[0] and engine.state.reward[0] == -50.0


def test_piece_reward_and_waypoint_bookkeeping() -> None:
    engine = BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False)), 1, reward="piece", waypoints=True)
    engine.distance_coef = 1.0
    engine.reset(seeds=[0])
    stage(engine, (1000.0, 1000.0), [(2400.0, 2400.0), (2400.0, 10.0)])
    path = np.stack([np.linspace(1000, 1900, 10), np.full(10, 1000.0)], axis=1)
    engine.set_waypoints([0], path[None])
    engine.step(polar(15.0, 0.0))  # at (1015, 1000): 85 from waypoint 1 at (1100, 1000)
    assert engine.state.reward[0] == pytest.approx(-2.5 * 85 / 2428)
    assert engine.state.wp_index[0] == 1
    stage(engine, (1095.0, 1000.0))
    engine.step(polar(0.0, 0.0))
    assert engine.state.reward[0] == 13.0
    wp = engine.obs[0][engine.layout.slice("waypoint")]
    assert wp == pytest.approx([5 / 2428, 0.0])  # this step's observation still shows the reached waypoint
    assert engine.state.wp_index[0] == 2
    engine.state.wp_index[0] = 9
    stage(engine, (1900.0, 1000.0))
    engine.step(polar(0.0, 0.0))
    assert engine.state.wp_index[0] == 9  # saturates at the last waypoint


def test_score_identity_over_random_episodes() -> None:
    engine = BatchedEngine(PRISONER_ESCAPE, 64, reward="rl")
    engine.reset(seeds=np.arange(1_000_001, 1_000_065))
    rng = np.random.default_rng(0)
    while not engine.state.done.all():
        engine.step_live(np.stack([np.full(64, 15.0), rng.uniform(-np.pi, -np.pi / 2, 64)], axis=1))
    for b in range(64):
        m = engine.metrics(b)
        assert m["score"] == 50 * m["success"] - 50 * (1 - m["success"]) - m["detections"]
        assert m["time"] <= 400 and (m["success"] == 1.0) == (m["time"] < 400)
        assert m["detections"] <= m["time"] - 1


def test_mask_motion_instead_of_circle_deflection() -> None:
    engine = BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False, circle_deflection=False)), 1)
    # Heading into the mask's west arm from 5 cells outside: the move is turned aside (no cell of the mask entered);
    # with circle deflection the same move would be pushed back out of the 140-cell circle instead.
    p = (1498.0, 1800.0)
    nx, ny, _, _, hit = kernels.move(engine.W, p[0], p[1], 1.0, 0.0, 15.0, 15.0, True)
    assert hit and engine.world.blocked[int(nx), int(ny)] == 0
    # Off the mask, moves are exact even inside the circle, where deflection would push the mover away.
    nx, ny, _, _, hit = kernels.move(engine.W, 1700.0, 1700.0, 0.0, 1.0, 15.0, 15.0, True)
    assert (nx, ny, hit) == (1700.0, 1715.0, False)
    circle = BatchedEngine(frozen_pursuers(uniform_prisoner(start_camera=False)), 1)
    assert kernels.move(circle.W, 1700.0, 1700.0, 0.0, 1.0, 15.0, 15.0, True)[:2] == (1711.0, 1689.0)


def test_detection_offset_quirk() -> None:
    paper = BatchedEngine(uniform_prisoner(detection_offset=12.0), 1)  # alpha (beta c_v s + eta), alpha 12, eta 1
    assert kernels.detection_radius(paper.W, 0.75, 1.0, 15.0) == pytest.approx(147.0)
