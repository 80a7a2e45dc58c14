"""The trivial evader: straight to the nearest hideout at full speed."""

from __future__ import annotations

import numpy as np

from ..engine import BatchedEngine


class StraightToNearestHideout:
    """Reads the hideouts' relative positions from the observation; ignores the pursuers and the mountain."""

    def __init__(self, engine: BatchedEngine) -> None:
        cfg = engine.config
        self.max_speed = cfg.evader_speed
        self.scale = np.asarray(cfg.obs_scale, dtype=np.float64)
        n = cfg.n_known_drawn + cfg.n_unknown_drawn
        self.slices = [engine.layout.slice(f"hideout_{h}") for h in range(n)]

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        rel = np.stack([obs[:, s][:, 1:3] for s in self.slices], axis=1) * self.scale  # (B, n, 2) cells
        dist = np.hypot(rel[..., 0], rel[..., 1])
        best = rel[np.arange(len(obs)), np.argmin(dist, axis=1)]
        return np.stack([np.full(len(obs), self.max_speed), np.arctan2(best[:, 1], best[:, 0])], axis=1)
