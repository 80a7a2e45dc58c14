"""The low-level evader's networks (SAC and DDPG), their input features, and loading a trained actor.

The actor sees the evader observation (with the current waypoint for the hierarchy's low level) and returns a 2-D
vector in (-1, 1)^2; the simulator maps it to speed = v_max * norm (clipped to 1) and heading = its angle.

Two choices of ours on top of the paper's MLPs (method.md §4), both fixed functions of the same observation, so
the policy's interface (the observation the simulator defines) is unchanged:

- **Features.** The waypoint vector is divided by 2428 like every position, so the 10-cell reach radius is a
  difference of 0.004 in the input: hard for a ReLU MLP to resolve. The networks also get the unit direction to the
  waypoint, the distance in steps of full speed (clipped to 1) and the log-distance, and each pursuer's distance in
  units of 300 cells (clipped to 4).
- **Residual prior** (low level only). The Gaussian's mean before the tanh is the learned output plus
  ``prior_gain`` times the waypoint follower's action (full speed toward the waypoint, slowing within one step of
  it). The untrained policy then already follows the diffusion path; SAC learns the deviations that dodge the
  pursuers instead of rediscovering path following from scratch (residual policy learning). The RL-only baselines
  have no waypoint and no prior.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sim.domains import DomainConfig, get_domain
from sim.engine.layout import ObservationLayout

from .checkpoint import CHECKPOINT_DIR, CheckpointError, load_into, load_weights


@dataclass(frozen=True)
class FeatureSpec:
    """Where the blocks the features read sit in the observation; stored in the checkpoint's manifest."""

    obs_dim: int
    scale: float  # cells per observation unit
    max_speed: float
    waypoint: tuple[int, int] | None = None
    pursuers: tuple[tuple[int, int], ...] = ()
    prior_gain: float = 0.0

    @classmethod
    def for_domain(cls, cfg: DomainConfig, waypoints: bool, prior_gain: float = 2.0) -> FeatureSpec:
        layout = ObservationLayout.for_domain(cfg, waypoints=waypoints)
        wp = layout.slice("waypoint") if waypoints else None
        return cls(layout.size, float(cfg.obs_scale[0]), float(cfg.evader_speed),
                   (wp.start, wp.stop) if wp else None,
                   tuple((layout.slice(p.name).start, layout.slice(p.name).start + 2) for p in cfg.pursuers),
                   prior_gain if waypoints else 0.0)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FeatureSpec:
        """The inverse of ``to_dict`` after a JSON round trip (lists back to tuples)."""
        return cls(**{**d, "waypoint": tuple(d["waypoint"]) if d.get("waypoint") else None,
                      "pursuers": tuple(tuple(p) for p in d["pursuers"])})

    @property
    def extra(self) -> int:
        return (4 if self.waypoint else 0) + len(self.pursuers)

    @property
    def in_dim(self) -> int:
        return self.obs_dim + self.extra


class Features(nn.Module):
    """obs -> [obs clamped, engineered features]; also the follower's action (the residual prior)."""

    def __init__(self, spec: FeatureSpec) -> None:
        super().__init__()
        self.spec = spec

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        s = self.spec
        obs = torch.nan_to_num(obs, nan=0.0, posinf=10.0, neginf=-10.0).clamp(-10.0, 10.0)
        parts, prior = [obs], None
        if s.waypoint is not None:
            w = obs[:, s.waypoint[0]:s.waypoint[1]] * s.scale
            d = w.norm(dim=1, keepdim=True)
            unit = w / d.clamp_min(1e-6)
            reach = (d / s.max_speed).clamp(max=1.0)
            parts += [unit, reach, torch.log1p(d / 10.0) / 6.0]
            prior = unit * reach
        for a, b in s.pursuers:
            parts.append((obs[:, a:b] * s.scale).norm(dim=1, keepdim=True).div(300.0).clamp(max=4.0))
        return torch.cat(parts, dim=1), prior


def mlp(inp: int, out: int, hidden: int) -> nn.Sequential:
    net = nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out))
    for m in net:
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
    return net


