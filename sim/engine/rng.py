"""Seeding of the per-episode SplitMix64 streams."""

from __future__ import annotations

_MASK = (1 << 64) - 1


def _mix(z: int) -> int:
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def seed_state(seed: int) -> int:
    """Initial stream state for an episode seed: hashed, so that seeds s and s + 1 give unrelated streams."""
    if seed < 0:
        raise ValueError(f"seeds must be >= 0, got {seed}")
    return _mix(_mix(seed & _MASK) ^ 0x5DEECE66D)
