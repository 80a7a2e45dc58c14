"""The low-level evader's networks (SAC and DDPG) and their input features. Loading a trained actor to act is
``models.trained_actor``; training is ``models.train_sac``.

The actor sees the evader observation (with the current waypoint for the hierarchy's low level) and returns a 2-D
vector in (-1, 1)^2; the simulator maps it to speed = v_max * norm (clipped to 1) and heading = its angle.

Two choices of ours on top of the paper's MLPs (method.md §4), both fixed functions of the same observation, so
the policy's interface (the observation the simulator defines) is unchanged:

- **Features.** The waypoint vector is divided by 2428 like every position, so the 10-cell reach radius is a
  difference of 0.004 in the input: hard for a ReLU MLP to resolve. The networks also get the unit direction to the
  waypoint, the distance in steps of full speed (clipped to 1) and the log-distance, and each pursuer's distance in
  units of 300 cells (clipped to 4).
- **Residual prior** (low level only). The Gaussian's mean before the tanh is the learned output plus
  ``prior_gain`` times a waypoint-following action (full speed toward the waypoint, slowing linearly within one
  step of it). The untrained policy then already follows the diffusion path; SAC learns the deviations that dodge
  the pursuers instead of rediscovering path following from scratch (residual policy learning). The RL-only
  baselines have no waypoint and no prior.

  The prior is not the scripted follower (``sim.policies.follower``) in torch: the follower's speed fraction is
  |d| / (|d| + 10⁻³·scale), half speed 2.4 cells from the waypoint in Prisoner, the prior's min(|d| / v_max, 1);
  and the prior is a feature the networks compute, inside the traced actor. The shipped actors learned their
  residuals on this prior, so it stays as trained; the follower has its one definition in ``sim``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from sim.domains import DomainConfig
from sim.engine.layout import ObservationLayout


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
    """obs -> [obs clamped, engineered features]; also the residual prior (see the module's docstring)."""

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


def sub_state(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """One network's state from a training bundle (``actor.``, ``critic.``, ``critic_t.`` prefixes)."""
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
