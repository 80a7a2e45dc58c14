"""A path through a rendezvous point, for domains with the rendezvous option (narco_interdiction.md §2, §3.4).

No other method visits a rendezvous point: the scripted baselines and the diffusion planner head for a hideout, so
with the option on they never succeed. This is the simplest honest one: the shortest A* path (on the baselines' 20-
cell land-aware grid, c_v ignored) from the start to the rendezvous point with the shortest straight-line detour
start -> point -> hideout over the episode's hideouts, then on to that hideout, followed at full speed by the
scripted waypoint follower. It ignores the pursuers entirely, like ``waypoint_follower``.
"""

from __future__ import annotations

import numpy as np

from ..engine import BatchedEngine
from ..envs import WaypointProvider
from .astar import plan_astar, resample_by_arc_length
from .escape import astar_grid


def best_rendezvous(start: np.ndarray, points: np.ndarray, hideouts: np.ndarray) -> tuple[int, int]:
    """(point index, hideout index) of the shortest straight-line route start -> point -> hideout."""
    via = np.hypot(*(points - start).T)[:, None] + np.hypot(*(hideouts[None] - points[:, None]).transpose(2, 0, 1))
    k, h = np.unravel_index(int(np.argmin(via)), via.shape)
    return int(k), int(h)


def split_waypoints(first: np.ndarray, second: np.ndarray, count: int) -> np.ndarray:
    """``count`` waypoints along two polylines that meet at a point, that point among them: each leg gets a share of
    the waypoints proportional to its length (at least one segment each), so the follower has to pass through the
    meeting point rather than cut the corner."""
    a = float(np.hypot(*np.diff(first, axis=0).T).sum())
    b = float(np.hypot(*np.diff(second, axis=0).T).sum())
    segments = count - 1
    legs = min(max(round(segments * a / max(a + b, 1e-9)), 1), segments - 1)
    tail = resample_by_arc_length(second, segments - legs + 1)[1:]  # its first point is the meeting point again
    return np.concatenate([resample_by_arc_length(first, legs + 1), tail])


def rendezvous_waypoints(engine: BatchedEngine) -> WaypointProvider:
    cfg = engine.config
    if not cfg.rendezvous:
        raise ValueError(f"{cfg.name} has no rendezvous points (enable them with with_options(rendezvous=...))")
    points = np.asarray(cfg.rendezvous, dtype=np.float64)
    grid = astar_grid(engine)

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        k, h = best_rendezvous(start, points, hideouts)
        first = plan_astar(grid, start, points[k], cost_coef=0.0)
        second = plan_astar(grid, points[k], hideouts[h], cost_coef=0.0)
        return np.rint(split_waypoints(first, second, cfg.num_waypoints))

    return provider
