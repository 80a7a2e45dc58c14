"""The pursuit heuristic (prisoner_escape.md §11): point-wise trip, intercept geometry, latency, spiral."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.engine import BatchedEngine, kernels

from .conftest import polar, stage, uniform_prisoner

HELI, SP = 0, 1


def _queue(engine: BatchedEngine, u: int, b: int = 0) -> list[tuple[int, float, float, float, float]]:
    s = engine.state
    h, n = s.q_head[b, u], s.q_len[b, u]
    return [(int(s.q_kind[b, u, k]), *s.q_a[b, u, k], s.q_fast[b, u, k], s.q_slow[b, u, k]) for k in range(h, h + n)]


def _engine(**changes) -> BatchedEngine:
    return BatchedEngine(uniform_prisoner(**changes), 1)


def test_first_detection_sends_every_unit_point_wise_to_it() -> None:
    engine = _engine()
    engine.reset(seeds=[7])
    start = engine.state.evader_pos[0].copy()
    engine.step(polar(0.0, 0.0))  # acts on the reset observation: the start camera's detection at t = 0
    assert engine.state.hist_n[0] == 1
    assert engine.state.hist[0, 1].tolist() == [*start.tolist(), 0.0]
    for u in (HELI, SP):
        q = _queue(engine, u)
        assert len(q) == 1 and q[0][0] == kernels.LEG_GOTO and q[0][1:3] == tuple(start)


def test_one_step_latency() -> None:
    engine = _engine(start_camera=False)
    engine.reset(seeds=[8])
    # The search party 40 cells away sees the evader at speed 15 (r0 = 138) after both moved.
    stage(engine, (1000.0, 600.0), [(2300.0, 100.0), (1000.0, 640.0)])
    before = _queue(engine, HELI)
    engine.step(polar(15.0, -math.pi / 2))
    assert engine.state.detected_hs[0] and engine.state.pobs_has[0]
    assert engine.state.hist_n[0] == 0 and _queue(engine, HELI)[:1] == before[:1]  # not yet acted upon
    seen_at = engine.state.evader_pos[0].copy()
    engine.step(polar(15.0, -math.pi / 2))
    assert engine.state.hist_n[0] == 1
    assert engine.state.hist[0, 1].tolist() == [*seen_at.tolist(), 1.0]
    assert _queue(engine, HELI)[0][1:3] == tuple(seen_at)


def _intercept(engine: BatchedEngine, unit_pos, p, v, phi, u=SP) -> list:
    engine.reset(seeds=[1])
    engine.state.pursuer_pos[0, u] = unit_pos
    kernels.plan_intercept(engine.W, engine.P, engine.H, engine.state, 0, u, p[0], p[1], v, phi)
    return _queue(engine, u)


def test_intercept_pursuer_first_meets_head_on() -> None:
    engine = _engine()
    # Evader at P = (500, 1000) heading +x at 15; search party (V = 20) at (1500, 1300): F = (1500, 1000) ahead.
    q = _intercept(engine, (1500.0, 1300.0), (500.0, 1000.0), 15.0, 0.0)
    d_pf, t_b = 1000.0, 300.0 / 20.0
    assert t_b <= 1000.0 / 15.0  # the pursuer gets there first
    qq = (d_pf - 15.0 * t_b - 200.0) / (20.0 + 15.0)
    assert q[0][:3] == (kernels.LEG_GOTO, 1500.0, 1000.0)
    assert q[1][0] == kernels.LEG_DIRECTION
    assert q[1][1:3] == pytest.approx((-1.0, 0.0))  # back toward the evader
    assert q[1][3] == pytest.approx(qq - 1.0) and q[1][4] == 8.0  # n_fast and the 'meet' speed


def test_intercept_evader_first_chases_along_its_heading() -> None:
    engine = _engine()
    # F = (600, 1000) is 100 ahead of P but the search party is 900 from it.
    q = _intercept(engine, (600.0, 1900.0), (500.0, 1000.0), 15.0, 0.0)
    t_b = 900.0 / 20.0
    qq = (15.0 * t_b - 100.0 - 30.0) / (20.0 - 15.0)
    assert q[0][:3] == (kernels.LEG_GOTO, 600.0, 1000.0)
    assert q[1][1:3] == pytest.approx((1.0, 0.0)) and q[1][3] == pytest.approx(qq - 1.0) and q[1][4] == 22.0


def test_intercept_behind_goes_to_the_detection_then_chases() -> None:
    engine = _engine()
    phi = math.pi / 4
    q = _intercept(engine, (300.0, 900.0), (1000.0, 1000.0), 10.0, phi)
    d_bp = math.hypot(700.0, 100.0)
    qq = (10.0 * d_bp / 20.0 - 30.0) / (20.0 - 10.0)
    assert q[0][:3] == (kernels.LEG_GOTO, 1000.0, 1000.0)
    assert q[1][1:3] == pytest.approx((math.cos(phi), math.sin(phi))) and q[1][3] == pytest.approx(qq - 1.0)


def test_intercept_close_unit_and_stationary_evader_go_point_wise() -> None:
    engine = _engine()
    assert [x[:3] for x in _intercept(engine, (1010.0, 1000.0), (1000.0, 1000.0), 10.0, 0.3)] == [(1, 1000.0, 1000.0)]
    assert [x[:3] for x in _intercept(engine, (100.0, 100.0), (1000.0, 1000.0), 0.0, 0.3)] == [(1, 1000.0, 1000.0)]


@pytest.mark.parametrize("x_only", [True, False])
def test_x_only_ahead_quirk(x_only: bool) -> None:
    engine = BatchedEngine(uniform_prisoner(heuristic=replace(uniform_prisoner().heuristic, x_only_ahead_test=x_only)),
                           1)
    # F - P is parallel to u, so the x-only test differs from the full one only through rounding: heading due
    # north, F.x rounds onto P.x and the x-only test calls an F that is ahead "behind".
    phi = math.pi / 2
    p = (1000.0, 1000.0)
    q = _intercept(engine, (1300.0, 1700.0), p, 10.0, phi)
    ux, uy = math.cos(phi), math.sin(phi)
    s = (1300 - p[0]) * ux + (1700 - p[1]) * uy
    f = (round(p[0] + s * ux), round(p[1] + s * uy))
    full_ahead = (f[0] - p[0]) * ux + (f[1] - p[1]) * uy > 0
    x_ahead = (f[0] - p[0]) * ux > 0
    assert full_ahead != x_ahead  # the case separates the two tests
    ahead = x_ahead if x_only else full_ahead
    target = q[0][1:3]
    assert target == ((float(f[0]), float(f[1])) if ahead else p)


@pytest.mark.parametrize("inverted", [True, False])
def test_spiral_condition_quirk(inverted: bool) -> None:
    engine = BatchedEngine(uniform_prisoner(heuristic=replace(uniform_prisoner().heuristic,
                                                              inverted_spiral_condition=inverted)), 1)
    engine.reset(seeds=[1])
    for anchor, far in [((500.0, 500.0), True), ((1650.0, 1650.0), False)]:
        kernels.clear_queue(engine.state, 0, SP)
        kernels.plan_spiral(engine.W, engine.P, engine.H, engine.state, 0, SP, anchor[0], anchor[1])
        q = _queue(engine, SP)
        random_first = far == inverted
        # Both anchors lie more than 308 cells (the last side, 44 * 7) from every edge: all 14 corners are queued,
        # after the random leg when there is one.
        corners = [x for x in q if x[0] == kernels.LEG_SPIRAL]
        assert len(q) == 14 + random_first and q[random_first:] == corners
        assert (q[0][0] == kernels.LEG_GOTO) is random_first
        if far:  # away from the mountain the corners are exact: 44 * k along +x, +y, -x, -y
            w = np.array(anchor)
            for i, c in enumerate(corners):
                k = i // 2 + 1
                w = w + 44 * k * np.array([(1, 0), (0, 1), (-1, 0), (0, -1)][i % 4])
                assert c[1:3] == tuple(w)


def test_goto_targets_near_the_mountain_are_redrawn() -> None:
    engine = _engine()
    engine.reset(seeds=[1])
    for _ in range(20):
        kernels.clear_queue(engine.state, 0, SP)
        kernels.push_goto(engine.W, engine.P, engine.H, engine.state, 0, SP, 1600.0, 1800.0, kernels.LEG_GOTO)
        g = _queue(engine, SP)[0][1:3]
        assert math.hypot(g[0] - 1600, g[1] - 1800) > 161 and abs(g[0] - 1600) <= 200 and abs(g[1] - 1800) <= 200


def test_arrival_pops_the_leg_and_starts_a_spiral() -> None:
    engine = _engine(start_camera=False)
    engine.reset(seeds=[1])
    stage(engine, (2400.0, 2400.0), [(100.0, 2300.0), (500.0, 500.0)])
    kernels.clear_queue(engine.state, 0, SP)
    kernels.push_goto(engine.W, engine.P, engine.H, engine.state, 0, SP, 505.0, 500.0, kernels.LEG_GOTO)
    engine.step(polar(0.0, 0.0))
    assert engine.state.pursuer_pos[0, SP].tolist() == [500.0, 500.0]  # zero speed on the arrival step
    q = _queue(engine, SP)
    assert q[0][0] == kernels.LEG_GOTO and q[1][0] == kernels.LEG_SPIRAL  # far from the mountain: random leg first


def test_without_latency_pursuers_act_on_this_steps_detection() -> None:
    engine = _engine(start_camera=False, pursuer_latency=False)
    engine.reset(seeds=[8])
    stage(engine, (1000.0, 600.0), [(2300.0, 100.0), (1000.0, 640.0)])
    engine.step(polar(15.0, -math.pi / 2))
    seen_at = engine.state.evader_pos[0].copy()
    assert engine.state.hist_n[0] == 1 and engine.state.hist[0, 1].tolist() == [*seen_at.tolist(), 1.0]
    assert _queue(engine, HELI)[0][1:3] == tuple(seen_at)
