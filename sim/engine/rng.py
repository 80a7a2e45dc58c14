"""SplitMix64, the one copy: the engine's per-episode streams, their seeding, and the policies' action noise.

``mix64`` is SplitMix64's output function (Steele, Lea and Flood, 2014) written once, in operations that numpy and
numba both understand: numba compiles it into the engine's kernels (``mix64_jit``), and numpy applies it to a
``np.uint64`` scalar or a whole uint64 array (``splitmix64``, used by ``models.trained_actor.policy_noise``).
Arithmetic is modulo 2**64 in every case, so the three uses agree to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # the stream's increment
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_MASK = (1 << 64) - 1


def mix64(z: np.uint64 | np.ndarray) -> np.uint64 | np.ndarray:
    """SplitMix64's output function of a uint64 (scalar or array)."""
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


# The kernels' copy, compiled from the same source; _nrt=False as the kernels are (it allocates nothing).
mix64_jit = njit(cache=True, _nrt=False)(mix64)


def splitmix64(x: np.ndarray) -> np.ndarray:
    """One SplitMix64 step from state ``x`` (uint64 array): the output the stream gives after advancing x."""
    return mix64(np.asarray(x, dtype=np.uint64) + GOLDEN)


def seed_state(seed: int) -> int:
    """Initial stream state for an episode seed: hashed, so that seeds s and s + 1 give unrelated streams."""
    if seed < 0:
        raise ValueError(f"seeds must be >= 0, got {seed}")
    # a one-element array: numpy warns on a scalar's wrap-around, never on an array's
    z = np.array([seed & _MASK], dtype=np.uint64)
    return int(mix64(mix64(z) ^ np.uint64(0x5DEECE66D))[0])
