"""Evader policies the simulator can run by name.

A policy sees a batch of observations and returns (speed, heading) actions, one row per episode. Scripted
policies may also read the episode's geometry from the engine at ``reset``. Higher layers (models, service)
add learned policies by calling ``register``; ``sim`` never imports them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from ..engine import BatchedEngine
from .straight import StraightToNearestHideout


class Policy(Protocol):
    def reset(self, engine: BatchedEngine, indices: np.ndarray) -> None:
        """Episodes ``indices`` of ``engine`` have just been reset."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(B, obs_size) observations -> (B, 2) actions as (speed, heading)."""


PolicyFactory = Callable[[BatchedEngine], Policy]
_REGISTRY: dict[str, PolicyFactory] = {}


def register(name: str, factory: PolicyFactory) -> None:
    _REGISTRY[name] = factory


def make_policy(name: str, engine: BatchedEngine) -> Policy:
    try:
        return _REGISTRY[name](engine)
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; known: {sorted(_REGISTRY)}") from None


def policy_names() -> list[str]:
    return sorted(_REGISTRY)


register("straight", StraightToNearestHideout)

__all__ = ["Policy", "PolicyFactory", "StraightToNearestHideout", "make_policy", "policy_names", "register"]
