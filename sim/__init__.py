"""Simulator of the paper's two pursuit-evasion domains on one batched engine.

Quick use::

    import sim
    env = sim.make("prisoner_escape", view="global", reward="rl")
    obs, info = env.reset(seed=1_000_001)
    venv = sim.make_vec("narco_interdiction", num_envs=1024)

``sim`` imports nothing from the project's higher layers (models, service, clients).
"""

from __future__ import annotations

from ._cache import cache_root, single_threaded_numba, use_writable_numba_cache

use_writable_numba_cache()  # before the engine's kernels are decorated: numba checks the folder right then

from .domains import DOMAINS, DomainConfig, get_domain  # noqa: E402
from .engine import BatchedEngine  # noqa: E402
from .envs import ENV_IDS, EvaderEnv, EvaderVectorEnv, make, make_vec, register_envs, vector_to_polar  # noqa: E402
from .world import World, get_world  # noqa: E402

register_envs()  # gym.make("PrisonerEscape-v0"), gym.make_vec(..., vectorization_mode="vector_entry_point")

__all__ = [
    "DOMAINS", "ENV_IDS", "BatchedEngine", "DomainConfig", "EvaderEnv", "EvaderVectorEnv", "World", "cache_root",
    "get_domain", "get_world", "make", "make_vec", "register_envs", "single_threaded_numba", "vector_to_polar",
]
