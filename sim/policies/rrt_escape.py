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
    if engine.world.has_land or len(cfg.circles) != 1:
        raise ValueError(f"rrt_star supports domains with one circular obstacle and no land; {cfg.name} has "
                         f"{len(cfg.circles)} circles and land={engine.world.has_land}")
    circle = cfg.circles[0]
    settings = RRTStarSettings(range=75.0, goal_bias=0.1, goal_tolerance=75.0, terrain_weight=500.0,
                               terrain_spacing=15.0, obstacle_center=circle.center, obstacle_radius=150.0,
                               bounds=(0.0, cfg.width - 1.0, 0.0, cfg.height - 1.0))
    visibility = engine.world.visibility

    def planner(start: np.ndarray, goal: np.ndarray, seed: int) -> np.ndarray:
        path = plan_rrt_star(start, goal, settings, visibility, seed=seed % (2**32 - 1))
        return path if path is not None else np.stack([start, goal])  # [O] no solution: straight segment

    return RRTStarEscape(engine, planner, EscapeConfig.for_engine(engine, patch_min_count=18))
