"""The classical planner (``models.costmap_planner``) and the training support (``models.training_support``)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from models.costmap_planner import (
    _LOOSER,
    _MOVES,
    _VIA,
    COST_RATIO,
    LENGTH_WEIGHT,
    _chain,
    _floor_div,
    _search,
    _segment,
    _segment_from,
    _straighten,
    blocked_pixels,
    line_integral,
    plan_on_grid,
    polyline_length,
    pooled,
    shortfall,
    spread,
)
from models.dataset import episode_conditions
from models.diffusion.geometry import PathGeometry
from models.training_support import load_support
from service.byte_cache import ByteBoundedCache
from sim.domains import get_domain

RES = 10.0


def _open(rows: int = 60, cols: int = 80) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((rows, cols)), np.zeros((rows, cols), dtype=bool)


def test_on_an_empty_grid_the_route_is_the_straight_line() -> None:
    grid, blocked = _open()
    start, goal = np.array([15.0, 25.0]), np.array([765.0, 555.0])
    route = plan_on_grid(grid, blocked, RES, start, goal[None], 10, factor=1)
    assert route.reached.all()
    straight = float(np.hypot(*(goal - start)))
    assert polyline_length(route.paths)[0] == pytest.approx(straight, rel=1e-6)
    assert route.objective[0] == pytest.approx(LENGTH_WEIGHT * straight, rel=1e-6)
    assert np.array_equal(route.paths[0, 0], start) and np.array_equal(route.paths[0, -1], goal)
    gaps = np.hypot(*np.diff(route.paths[0], axis=0).T)
    assert gaps.max() - gaps.min() < 1e-6  # evenly spaced: the paper's scoring reads it as a line integral


def test_a_wall_is_passed_through_its_gap_and_never_crossed() -> None:
    grid, blocked = _open()
    blocked[:, 40] = True
    blocked[5:7, 40] = False  # the gap, near the north edge (rows count from the north)
    route = plan_on_grid(grid, blocked, RES, np.array([100.0, 300.0]), np.array([[700.0, 300.0]]), 10, factor=1)
    path = route.paths[0]
    dense = np.concatenate([np.linspace(a, b, 200) for a, b in itertools.pairwise(path)])
    rows = (60 - 1 - dense[:, 1] // RES).astype(int)
    cols = (dense[:, 0] // RES).astype(int)
    assert not blocked[rows, cols].any()
    assert rows[np.argmin(np.abs(cols - 40))] in (5, 6)


def test_risk_is_avoided_when_the_detour_is_cheaper_and_taken_when_not() -> None:
    grid, blocked = _open()
    grid[:, 38:42] = 1.0  # a risky band north to south, no gap
    grid[50:, 38:42] = 0.0  # except in the south
    start, goal = np.array([100.0, 450.0]), np.array([700.0, 450.0])
    # At 0.01 per cell, 700 cells of detour (7) are cheaper than 40 cells of risk 1 (40): down to the safe crossing.
    around = plan_on_grid(grid, blocked, RES, start, goal[None], 10, factor=1, weight=0.01)
    assert around.paths[0, :, 1].min() < 100
    # At the default 1 per cell the detour costs 700: straight across.
    through = plan_on_grid(grid, blocked, RES, start, goal[None], 10, factor=1)
    assert polyline_length(through.paths)[0] < 1.01 * 600
    assert around.objective[0] < line_integral(through.paths, grid, RES, 0.01)[0]
    assert through.objective[0] < line_integral(around.paths, grid, RES)[0]


def test_an_unreachable_target_is_reported_not_invented() -> None:
    grid, blocked = _open()
    blocked[:, 40] = True
    route = plan_on_grid(grid, blocked, RES, np.array([100.0, 300.0]), np.array([[700.0, 300.0], [200.0, 100.0]]), 10)
    assert route.reached.tolist() == [False, True] and np.isnan(route.paths[0]).all()


def test_pooling_keeps_blocked_blocks_and_mean_costs() -> None:
    grid, blocked = _open(5, 5)
    grid[0, 0], blocked[4, 4] = 4.0, True
    g, b = pooled(grid, blocked, 2)
    assert g.shape == (3, 3) and g[0, 0] == 1.0 and b[2, 2] and b.sum() == 1


def test_spread_keeps_corners_and_gives_long_edges_more_waypoints() -> None:
    corner = np.array([[0.0, 0.0], [900.0, 0.0], [900.0, 100.0]])
    out = spread(corner, 10)
    assert len(out) == 10 and any(np.array_equal(p, [900.0, 0.0]) for p in out)
    assert sum(p[1] == 0.0 for p in out) == 9  # nine of ten on the long edge (the corner included)


def test_shortfall_names_a_much_worse_path_and_passes_a_good_one() -> None:
    grid, blocked = _open()
    start, goal = np.array([100.0, 300.0]), np.array([700.0, 300.0])
    route = plan_on_grid(grid, blocked, RES, start, goal[None], 10)
    usable = np.array([True])
    assert shortfall(route.paths[0], 0, route, usable, grid, RES) is None
    zigzag = np.linspace(start, goal, 10)
    zigzag[1:-1:2, 1] += 250.0
    reason = shortfall(zigzag, 0, route, usable, grid, RES)
    assert reason is not None and f"bound {COST_RATIO:g}" in reason


@pytest.mark.parametrize("domain", ["prisoner_escape", "narco_interdiction"])
def test_the_paper_domains_routes_keep_the_planners_clearance(domain: str) -> None:
    from models import load_planner

    cfg = get_domain(domain)
    planner = load_planner(domain)
    geometry: PathGeometry = planner.geometry
    rows, cols = int(np.ceil(cfg.height / RES)), int(np.ceil(cfg.width / RES))
    blocked = blocked_pixels(geometry, (rows, cols), RES)
    starts, hideouts, _ = episode_conditions(cfg, np.arange(5_000_000, 5_000_008))
    for s, h in zip(starts, hideouts, strict=True):
        route = plan_on_grid(np.full((rows, cols), 0.01), blocked, RES, s, h, planner.num_waypoints)
        assert route.reached.all() and (geometry.clearance(route.paths) > 0).all()


def test_training_support_holds_its_own_requests_and_names_what_lies_outside() -> None:
    cfg = get_domain("prisoner_escape")
    support = load_support("prisoner_escape")
    assert support is not None
    starts, hideouts, _ = episode_conditions(cfg, np.arange(0, 20))  # training seeds
    assert all(support.outside(s, h) is None for s, h in zip(starts, hideouts, strict=True))
    assert "start (200, 200)" in (support.outside(np.array([200.0, 200.0]), hideouts[0]) or "")
    assert "hideouts.1" in (support.outside(starts[0], np.array([hideouts[0, 0], [1200.0, 1200.0]])) or "")


def test_shortfall_names_a_path_as_long_as_the_route_but_through_more_risk() -> None:
    grid, blocked = _open()
    grid[28:31, :] = 0.05  # a faintly risky strip, rows 28-30 (y 290 to 320), along the way east
    start, goal = np.array([100.0, 280.0]), np.array([700.0, 280.0])
    route = plan_on_grid(grid, blocked, RES, start, goal[None], 10)
    assert route.paths[0, :, 1].max() < 290  # the route stays south of the strip
    strip = np.linspace(start, goal, 10)
    strip[1:-1, 1] = 305.0  # same start and goal, most of the way inside the strip: a few % dearer objective
    assert line_integral(strip[None], grid, RES)[0] < COST_RATIO * route.objective[0]
    reason = shortfall(strip, 0, route, np.array([True]), grid, RES)
    assert reason is not None and "no longer" in reason


def test_a_stored_search_from_the_hideout_gives_the_forward_searchs_route() -> None:
    rng = np.random.default_rng(3)
    grid = rng.uniform(0.0, 1.0, (60, 80))
    blocked = np.zeros(grid.shape, dtype=bool)
    blocked[10:50, 30] = True
    fields = ByteBoundedCache[object](2**20)
    goal = np.array([[700.0, 300.0]])
    for start in (np.array([100.0, 300.0]), np.array([150.0, 500.0]), np.array([50.0, 50.0])):
        forward = plan_on_grid(grid, blocked, RES, start, goal, 10)
        stored = plan_on_grid(grid, blocked, RES, start, goal, 10, cache=fields)
        assert stored.grid_objective[0] == pytest.approx(forward.grid_objective[0], rel=1e-9)
        assert stored.objective[0] == pytest.approx(forward.objective[0], rel=0.02)
    # the pooled grid, one search from the hideout and the straightening's jumps along it, which served all three
    assert len(fields) == 3


def test_a_segment_stops_early_only_past_its_bound() -> None:
    """String pulling asks whether a segment costs at most a bound; ``_segment`` stops summing once it is sure to
    exceed it. The answer to 'within the bound?' must be the full sum's, and a segment within it the full value."""
    rng = np.random.default_rng(5)
    cost = rng.random((60, 80))
    blocked = np.zeros((60, 80), dtype=bool)
    early = 0
    for _ in range(2000):
        x0, x1 = rng.uniform(0, 800, 2)
        y0, y1 = rng.uniform(0, 600, 2)
        full = _segment(cost, blocked, x0, y0, x1, y1, 0.5, 10.0, True)
        bound = full * rng.choice([0.5, 0.999999, 1.0, 1.0 + 1e-12, 2.0])
        got = _segment(cost, blocked, x0, y0, x1, y1, 0.5, 10.0, True, bound)
        assert (got <= bound) == (full <= bound)
        if full <= bound:
            assert got == full
        early += got == np.inf
    assert early > 500  # the early stop did happen


