"""Noise schedule and ancestral sampler for x0-predicting diffusion (diffusers-style: ``set_timesteps`` / ``step``).

Training uses all ``num_train_timesteps``; sampling may use any decreasing subset of them: the step from t to the
previous kept timestep s uses the exact DDPM posterior q(x_s | x_t, x0) for that pair, so fewer steps need no
retraining.

Every setting of the scheduler lives in one ``SchedulerConfig`` (as diffusers' ``register_to_config`` keeps a
scheduler's settings): the schedule's length and shape, how many reverse steps sampling takes, and the noise scale.
A checkpoint's manifest stores the sampling settings as ``inference_steps`` and ``noise_scale``
(``SchedulerConfig.from_manifest``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import torch


def cosine_alphas_cumprod(num_timesteps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """ᾱ_t for t = 0 … T-1 from the cosine schedule (method.md §2: β = 0.0279 … 0.9990 for T = 10)."""
    def f(k: float) -> float:
        return math.cos(((k / num_timesteps) + s) / (1 + s) * math.pi / 2) ** 2

    betas = [min(1 - f(t + 1) / f(t), max_beta) for t in range(num_timesteps)]
    return torch.cumprod(1 - torch.tensor(betas, dtype=torch.float64), dim=0)


@dataclass(frozen=True)
class SchedulerConfig:
    """The scheduler's settings, all of them."""

    num_train_timesteps: int = 10
    """T, the length of the cosine schedule: training draws t in [0, T); the denoiser is trained for this T."""
    num_inference_steps: int | None = None
    """How many reverse steps sampling takes, evenly spread over the T training timesteps (None: all T)."""
    noise_scale: float = 1.0
    """Multiplies each reverse step's noise: > 1 widens it, for more diverse samples (the shipped planners use 3)."""
    cosine_offset: float = 0.008
    """s of the cosine schedule (Nichol and Dhariwal, 2021)."""
    max_beta: float = 0.999
    """Upper clip of each β_t, so the last step keeps a little signal."""

    @property
    def inference_steps(self) -> int:
        return self.num_inference_steps if self.num_inference_steps is not None else self.num_train_timesteps

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_manifest(cls, manifest: dict[str, Any], num_train_timesteps: int,
                      num_inference_steps: int | None = None) -> SchedulerConfig:
        """A diffusion checkpoint's sampling settings (``inference_steps``, ``noise_scale``; each optional), for a
        denoiser trained with ``num_train_timesteps``; ``num_inference_steps`` overrides the manifest's."""
        steps = num_inference_steps or int(manifest.get("inference_steps", num_train_timesteps))
        return cls(num_train_timesteps, steps, float(manifest.get("noise_scale", 1.0)))


class DiffusionScheduler:
    def __init__(self, config: SchedulerConfig | None = None) -> None:
        self.config = config if config is not None else SchedulerConfig()
        self.num_train_timesteps = self.config.num_train_timesteps
        self.alphas_cumprod = cosine_alphas_cumprod(self.num_train_timesteps, self.config.cosine_offset,
                                                    self.config.max_beta)
        self.set_timesteps(self.config.inference_steps)

    @property
    def noise_scale(self) -> float:
        return self.config.noise_scale

    # ------------------------------------------------------------------ training
    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        a = self.alphas_cumprod.to(x0.dtype)[t].view(-1, *([1] * (x0.dim() - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    # ------------------------------------------------------------------ sampling
    def set_timesteps(self, num_inference_steps: int) -> None:
        """Keep ``num_inference_steps`` evenly spread training timesteps, always including the last one."""
        if not 1 <= num_inference_steps <= self.num_train_timesteps:
            raise ValueError(f"num_inference_steps must be in [1, {self.num_train_timesteps}], "
                             f"got {num_inference_steps}")
        t_max = self.num_train_timesteps - 1
        keep = sorted({round(t_max - k * t_max / max(num_inference_steps - 1, 1)) for k in range(num_inference_steps)},
                      reverse=True)
        self.timesteps = torch.tensor(keep, dtype=torch.long)
        # Per kept step t -> previous kept s (or "clean" after the last): posterior coefficients.
        c0, ct, sigma = [], [], []
        for i, t in enumerate(keep):
            a_t = float(self.alphas_cumprod[t])
            a_s = float(self.alphas_cumprod[keep[i + 1]]) if i + 1 < len(keep) else 1.0
            beta = 1 - a_t / a_s
            c0.append(math.sqrt(a_s) * beta / (1 - a_t))
            ct.append(math.sqrt(a_t / a_s) * (1 - a_s) / (1 - a_t))
            sigma.append(math.sqrt(max((1 - a_s) / (1 - a_t) * beta, 0.0)))
        self._c0, self._ct, self._sigma = c0, ct, sigma

    def needs_noise(self, index: int) -> bool:
        return self._sigma[index] != 0.0

    def coefficients(self, index: int) -> tuple[float, float, float]:
        """``step``'s arithmetic as numbers: x_next = c0 * x0_pred + ct * x + spread * noise (a fused step's)."""
        return self._c0[index], self._ct[index], self.noise_scale * self._sigma[index]

    def step(self, x0_pred: torch.Tensor, index: int, x: torch.Tensor,
             generator: torch.Generator | None = None, noise: torch.Tensor | None = None) -> torch.Tensor:
        """x at kept timestep ``timesteps[index]`` -> x at the next kept timestep (or the clean sample). The
        noise is drawn from ``generator`` unless given."""
        mean = self._c0[index] * x0_pred + self._ct[index] * x
        if not self.needs_noise(index):
            return mean
        if noise is None:
            noise = torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
        return mean + self.noise_scale * self._sigma[index] * noise
