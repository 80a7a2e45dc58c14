"""Waypoint follower: full speed toward the observation's current waypoint (the 'Diffusion only' baseline's
low level, baselines.md §6). The engine advances the waypoint within its threshold.

This is the one definition of the follower: the service's scripted stand-in uses ``WaypointFollower.toward`` and
turns it into action vectors instead of (speed, heading).
"""

from __future__ import annotations

import numpy as np

from ..domains import DomainConfig
from ..engine import BatchedEngine
from ..engine.layout import ObservationLayout


class WaypointFollower:
    def __init__(self, engine: BatchedEngine) -> None:
        if not engine.with_waypoints:
            raise ValueError("the waypoint follower needs an engine with waypoints (waypoints=True)")
        self._setup(engine.config, engine.layout)

    @classmethod
    def for_domain(cls, cfg: DomainConfig) -> WaypointFollower:
        """A follower of observations with the waypoint block, without an engine (the service steps no engine)."""
        follower = cls.__new__(cls)
        follower._setup(cfg, ObservationLayout.for_domain(cfg, waypoints=True))
        return follower

    def _setup(self, cfg: DomainConfig, layout: ObservationLayout) -> None:
        self.slice = layout.slice("waypoint")
        self.max_speed = cfg.evader_speed
        self.scale = np.asarray(cfg.obs_scale, dtype=np.float64)

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        pass

    def toward(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, obs) -> (fraction of full speed in [0, 1], heading in radians) toward each row's waypoint."""
        cells = obs[:, self.slice].astype(np.float64) * self.scale
        # a = d / (|d| + 1e-3) with d in x-scale units (d/2428 in Prisoner), so speed drops only near the waypoint
        norm = np.hypot(cells[:, 0], cells[:, 1]) / self.scale[0]
        return np.minimum(norm / (norm + 1e-3), 1.0), np.arctan2(cells[:, 1], cells[:, 0])

    def act(self, obs: np.ndarray) -> np.ndarray:
        fraction, heading = self.toward(obs)
        return np.stack([self.max_speed * fraction, heading], axis=1)
