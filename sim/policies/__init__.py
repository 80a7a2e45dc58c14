"""Evader policies the simulator runs by name.

A policy sees a batch of observations and returns (speed, heading) actions, one row per episode; ``reset`` tells
it which episodes restarted and with which seeds (scripted policies also read the episode's geometry from the
engine then). A policy that holds resources outside the process (the served methods' episodes on a server) may
also have ``close()``, which the runner calls when its episodes are over. Higher layers (models, service) add
learned methods with ``register``; ``sim`` never imports them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..engine import BatchedEngine
from ..envs import WaypointProvider


class Policy(Protocol):
    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        """Episodes ``indices`` of ``engine`` have just been reset (with these seeds)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(B, obs_size) observations -> (B, 2) actions as (speed, heading)."""


PolicyFactory = Callable[[BatchedEngine], Policy]


@dataclass(frozen=True)
class Method:
    """A runnable method: how to build its policy, and where its waypoints come from (None: no waypoints)."""

    name: str
    factory: PolicyFactory
    waypoints: Callable[[BatchedEngine], WaypointProvider] | None = None
    description: str = ""


_REGISTRY: dict[str, Method] = {}


def register(method: Method) -> None:
    _REGISTRY[method.name] = method


def get_method(name: str) -> Method:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; known: {sorted(_REGISTRY)}") from None


def make_policy(name: str, engine: BatchedEngine) -> Policy:
    return get_method(name).factory(engine)


def policy_names() -> list[str]:
    return sorted(_REGISTRY)


def _straight(engine: BatchedEngine) -> Policy:
    from .straight import StraightToNearestHideout

    return StraightToNearestHideout(engine)


def _a_star(engine: BatchedEngine) -> Policy:
    from .escape import astar_escape

    return astar_escape(engine)


def _rrt_star(engine: BatchedEngine) -> Policy:
    from .rrt_escape import rrt_escape

    return rrt_escape(engine)


def _vo(engine: BatchedEngine) -> Policy:
    from .vo import VelocityObstaclePolicy

    return VelocityObstaclePolicy(engine)


def _follower(engine: BatchedEngine) -> Policy:
    from .follower import WaypointFollower

    return WaypointFollower(engine)


register(Method("straight", _straight, description="straight to the nearest hideout at full speed"))
register(Method("a_star", _a_star, description="A* on the visibility grid + escape behaviour tree"))
register(Method("rrt_star", _rrt_star, description="OMPL RRT* with terrain cost + escape behaviour tree"))
register(Method("vo", _vo, description="A* to a random hideout + velocity-obstacle evasion"))
def _shortest_path_waypoints(engine: BatchedEngine) -> WaypointProvider:
    """Stand-in for the diffusion planner: the shortest A* path to a random hideout, resampled by arc length."""
    from .astar import plan_astar, resample_by_arc_length
    from .escape import astar_grid

    # Keep the resampled chords clear of the circle deflection band (outer radius + one node of margin).
    circles = engine.config.circles
    grid = astar_grid(engine).with_clearance([c.center for c in circles],
                                             max((c.deflect_outer for c in circles), default=0.0) + 40.0)
    n = engine.config.num_waypoints

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        target = hideouts[np.random.default_rng(seed).integers(len(hideouts))]
        return np.rint(resample_by_arc_length(plan_astar(grid, start, target, cost_coef=0.0), n))

    return provider


register(Method("waypoint_follower", _follower, waypoints=_shortest_path_waypoints,
                description="waypoint follower on a stand-in path (shortest A* path to a random hideout)"))


def _rendezvous_waypoints(engine: BatchedEngine) -> WaypointProvider:
    from .rendezvous import rendezvous_waypoints

    return rendezvous_waypoints(engine)


register(Method("rendezvous_follower", _follower, waypoints=_rendezvous_waypoints,
                description="waypoint follower on the shortest A* path via a rendezvous point (rendezvous domains)"))

__all__ = ["Method", "Policy", "PolicyFactory", "get_method", "make_policy", "policy_names", "register"]
