"""The low-level policy the service steps (``ServedPolicy``; ``sim.policies.Policy`` is the simulator's scripted
evaders, another thing).

The served policy of a (domain, view) is the shipped SAC low level, ``models/checkpoints/<domain>_sac_<view>
.safetensors`` with its manifest (``models.trained_actor.load_actor``). Where none is shipped the service serves a
clearly labelled scripted stand-in, the simulator's waypoint follower (the 'Diffusion only' baseline's low level);
dropping a checkpoint in and restarting swaps the trained actor in. Observations are decoded by the simulator's
``ObservationReader``.
"""

from __future__ import annotations

import logging
from typing import Protocol

import numpy as np

from models.checkpoint import CheckpointError
from models.trained_actor import actor_path, load_actor
from sim.domains import DomainConfig
from sim.policies.follower import WaypointFollower

STAND_IN = "scripted-waypoint-follower (untrained stand-in until the SAC checkpoint is shipped)"


class ServedPolicy(Protocol):
    name: str
    trained: bool
    batched: bool  # rows join the step micro-batch (a network pass) or run inline (scripted, microseconds)

    def act_vectors(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """(B, obs with waypoint), (B, 2) Gaussian draws (zeros: deterministic) -> (B, 2) vectors, norm <= 1."""
        ...


class FollowerPolicy:
    """The scripted stand-in: stateless, batched, (B, obs with waypoint) -> (B, 2) action vectors of norm <= 1."""

    name = STAND_IN
    trained = False
    batched = False  # numpy on one row is cheaper than a micro-batch

    def __init__(self, cfg: DomainConfig) -> None:
        self.follower = WaypointFollower.for_domain(cfg)

    def act_vectors(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        # the served API speaks in action vectors (fraction of full speed along the heading), not (speed, heading)
        fraction, heading = self.follower.toward(obs)
        return np.stack([fraction * np.cos(heading), fraction * np.sin(heading)], axis=1)


def load_policy(cfg: DomainConfig, view: str) -> tuple[ServedPolicy, str | None]:
    """The served policy, and why a shipped checkpoint is not served (None when nothing is wrong)."""
    if actor_path(cfg.name, view).exists():
        try:
            return load_actor(cfg.name, view), None
        except CheckpointError as exc:  # a bad file must not keep the service down; say so and serve the stand-in
            problem = f"SAC checkpoint {actor_path(cfg.name, view).name} not served: {exc}"
            logging.getLogger("service").error("%s; serving the scripted stand-in", problem)
            return FollowerPolicy(cfg), problem
    return FollowerPolicy(cfg), None
