"""RRT*(escape) (baselines.md §4): OMPL RRT* with the terrain cost as the global planner of the escape tree."""

from __future__ import annotations

import numpy as np

from ..engine import BatchedEngine
from .escape import EscapeConfig, EscapePolicy
from .rrt_star import RRTStarSettings, plan_rrt_star


class RRTStarEscape(EscapePolicy):
    near_mountain_straight = True


def rrt_escape(engine: BatchedEngine) -> RRTStarEscape:
    cfg = engine.config
    if len(cfg.circles) > 1:
        raise ValueError(f"rrt_star supports at most one circular obstacle; {cfg.name} has {len(cfg.circles)}")
    s = cfg.evader_speed / 15.0  # Narco: step 150 and distances x 2 (narco_interdiction.md §3.7)
    centre, radius = (cfg.circles[0].center, 150.0) if cfg.circles else ((0.0, 0.0), 0.0)
    settings = RRTStarSettings(range=75.0 * s, goal_bias=0.1, goal_tolerance=75.0 * s, terrain_weight=500.0,
                               terrain_spacing=15.0 * s, obstacle_center=centre, obstacle_radius=radius,
                               bounds=(0.0, cfg.width - 1.0, 0.0, cfg.height - 1.0), land_clearance=20.0)
    visibility = engine.world.visibility
    land = engine.world.land_distance

    def planner(start: np.ndarray, goal: np.ndarray, seed: int) -> np.ndarray:
        try:
            path = plan_rrt_star(start, goal, settings, visibility, seed=seed % (2**32 - 1), land_distance=land)
        except ValueError:  # [O] a start pressed against land: fall back to the straight segment
            path = None
        return path if path is not None else np.stack([start, goal])  # [O] no solution: straight segment

    return RRTStarEscape(engine, planner, EscapeConfig.for_engine(engine, patch_min_count=18))
