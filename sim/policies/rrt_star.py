"""A 2-D RRT* path around one round obstacle, planned by OMPL's own ``og.RRTstar``.

The plane is a box of cells with a disc-shaped obstacle. Edges are checked exactly (segment-to-centre distance), and
the cost is either the path length or the length plus a terrain term sampled from a visibility map every
``terrain_spacing`` cells. The planner runs for a fixed number of iterations, then in chunks until it has an exact
solution (within ``goal_tolerance`` of the goal) or hits ``max_iterations``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou


@dataclass(frozen=True)
class RRTStarSettings:
    range: float = 75.0  # OMPL extension step
    goal_bias: float = 0.1
    goal_tolerance: float = 75.0
    min_iterations: int = 2000  # run at least this many iterations...
    chunk_iterations: int = 500  # ...then continue in chunks of this many until a solution exists...
    max_iterations: int = 20000  # ...capped here (then return None)
    terrain_weight: float = 500.0  # 0 = pure path length
    terrain_spacing: float = 15.0
    obstacle_center: tuple[float, float] = (1600.0, 1800.0)
    obstacle_radius: float = 150.0
    bounds: tuple[float, float, float, float] = (0.0, 2427.0, 0.0, 2427.0)  # x0, x1, y0, y1
    land_clearance: float = 20.0  # with a land-distance field: states and edges keep more than this from land


def segment_clearance(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    """Exact distance from the point (cx, cy) to the segment (ax, ay)-(bx, by)."""
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0.0 else min(max(((cx - ax) * dx + (cy - ay) * dy) / length2, 0.0), 1.0)
    return math.hypot(ax + t * dx - cx, ay + t * dy - cy)


class _DiscMotionValidator(ob.MotionValidator):
    """A motion is valid when the whole segment stays strictly farther than ``radius`` from the centre.

    The box is convex and RRT* only connects states it sampled inside it, so the segment test is the whole check.
    """

    def __init__(self, si: ob.SpaceInformation, center: tuple[float, float], radius: float,
                 land_distance: np.ndarray | None = None, clearance: float = 0.0) -> None:
        super().__init__(si)
        self.cx, self.cy = center
        self.radius = radius
        self.land = memoryview(np.ascontiguousarray(land_distance, dtype=np.float32)) if land_distance is not None \
            else None
        self.clearance = clearance

    def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:  # noqa: N802 (OMPL's name)
        if self.radius > 0 and segment_clearance(s1[0], s1[1], s2[0], s2[1], self.cx, self.cy) <= self.radius:
            return False
        return self.land is None or self.clear_of_land(s1[0], s1[1], s2[0], s2[1])

    def clear_of_land(self, ax: float, ay: float, bx: float, by: float) -> bool:
        """March along the segment by the distance field: no land cell is closer than the step just taken."""
        land = self.land
        assert land is not None
        length = math.hypot(bx - ax, by - ay)
        t = 0.0
        while True:
            f = t / length if length > 0 else 0.0
            d = land[int(round(ax + f * (bx - ax))), int(round(ay + f * (by - ay)))] - self.clearance
            if d <= 0:
                return False
            if t >= length:
                return True
            t = min(t + max(d, 1.0), length)


class _TerrainObjective(ob.OptimizationObjective):
    """Edge a->b of length L costs L + weight * sum_{k<ceil(L/spacing)} c_v(a + spacing*k*(b-a)/L); states cost 0.

    ``combineCosts`` (sum), ``identityCost`` (0) and ``isCostBetterThan`` (less) are OMPL's C++ defaults, so they are
    not overridden: every Python override would be a Python call from inside the planner's inner loop.
    """

    def __init__(self, si: ob.SpaceInformation, visibility: np.ndarray, weight: float, spacing: float) -> None:
        super().__init__(si)
        grid = np.ascontiguousarray(visibility, dtype=np.float32 if visibility.dtype == np.float32 else np.float64)
        self._grid = grid  # keeps the buffer behind the memoryview alive
        self._cells = memoryview(grid)  # cells[i, j] is a cheap Python float, cheaper than numpy scalar indexing
        self._xmax = float(grid.shape[0] - 1)
        self._ymax = float(grid.shape[1] - 1)
        self._weight = weight
        self._spacing = spacing

    def stateCost(self, s: ob.State) -> ob.Cost:  # noqa: N802 (OMPL's name)
        return ob.Cost(0.0)

    def motionCost(self, s1: ob.State, s2: ob.State) -> ob.Cost:  # noqa: N802 (OMPL's name)
        return ob.Cost(self.edge_cost(s1[0], s1[1], s2[0], s2[1]))

    def isSymmetric(self) -> bool:  # noqa: N802 (OMPL's name)
        # The terrain term is sampled from the edge's first end, so cost(a->b) != cost(b->a): OMPL must not reuse the
        # cost of an edge for its reverse when it rewires.
        return False

    def edge_cost(self, ax: float, ay: float, bx: float, by: float) -> float:
        dx, dy = bx - ax, by - ay
        length = math.hypot(dx, dy)
        if length == 0.0:
            return 0.0
        cells, xmax, ymax = self._cells, self._xmax, self._ymax
        step = self._spacing / length
        terrain = 0.0
        for k in range(math.ceil(length / self._spacing)):
            t = step * k
            x = min(max(ax + t * dx, 0.0), xmax)
            y = min(max(ay + t * dy, 0.0), ymax)
            terrain += cells[int(round(x)), int(round(y))]
        return length + self._weight * terrain


def _state(space: ob.RealVectorStateSpace, xy: Sequence[float]) -> ob.State:
    s = space.allocState()
    s[0], s[1] = float(xy[0]), float(xy[1])
    return s


def plan_rrt_star(start: Sequence[float], goal: Sequence[float], settings: RRTStarSettings,
                  visibility: np.ndarray | None = None, seed: int = 0,
                  land_distance: np.ndarray | None = None) -> np.ndarray | None:
    """(k, 2) float64 path from exactly `start` to exactly `goal` (cells), or None if no solution within max_iterations.

    The path is RRT*'s solution (its first state is `start`, its last within `goal_tolerance` of `goal`) with `goal`
    appended when the last edge to it is valid; if that edge crosses the obstacle the path ends at the solution's last
    state instead. `visibility` is indexed [x, y] and is needed unless `settings.terrain_weight` is 0. The same
    arguments give the same path within one process (OMPL's global seed is set to `seed + 1` before planning).
    With `land_distance` (distance to the nearest land cell, [x, y]) states and edges also keep more than
    `settings.land_clearance` from land; an `obstacle_radius` of 0 means no disc.
    """
    s = settings
    x0, x1, y0, y1 = s.bounds
    cx, cy = s.obstacle_center
    radius = s.obstacle_radius

    land = memoryview(np.ascontiguousarray(land_distance, dtype=np.float32)) if land_distance is not None else None

    def is_valid(xy: Sequence[float]) -> bool:
        if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1):
            return False
        if radius > 0 and math.hypot(xy[0] - cx, xy[1] - cy) <= radius:
            return False
        return land is None or land[int(round(xy[0])), int(round(xy[1]))] > s.land_clearance

    for name, xy in (("start", start), ("goal", goal)):
        if not is_valid(xy):
            raise ValueError(f"{name} {tuple(map(float, xy))} is not valid: it must lie within bounds {s.bounds} and "
                             f"farther than {radius} from the obstacle centre {s.obstacle_center} (and clear of land)")
    if s.terrain_weight != 0 and visibility is None:
        raise ValueError("terrain_weight != 0 needs a visibility map")
    if s.chunk_iterations < 1:
        raise ValueError(f"chunk_iterations must be at least 1, got {s.chunk_iterations}")
    if not 0 <= seed < 2**32 - 1:
        raise ValueError(f"seed must be in [0, 2**32 - 1), got {seed}")

    # OMPL rejects seed 0. Setting the seed after the first plan makes OMPL log an error but still reseeds the
    # generator that seeds every new RNG, and all of this plan's RNGs (planner, samplers) are created below.
    log_level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(seed + 1)

        space = ob.RealVectorStateSpace(2)
        box = ob.RealVectorBounds(2)
        box.setLow(0, x0)
        box.setHigh(0, x1)
        box.setLow(1, y0)
        box.setHigh(1, y1)
        space.setBounds(box)

        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(is_valid)
        validator = _DiscMotionValidator(si, s.obstacle_center, radius, land_distance, s.land_clearance)
        si.setMotionValidator(validator)
        si.setup()

        pdef = ob.ProblemDefinition(si)
        start_state, goal_state = _state(space, start), _state(space, goal)
        pdef.setStartAndGoalStates(start_state, goal_state, s.goal_tolerance)
        if s.terrain_weight == 0:
            objective: ob.OptimizationObjective = ob.PathLengthOptimizationObjective(si)
        else:
            assert visibility is not None
            objective = _TerrainObjective(si, visibility, s.terrain_weight, s.terrain_spacing)
        pdef.setOptimizationObjective(objective)

        planner = og.RRTstar(si)
        planner.setRange(s.range)
        planner.setGoalBias(s.goal_bias)
        planner.setKNearest(False)
        planner.setProblemDefinition(pdef)
        planner.setup()

        # RRT* keeps its tree between solve() calls and numIterations() counts all of them, so each call runs exactly
        # up to the next iteration target.
        target = min(s.min_iterations, s.max_iterations)
        while True:
            planner.solve(ob.PlannerTerminationCondition(lambda t=target: planner.numIterations() >= t))
            if pdef.hasExactSolution():
                break
            if target >= s.max_iterations:
                return None
            target = min(target + s.chunk_iterations, s.max_iterations)

        solution = pdef.getSolutionPath()
        states = solution.getStates()
        path = [(st[0], st[1]) for st in states]
        goal_xy = (goal_state[0], goal_state[1])
        if path[-1] != goal_xy and validator.checkMotion(states[-1], goal_state):
            path.append(goal_xy)
        return np.asarray(path, dtype=np.float64)
    finally:
        ou.setLogLevel(log_level)