class Actor(nn.Module):
    """Gaussian policy squashed by tanh (SAC) or a deterministic tanh policy (DDPG)."""

    def __init__(self, spec: FeatureSpec, hidden: int, stochastic: bool) -> None:
        super().__init__()
        self.spec, self.stochastic = spec, stochastic
        self.features = Features(spec)
        self.net = mlp(spec.in_dim, 4 if stochastic else 2, hidden)
        if spec.prior_gain:
            # Start at the prior: a near-zero learned mean and a moderate spread (std e^-1).
            last = self.net[-1]
            assert isinstance(last, nn.Linear)
            with torch.no_grad():
                last.weight.mul_(0.01)
                if stochastic:
                    last.bias[2:] = -1.0

    def mean_std(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The Gaussian's mean before the tanh (the prior included) and its std (None for DDPG)."""
        x, prior = self.features(obs)
        out = self.net(x)
        mean = out[:, :2]
        if prior is not None:
            mean = mean + self.spec.prior_gain * prior
        return mean, out[:, 2:].clamp(-20.0, 2.0).exp() if self.stochastic else None

    def forward(self, obs: torch.Tensor, deterministic: bool = False,
                noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(actions in (-1, 1)^2, log-probabilities (zeros for DDPG or deterministic)). ``noise`` (B, 2) replaces
        the Gaussian draw, which makes a stochastic action reproducible."""
        mean, std = self.mean_std(obs)
        if std is None or deterministic:
            return torch.tanh(mean), torch.zeros(len(obs))
        eps = torch.randn_like(mean) if noise is None else noise
        u = mean + std * eps
        a = torch.tanh(u)
        logp = (-0.5 * eps ** 2 - std.log() - 0.5 * np.log(2 * np.pi)).sum(1)
        logp = logp - torch.log(1 - a.pow(2) + 1e-6).sum(1)
        return a, logp


class Critic(nn.Module):
    def __init__(self, spec: FeatureSpec, hidden: int) -> None:
        super().__init__()
        self.features = Features(spec)
        self.q1 = mlp(spec.in_dim + 2, 1, hidden)
        self.q2 = mlp(spec.in_dim + 2, 1, hidden)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([self.features(obs)[0], act], dim=1)
        return self.q1(x).squeeze(1), self.q2(x).squeeze(1)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    x = x + np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def policy_noise(seeds: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(B, 2) standard normals, one pair per (episode seed, step), from a counter-based hash (SplitMix64, then
    Box-Muller): the same stochastic action whether an episode runs in-process or through the service, alone or in
    any batch, at about 1 µs per row."""
    s = np.asarray(seeds).astype(np.uint64).ravel()
    t = np.asarray(steps).astype(np.uint64).ravel()
    h1 = _splitmix64(_splitmix64(s) ^ (t * np.uint64(2) + np.uint64(1)))
    h2 = _splitmix64(h1)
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

    def __post_init__(self) -> None:
        example = (torch.zeros(4, self.actor.spec.obs_dim), torch.zeros(4, 2))
        # torch.jit.trace is deprecated in favour of torch.compile, which needs a C++ toolchain at run time and
        # seconds to warm up; the traced graph is plain and measured bit-identical to the eager actor.
        with torch.inference_mode(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            self.graph = torch.jit.trace(_ActionGraph(self.actor).eval(), example, check_trace=False)

    @property
    def name(self) -> str:
        return f"{self.manifest.get('name', self.kind)} (trained, {self.manifest['metrics'].get('env_steps')} steps)"

    @property
    def with_waypoint(self) -> bool:
        return self.actor.spec.waypoint is not None

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """(B, obs_dim) -> (B, 2) vectors of norm <= 1. Without ``noise`` the action is the mean's tanh
        (deterministic); with it, the seeded stochastic action."""
        rows = len(obs)
        # MKL picks its sgemm kernel by the row count, and the kernels round differently: one row, 2-9 rows and
        # larger batches differed by up to 6.3e-7. Below MIN_ROWS the call is padded with zero rows, so every row,
        # alone or in any batch, goes through the kernel of large batches and gets the same bits (measured for every
        # batch size up to 300 on 1 and 2 threads, tests/test_sac.py); larger batches already use it. A lone row
        # costs about 40 µs more (78 -> 120 µs on one busy core); from 16 rows on the cost is unchanged.
        size = max(rows, MIN_ROWS)
        x = np.zeros((size, self.actor.spec.obs_dim), np.float32)
        x[:rows] = obs
        z = np.zeros((size, 2), np.float32)
        if noise is not None:
            z[:rows] = noise
        with torch.inference_mode():
            a = self.graph(torch.from_numpy(x), torch.from_numpy(z)).numpy()[:rows].astype(np.float64)
        norm = np.maximum(np.hypot(a[:, 0], a[:, 1]), 1.0)
        return a / norm[:, None]


# role -> (checkpoint infix, algorithm): the hierarchy's low level and the two RL-only baselines
ROLES = {"low_level": ("sac", "sac"), "sac_only": ("sac_rl", "sac"), "ddpg_only": ("ddpg_rl", "ddpg")}


def actor_path(domain: str, view: str = "global", role: str = "low_level") -> Path:
    """models/checkpoints/<domain>_<sac|sac_rl|ddpg_rl>_<view>.safetensors, under the name of the domain whose
    policies a variant reuses (``DomainConfig.model_domain``)."""
    return CHECKPOINT_DIR / f"{get_domain(domain).model_domain}_{ROLES[role][0]}_{view}.safetensors"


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


def sub_state(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """One network's state from a training bundle (``actor.``, ``critic.``, ``critic_t.`` prefixes)."""
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
