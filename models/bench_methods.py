"""Learned methods for ``python -m sim.bench --plugin models.bench_methods``.

``diffusion_only`` (baselines.md §6): one diffusion path per episode, to a hideout drawn uniformly from the
episode's three (both seeded by the episode seed), followed at full speed by the waypoint follower. If no valid path
comes out of the bounded resampling, the path is used anyway (the spec's fallback keeps the best candidate; with
one candidate that is the one sampled).
"""

from __future__ import annotations

from sim.engine import BatchedEngine
from sim.envs import WaypointProvider
from sim.policies import Method, register
from sim.policies.follower import WaypointFollower

from . import diffusion_waypoints


def _waypoints(engine: BatchedEngine) -> WaypointProvider:
    return diffusion_waypoints(engine.config.name)


register(Method("diffusion_only", WaypointFollower, waypoints=_waypoints,
                description="one diffusion path to a random hideout, followed at full speed"))
