"""Trained actors ready to act: finding and loading a shipped (or given) checkpoint, the batched inference call,
and the seeded action noise that makes a stochastic episode reproducible.

Training lives in ``models.train_sac``; the networks themselves in ``models.sac``. Everything that acts with a
trained low level (the benchmark's learned methods, the service) goes through ``load_actor`` and ``LoadedActor.act``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sim.domains import get_domain
from sim.engine.layout import ObservationLayout
from sim.engine.rng import splitmix64

from .checkpoint import CheckpointError, checkpoint_dir, load_into, load_weights
from .sac import Actor, FeatureSpec, sub_state
from .small_batch_actor import SmallBatchPass


def policy_noise(seeds: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(B, 2) standard normals, one pair per (episode seed, step), from a counter-based hash (SplitMix64, then
    Box-Muller): the same stochastic action whether an episode runs in-process or through the service, alone or in
    any batch, at about 1 µs per row."""
    s = np.asarray(seeds).astype(np.uint64).ravel()
    t = np.asarray(steps).astype(np.uint64).ravel()
    h1 = splitmix64(splitmix64(s) ^ (t * np.uint64(2) + np.uint64(1)))
    h2 = splitmix64(h1)
    u1 = ((h1 >> np.uint64(11)).astype(np.float64) + 0.5) / 2.0**53  # (0, 1)
    u2 = (h2 >> np.uint64(11)).astype(np.float64) / 2.0**53
    r = np.sqrt(-2.0 * np.log(u1))
    return np.stack([r * np.cos(2 * np.pi * u2), r * np.sin(2 * np.pi * u2)], axis=1).astype(np.float32)


# The fewest rows an actor call runs (``LoadedActor.act`` pads up to it): the smallest row count at which MKL's
# sgemm already uses the kernel it uses for every larger batch (measured: from 13 rows on).
MIN_ROWS = 16


class _ActionGraph(nn.Module):
    """The action alone (no log-probability) as one traced graph: the same kernels as ``Actor.forward``, so the
    same bits (tested), at a third of the eager per-call overhead (52 µs instead of 166 µs for one row on one core).
    Zero noise gives the deterministic action exactly (mean + std·0 = mean)."""

    def __init__(self, actor: Actor) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        mean, std = self.actor.mean_std(obs)
        return torch.tanh(mean if std is None else mean + std * noise)


@dataclass
class LoadedActor:
    """A trained actor ready to act: batched numpy in, numpy out, in eval mode and without gradients."""

    domain: str
    view: str
    kind: str
    actor: Actor
    manifest: dict[str, Any] = field(repr=False)
    trained: bool = True
    batched: bool = True
    graph: Any = field(default=None, repr=False)
    small: SmallBatchPass | None = field(default=None, repr=False)  # None: this machine pads small batches

    def __post_init__(self) -> None:
        example = (torch.zeros(4, self.actor.spec.obs_dim), torch.zeros(4, 2))
        # torch.jit.trace is deprecated in favour of torch.compile, which needs a C++ toolchain at run time and
        # seconds to warm up; the traced graph is plain and measured bit-identical to the eager actor.
        with torch.inference_mode(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            self.graph = torch.jit.trace(_ActionGraph(self.actor).eval(), example, check_trace=False)
        self.small = SmallBatchPass.verified(self.actor, self.graph_action, MIN_ROWS)

    @property
    def name(self) -> str:
        return f"{self.manifest.get('name', self.kind)} (trained, {self.manifest['metrics'].get('env_steps')} steps)"

    @property
    def with_waypoint(self) -> bool:
        return self.actor.spec.waypoint is not None

    def act_vectors(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """(B, obs_dim) -> (B, 2) vectors of norm <= 1. Without ``noise`` the action is the mean's tanh
        (deterministic); with it, the seeded stochastic action."""
        # Where the numba pass gives the padded graph's bits on this machine (checked at load), it acts for fewer
        # than MIN_ROWS rows, at a fraction of the graph's operator dispatches.
        small = self.small if len(obs) < MIN_ROWS else None
        a = small(obs, noise) if small is not None else self.graph_action(obs, noise)
        return _unit_disk(a.astype(np.float64))

    def graph_action(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """The traced graph's (B, 2) float32 actions before the unit-disk scaling, padded to at least MIN_ROWS
        rows. MKL picks its sgemm kernel by the row count, and the kernels round differently: one row, 2-9 rows and
        larger batches differed by up to 6.3e-7. Below MIN_ROWS the call is padded with zero rows, so every row,
        alone or in any batch, goes through the kernel of large batches and gets the same bits (measured for every
        batch size up to 300 on 1 and 2 threads, tests/test_sac.py); larger batches already use it. A lone row
        costs about 40 µs more (78 -> 120 µs on one busy core); from 16 rows on the cost is unchanged."""
        rows = len(obs)
        size = max(rows, MIN_ROWS)
        x = np.zeros((size, self.actor.spec.obs_dim), np.float32)
        x[:rows] = obs
        z = np.zeros((size, 2), np.float32)
        if noise is not None:
            z[:rows] = noise
        with torch.inference_mode():
            return self.graph(torch.from_numpy(x), torch.from_numpy(z)).numpy()[:rows]


def _unit_disk(a: np.ndarray) -> np.ndarray:
    """Actions of norm above 1 scaled back to 1 (tanh bounds each component, not the vector)."""
    norm = np.maximum(np.hypot(a[:, 0], a[:, 1]), 1.0)
    return a / norm[:, None]


# role -> (checkpoint infix, algorithm): the hierarchy's low level and the two RL-only baselines
ROLES = {"low_level": ("sac", "sac"), "sac_only": ("sac_rl", "sac"), "ddpg_only": ("ddpg_rl", "ddpg")}


def actor_path(domain: str, view: str = "global", role: str = "low_level") -> Path:
    """models/checkpoints/<domain>_<sac|sac_rl|ddpg_rl>_<view>.safetensors, under the name of the domain whose
    policies a variant reuses (``DomainConfig.model_domain``)."""
    owner = get_domain(domain).model_domain
    return checkpoint_dir(owner) / f"{owner}_{ROLES[role][0]}_{view}.safetensors"


def load_actor(domain: str, view: str = "global", role: str = "low_level",
               checkpoint: str | Path | None = None) -> LoadedActor:
    """The shipped (or a given) actor of a role (see ``ROLES``); raises CheckpointError if it is missing or does
    not fit."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; known: {sorted(ROLES)}")
    kind = ROLES[role][1]
    path = Path(checkpoint) if checkpoint is not None else actor_path(domain, view, role)
    tensors, manifest = load_weights(path, kind=kind, domain=get_domain(domain).model_domain)
    try:
        spec = FeatureSpec.from_dict(manifest["features"])
        hidden = int(manifest["hidden"])
    except (KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path.name}: manifest has no usable feature spec ({exc})") from None
    if spec.obs_dim != ObservationLayout.for_domain(get_domain(domain), spec.waypoint is not None).size:
        raise CheckpointError(f"checkpoint {path.name}: observation size {spec.obs_dim} does not fit {domain}")
    actor = Actor(spec, hidden, stochastic=kind == "sac")
    load_into(actor, sub_state(tensors, "actor."), path.name)
    actor.eval()
    return LoadedActor(domain, str(manifest.get("view", view)), kind, actor, manifest)
