"""The low-level policy the service steps (``ServedPolicy``; ``sim.policies.Policy`` is the simulator's scripted
evaders, another thing), and the observation codec of served episodes.

The served policy of a (domain, view) is the shipped SAC low level, ``models/checkpoints/<domain>_sac_<view>
.safetensors`` with its manifest (``models.trained_actor.load_actor``). Where none is shipped the service serves a
clearly labelled scripted stand-in, the waypoint follower of the 'Diffusion only' baseline; dropping a checkpoint in and
restarting swaps the trained actor in.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from models.checkpoint import CheckpointError
from models.trained_actor import actor_path, load_actor
from sim.domains import DomainConfig
from sim.engine.layout import ObservationLayout

STAND_IN = "scripted-waypoint-follower (untrained stand-in until the SAC checkpoint is shipped)"


@dataclass
class ObservationCodec:
    """Where the waypoint entries go, and how to read the evader's position, for one domain."""

    config: DomainConfig
    base: ObservationLayout
    full: ObservationLayout
    # looked up once: every served step needs them
    base_size: int = field(init=False)
    full_size: int = field(init=False)
    scale: np.ndarray = field(init=False, repr=False)
    _position: slice = field(init=False, repr=False)
    _waypoint_at: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.base_size, self.full_size = self.base.size, self.full.size
        self.scale = np.asarray(self.config.obs_scale, dtype=np.float64)
        self._position = self.base.slice("position")
        self._waypoint_at = self.full.slice("waypoint").start

    @classmethod
    def for_domain(cls, cfg: DomainConfig) -> ObservationCodec:
        return cls(cfg, ObservationLayout.for_domain(cfg, waypoints=False),
                   ObservationLayout.for_domain(cfg, waypoints=True))

    def position(self, obs: np.ndarray) -> np.ndarray:
        """The evader's cell: positions are integers in the simulator, the float32 observation rounds them."""
        return np.rint(obs[self._position].astype(np.float64) * self.scale)

    def with_waypoint(self, obs: np.ndarray, waypoint: np.ndarray) -> np.ndarray:
        at = self._waypoint_at
        rel = (np.asarray(waypoint, dtype=np.float64) - self.position(obs)) / self.scale
        return np.concatenate([obs[:at], rel, obs[at:]]).astype(np.float32)


class ServedPolicy(Protocol):
    name: str
    trained: bool
    batched: bool  # rows join the step micro-batch (a network pass) or run inline (scripted, microseconds)

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """(B, obs with waypoint), (B, 2) Gaussian draws (zeros: deterministic) -> (B, 2) vectors, norm <= 1."""
        ...


class FollowerPolicy:
    """Stateless, batched: (B, obs with waypoint) -> (B, 2) action vectors of norm <= 1."""

    name = STAND_IN
    trained = False
    batched = False  # numpy on one row is cheaper than a micro-batch

    def __init__(self, codec: ObservationCodec) -> None:
        self.slice = codec.full.slice("waypoint")
        self.scale = codec.scale

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        cells = obs[:, self.slice].astype(np.float64) * self.scale
        norm = np.hypot(cells[:, 0], cells[:, 1]) / self.scale[0]
        mag = np.minimum(norm / (norm + 1e-3), 1.0)
        heading = np.arctan2(cells[:, 1], cells[:, 0])
        return np.stack([mag * np.cos(heading), mag * np.sin(heading)], axis=1)


def load_policy(cfg: DomainConfig, view: str, codec: ObservationCodec) -> tuple[ServedPolicy, str | None]:
    """The served policy, and why a shipped checkpoint is not served (None when nothing is wrong)."""
    if actor_path(cfg.name, view).exists():
        try:
            return load_actor(cfg.name, view), None
        except CheckpointError as exc:  # a bad file must not keep the service down; say so and serve the stand-in
            problem = f"SAC checkpoint {actor_path(cfg.name, view).name} not served: {exc}"
            logging.getLogger("service").error("%s; serving the scripted stand-in", problem)
            return FollowerPolicy(codec), problem
    return FollowerPolicy(codec), None
