"""Waypoint follower: full speed toward the observation's current waypoint (the 'Diffusion only' baseline's
low level, baselines.md §6). The engine advances the waypoint within its threshold."""

from __future__ import annotations

import numpy as np

from ..engine import BatchedEngine


class WaypointFollower:
    def __init__(self, engine: BatchedEngine) -> None:
        if not engine.with_waypoints:
            raise ValueError("the waypoint follower needs an engine with waypoints (waypoints=True)")
        self.slice = engine.layout.slice("waypoint")
        self.max_speed = engine.config.evader_speed
        self.scale = np.asarray(engine.config.obs_scale, dtype=np.float64)

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        cells = obs[:, self.slice].astype(np.float64) * self.scale
        # a = d / (|d| + 1e-3) with d in x-scale units (d/2428 in Prisoner), so speed drops only near the waypoint
        norm = np.hypot(cells[:, 0], cells[:, 1]) / self.scale[0]
        speed = self.max_speed * np.minimum(norm / (norm + 1e-3), 1.0)
        return np.stack([speed, np.arctan2(cells[:, 1], cells[:, 0])], axis=1)
