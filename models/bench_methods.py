"""Learned methods for ``python -m sim.bench --plugin models.bench_methods``.

``diffusion_only`` (baselines.md §6): one diffusion path per episode, to a hideout drawn uniformly from the
episode's three (both seeded by the episode seed), followed at full speed by the waypoint follower. If no valid path
comes out of the bounded resampling, the path is used anyway (the spec's fallback keeps the best candidate; with
one candidate that is the one sampled).
"""

from __future__ import annotations

import numpy as np

from sim.engine import BatchedEngine
from sim.envs import WaypointProvider
from sim.policies import Method, register
from sim.policies.follower import WaypointFollower

from . import shipped_planner


def diffusion_waypoints(engine: BatchedEngine) -> WaypointProvider:
    planner = shipped_planner(engine.config.name)

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        target = hideouts[np.random.default_rng(seed).integers(len(hideouts))]
        return planner.sample(start, target[None], 1, seed=seed).paths[0]

    return provider


register(Method("diffusion_only", WaypointFollower, waypoints=diffusion_waypoints,
                description="one diffusion path to a random hideout, followed at full speed"))
