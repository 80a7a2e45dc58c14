"""Simulator of the paper's two pursuit-evasion domains on one batched engine.

Quick use::

    import sim
    env = sim.make("prisoner_escape", view="global", reward="rl")
    obs, info = env.reset(seed=1_000_001)
    venv = sim.make_vec("narco_interdiction", num_envs=1024)

``sim`` imports nothing from the project's higher layers (models, service, clients).
"""

from __future__ import annotations

from .domains import DOMAINS, DomainConfig, get_domain
from .engine import BatchedEngine
from .envs import EvaderEnv, EvaderVectorEnv, make, make_vec, vector_to_polar
from .world import World, get_world

__all__ = [
    "DOMAINS", "BatchedEngine", "DomainConfig", "EvaderEnv", "EvaderVectorEnv", "World", "get_domain", "get_world",
    "make", "make_vec", "vector_to_polar",
]