def _pulled_as_before(points: np.ndarray, cost: np.ndarray, blocked: np.ndarray, weight: float, count: int
                      ) -> list[int]:
    """The straightening as it was written first, one rung at a time and nothing kept: the oracle ``_straighten``
    must match, kept jumps and resumed segments and all."""
    along = np.concatenate([[0.0], np.cumsum([_segment(cost, blocked, *points[i - 1], *points[i], weight, RES, False)
                                              for i in range(1, len(points))])])
    for slack in (0.02, *_LOOSER):
        kept, i = [0], 0
        while i < len(points) - 1:
            best = i + 1
            for j in range(len(points) - 1, i + 1, -1):
                allowed = (along[j] - along[i]) * (1.0 + slack) + 1e-12
                if _segment(cost, blocked, *points[i], *points[j], weight, RES, True, allowed) <= allowed:
                    best = j
                    break
            kept.append(best)
            i = best
        if len(kept) <= count:
            break
    return kept


def test_the_straightening_keeps_its_answer_with_jumps_kept_across_requests() -> None:
    """The served route reuses the jumps of earlier requests down the same stored search, and sums the start's
    segments once for every rung of slacks: on rough grids, from many random starts to one hideout, each answer is
    the one the plain straightening gives."""
    rng = np.random.default_rng(11)
    rungs = np.array((0.02, *_LOOSER))
    differing = 0
    for trial in range(4):
        cost = rng.gamma(0.5, 0.02, (50, 70)) * (1 + 20 * (rng.random((50, 70)) < 0.05))
        blocked = rng.random((50, 70)) < 0.04
        target = (int(rng.integers(0, 50)), int(rng.integers(0, 70)))
        none = np.zeros(0, np.int64)
        dist, parent = _search(cost, blocked, *target, none, none, _MOVES, _VIA, 0.01, RES, True)
        jumps = np.zeros((len(rungs), cost.size), np.int32)
        for _ in range(60):
            sr, sc = int(rng.integers(0, 50)), int(rng.integers(0, 70))
            if not np.isfinite(dist[sr * 70 + sc]):
                continue
            nodes = _chain(parent, sr * 70 + sc, target[0] * 70 + target[1])
            rr, cc = np.divmod(nodes, 70)
            points = np.stack([(cc + 0.5) * RES, (50 - rr - 0.5) * RES], axis=1)
            points[0] += rng.uniform(-RES / 2, RES / 2, 2)  # a start anywhere in its pixel
            if len(points) < 3:
                continue
            count = int(rng.integers(3, 12))
            got = _straighten(points, nodes, cost, blocked, 0.01, RES, rungs, count, jumps)
            want = _pulled_as_before(points, cost, blocked, 0.01, count)
            assert got.tolist() == want, (trial, sr, sc)
            differing += len(want) < len(points)
        assert (jumps > 0).sum() > 50  # jumps were kept, and read by the later starts
    assert differing > 100  # the straightening did straighten


