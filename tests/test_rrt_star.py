"""RRT* through OMPL: exact endpoints, exact obstacle clearance, determinism, iteration limits, terrain cost."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from ompl import base as ob

from sim.policies.rrt_star import RRTStarSettings, _TerrainObjective, plan_rrt_star

LENGTH_ONLY = RRTStarSettings(terrain_weight=0.0, range=50.0)  # the dataset settings
START, GOAL = (2300.0, 2300.0), (300.0, 300.0)  # the straight line between them crosses the obstacle


def random_visibility(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.2, 1.0, (2428, 2428)).astype(np.float32)


def segment_distances(path: np.ndarray, center: tuple[float, float]) -> np.ndarray:
    """Exact distance from `center` to each segment of `path` (independent of the module's helper)."""
    a, b, c = path[:-1], path[1:], np.asarray(center)
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", c - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * d - c, axis=1)


def mean_visibility_along(path: np.ndarray, visibility: np.ndarray) -> float:
    """Length-weighted mean of the visibility map along the path, sampled every half cell."""
    points = []
    for a, b in itertools.pairwise(path):
        n = max(int(np.ceil(np.linalg.norm(b - a) / 0.5)), 1)
        points.append(a + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (b - a))
    p = np.rint(np.concatenate(points)).astype(int)
    return float(visibility[p[:, 0], p[:, 1]].mean())


def check_path(path: np.ndarray | None, start: tuple[float, float], goal: tuple[float, float],
               settings: RRTStarSettings) -> np.ndarray:
    assert path is not None
    assert path.dtype == np.float64 and path.ndim == 2 and path.shape[1] == 2 and len(path) >= 2
    assert tuple(path[0]) == start and tuple(path[-1]) == goal  # exactly, not approximately
    x0, x1, y0, y1 = settings.bounds
    assert np.all((path[:, 0] >= x0) & (path[:, 0] <= x1) & (path[:, 1] >= y0) & (path[:, 1] <= y1))
    assert np.all(segment_distances(path, settings.obstacle_center) > settings.obstacle_radius)
    return path


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_length_only_path_joins_start_and_goal_around_the_obstacle(seed: int) -> None:
    path = check_path(plan_rrt_star(START, GOAL, LENGTH_ONLY, seed=seed), START, GOAL, LENGTH_ONLY)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    # RRT* extends at most `range` per edge; only the appended edge to the exact goal may be up to goal_tolerance.
    assert np.all(steps[:-1] <= LENGTH_ONLY.range + 1e-9)
    assert steps[-1] <= max(LENGTH_ONLY.range, LENGTH_ONLY.goal_tolerance) + 1e-9


def test_terrain_path_joins_start_and_goal_around_the_obstacle() -> None:
    settings = replace(RRTStarSettings(), min_iterations=1000)
    check_path(plan_rrt_star(START, GOAL, settings, random_visibility(), seed=0), START, GOAL, settings)


def test_same_seed_gives_the_same_path_and_other_seeds_differ() -> None:
    settings = replace(RRTStarSettings(), min_iterations=500)
    vis = random_visibility()
    first = plan_rrt_star(START, GOAL, settings, vis, seed=7)
    other = plan_rrt_star(START, GOAL, settings, vis, seed=8)
    plan_rrt_star((100.0, 100.0), (2000.0, 400.0), LENGTH_ONLY, seed=3)  # unrelated planning in between
    again = plan_rrt_star(START, GOAL, settings, vis, seed=7)
    assert first is not None and other is not None and again is not None
    np.testing.assert_array_equal(first, again)
    assert first.shape != other.shape or not np.array_equal(first, other)
    length_only = [plan_rrt_star(START, GOAL, LENGTH_ONLY, seed=s) for s in range(3)]
    assert all(p is not None for p in length_only)
    assert len({p.tobytes() for p in length_only if p is not None}) == 3


@pytest.mark.parametrize(("start", "goal", "bad"), [
    ((1600.0, 1750.0), GOAL, "start"),  # inside the obstacle
    (START, (1700.0, 1800.0), "goal"),  # inside the obstacle
    ((-1.0, 500.0), GOAL, "start"),  # out of bounds
    (START, (500.0, 2500.0), "goal"),  # out of bounds
])
def test_invalid_start_or_goal_raises(start: tuple[float, float], goal: tuple[float, float], bad: str) -> None:
    with pytest.raises(ValueError, match=rf"^{bad} "):
        plan_rrt_star(start, goal, LENGTH_ONLY)


def test_terrain_cost_needs_a_visibility_map() -> None:
    with pytest.raises(ValueError, match="visibility"):
        plan_rrt_star(START, GOAL, RRTStarSettings())


def test_returns_none_when_max_iterations_cannot_reach_the_goal() -> None:
    # 20 extensions of at most 50 cells cannot cover the ~2,800 cells from START to GOAL.
    assert plan_rrt_star(START, GOAL, replace(LENGTH_ONLY, min_iterations=20, max_iterations=20)) is None
    assert plan_rrt_star(START, GOAL, replace(LENGTH_ONLY, min_iterations=10, chunk_iterations=5,
                                              max_iterations=20)) is None


def test_keeps_iterating_in_chunks_until_it_has_a_solution() -> None:
    settings = replace(LENGTH_ONLY, min_iterations=20, chunk_iterations=10, max_iterations=20000)
    check_path(plan_rrt_star(START, GOAL, settings), START, GOAL, settings)


def test_goal_is_not_appended_across_the_obstacle() -> None:
    # The goal hides right behind the obstacle and the tolerance is wide, so RRT* may stop on the near side.
    settings = replace(LENGTH_ONLY, goal_tolerance=400.0, min_iterations=300)
    start, goal = (1600.0, 1200.0), (1600.0, 1970.0)
    path = plan_rrt_star(start, goal, settings, seed=0)
    assert path is not None and tuple(path[0]) == start
    assert tuple(path[-1]) != goal and np.linalg.norm(path[-1] - goal) <= settings.goal_tolerance
    assert np.all(segment_distances(path, settings.obstacle_center) > settings.obstacle_radius)
    assert segment_distances(np.array([path[-1], goal]), settings.obstacle_center)[0] <= settings.obstacle_radius


def test_terrain_edge_cost_matches_the_formula() -> None:
    vis = random_visibility(1)
    objective = _TerrainObjective(ob.SpaceInformation(ob.RealVectorStateSpace(2)), vis, 500.0, 15.0)
    rng = np.random.default_rng(2)
    for _ in range(200):
        a = rng.uniform(-50.0, 2477.0, 2)  # also off the map: lookups clip to its edge
        b = a + rng.normal(0.0, 60.0, 2)
        length = float(np.linalg.norm(b - a))
        ks = np.arange(math.ceil(length / 15.0))
        p = a + 15.0 * ks[:, None] * (b - a) / length
        ix = np.rint(np.clip(p[:, 0], 0, 2427)).astype(int)
        iy = np.rint(np.clip(p[:, 1], 0, 2427)).astype(int)
        expected = length + 500.0 * float(vis[ix, iy].astype(np.float64).sum())
        assert objective.edge_cost(*a, *b) == pytest.approx(expected, rel=1e-12)
    assert objective.edge_cost(3.0, 4.0, 3.0, 4.0) == 0.0
    # OMPL's defaults, kept on purpose: sum, identity 0, strict less.
    assert objective.combineCosts(ob.Cost(1.5), ob.Cost(2.0)).value() == 3.5
    assert objective.identityCost().value() == 0.0
    assert objective.isCostBetterThan(ob.Cost(1.0), ob.Cost(2.0))
    assert not objective.isCostBetterThan(ob.Cost(2.0), ob.Cost(2.0))


def test_terrain_weight_steers_the_path_onto_cheap_cells() -> None:
    # A 400-cell map (so that 1,000 iterations already optimise): x < 200 costs 0.2, the rest 1.0. Start and goal sit on
    # the cheap side, 5 cells from the border: a length-only path wanders onto the expensive side, a weighted one
    # should stay on the cheap side.
    vis = np.ones((401, 401), dtype=np.float32)
    vis[:200] = 0.2
    start, goal = (195.0, 20.0), (195.0, 380.0)
    weighted = RRTStarSettings(range=20.0, goal_tolerance=20.0, terrain_spacing=5.0, min_iterations=1000,
                               obstacle_center=(330.0, 330.0), obstacle_radius=30.0, bounds=(0.0, 400.0, 0.0, 400.0))
    length_only = replace(weighted, terrain_weight=0.0)

    def mean_cost(settings: RRTStarSettings) -> float:
        paths = [check_path(plan_rrt_star(start, goal, settings, vis, seed=s), start, goal, settings) for s in range(4)]
        return float(np.mean([mean_visibility_along(p, vis) for p in paths]))

    with_terrain, without = mean_cost(weighted), mean_cost(length_only)
    assert with_terrain < 0.3 < without
    assert with_terrain < without - 0.2