def test_the_fast_floor_division_is_the_exact_one() -> None:
    """``_floor_div`` answers ``y // resolution`` from a product; at and beside every multiple of the resolution,
    where the product's rounding could mislead it, it must still give the exact floor."""
    rng = np.random.default_rng(2)
    for resolution in (10.0, 7.5, 0.1, 12.3, 1 / 3):
        base = rng.integers(-5, 100_000, 3000) * resolution
        ys = np.concatenate([base, np.nextafter(base, -np.inf), np.nextafter(base, np.inf),
                             rng.uniform(-50.0, 1e6, 3000)])
        got = np.array([_floor_div(float(y), resolution, 1.0 / resolution) for y in ys])
        assert np.array_equal(got, ys // resolution), resolution


def test_a_segment_resumed_under_a_larger_bound_sums_what_a_fresh_one_does() -> None:
    rng = np.random.default_rng(8)
    cost = rng.random((60, 80))
    blocked = rng.random((60, 80)) < 0.002
    resumed = 0
    for _ in range(500):
        ends = (*rng.uniform(0, 800, 1), *rng.uniform(0, 600, 1), *rng.uniform(0, 800, 1), *rng.uniform(0, 600, 1))
        full = _segment(cost, blocked, *ends, 0.5, RES, True)
        first, so_far = 0, 0.0
        for bound in [*sorted(rng.uniform(0, 2, 3) * (full if np.isfinite(full) else 400.0)), np.inf]:
            value, first, so_far = _segment_from(cost, blocked, *ends, 0.5, RES, True, bound, first, so_far)
            if first < 0 or value <= bound:
                break
            resumed += 1
        assert value == full
    assert resumed > 300


def _spread_as_before(polyline: np.ndarray, count: int) -> np.ndarray:
    """``spread`` as it was written first, in numpy: the oracle the numba one is held to, bit for bit."""
    pts = np.asarray(polyline, dtype=np.float64)
    while len(pts) > count:
        a, b, c = pts[:-2], pts[1:-1], pts[2:]
        gain = np.hypot(*(b - a).T) + np.hypot(*(c - b).T) - np.hypot(*(c - a).T)
        pts = np.delete(pts, 1 + int(np.argmin(gain)), axis=0)
    edges = np.hypot(*np.diff(pts, axis=0).T)
    share = np.ones(len(edges), dtype=np.int64)
    extra = count - 1 - len(edges)
    if extra > 0:
        want = edges / max(edges.sum(), 1e-9) * (count - 1) - 1.0
        base = np.floor(np.maximum(want, 0.0)).astype(np.int64)
        while base.sum() > extra:
            base[int(np.argmax(base))] -= 1
        share += base
        rest = extra - int(base.sum())
        if rest:
            order = np.argsort(-(want - base), kind="stable")
            np.add.at(share, order[np.arange(rest) % len(order)], 1)
    out = [pts[0]]
    for (p, q), k in zip(itertools.pairwise(pts), share, strict=True):
        out += [p + (q - p) * s / k for s in range(1, k + 1)]
    return np.array(out)


def test_the_spread_in_one_kernel_gives_numpys_bits() -> None:
    """Polylines of 2 to 15 points (corners dropped, long and zero-length edges, numpy's pairwise sums from 8
    edges on) spread to 3 to 20 waypoints: the numba spread equals the numpy one exactly."""
    rng = np.random.default_rng(21)
    for _ in range(3000):
        pts = rng.uniform(0, 3000, (int(rng.integers(2, 16)), 2)).round(int(rng.integers(0, 4)))
        if rng.random() < 0.1:
            pts[1:3] = pts[1]
        if rng.random() < 0.03:
            pts[:] = pts[0]
        count = int(rng.choice([3, 5, 10, 12, 20]))
        want = _spread_as_before(pts, count)
        got = spread(pts, count)
        assert got.shape == want.shape == (count, 2) and np.array_equal(got, want)
