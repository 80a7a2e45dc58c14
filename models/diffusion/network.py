"""The conditional denoiser: predicts the clean waypoint path x0 from a noisy one.

Why an MLP and not the paper's 2.55 M-parameter 1-D U-Net: a path is only 10 × 2 numbers, and the sampler has to
return 50 paths in a few milliseconds on a CPU, where every layer costs a fixed overhead. A residual MLP with FiLM
conditioning on (start, hideouts, time) reaches the quality targets at a fraction of the cost
(benchmarks/RESULTS.md lists what was tried).
"""

from __future__ import annotations

import copy
import math
import warnings
from dataclasses import asdict, dataclass

import torch
from torch import nn

MIN_ROWS = 16


@dataclass(frozen=True)
class DenoiserConfig:
    num_waypoints: int = 10
    cond_dim: int = 8  # start (2) + 3 hideouts (6), normalised
    hidden: int = 128
    blocks: int = 3
    time_dim: int = 32
    num_train_timesteps: int = 10

    def to_dict(self) -> dict:
        return asdict(self)


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / max(half - 1, 1))
    args = t.float()[:, None] * freqs[None, :]
    return torch.cat([torch.sin(args), torch.cos(args)], dim=1)


class _Block(nn.Module):
    """LayerNorm -> FiLM(scale, shift from the condition) -> Linear -> SiLU -> Linear, residual."""

    def __init__(self, hidden: int, cond: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(hidden)
        self.film = nn.Linear(cond, 2 * hidden)
        self.fc1 = nn.Linear(hidden, hidden)
        self.fc2 = nn.Linear(hidden, hidden)

    def modulation(self, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(1 + scale, shift) from the condition rows: computed per condition, before they are spread to the
        samples, the same numbers as per sample at a fraction of the adds."""
        scale, shift = self.film(c).chunk(2, dim=1)
        return 1 + scale, shift

    def forward(self, h: torch.Tensor, scale1: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        z = self.norm(h) * scale1 + shift
        return h + self.fc2(torch.nn.functional.silu(self.fc1(z)))


class _RoundedProductsBlock(_Block):
    """A block whose fc1 and fc2 hold another dtype (``PathDenoiser.with_products_in``): their input is rounded to
    it, their output comes back to the residual stream's float32."""

    def forward(self, h: torch.Tensor, scale1: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        z = self.norm(h) * scale1 + shift
        return h + self.fc2(torch.nn.functional.silu(self.fc1(z.to(self.fc1.weight.dtype)))).to(h.dtype)


class PathDenoiser(nn.Module):
    """Everything that depends only on (condition, timestep) -- the FiLM parameters and the condition's share of the
    input layer -- is computed per distinct condition: a sampling batch shares one start, one set of hideouts and
    one timestep, so passing ``cond`` and ``t`` with a single row makes those layers cost one row, not N."""

    def __init__(self, config: DenoiserConfig) -> None:
        super().__init__()
        self.config = config
        n = config.num_waypoints * 2
        cond = config.cond_dim + config.time_dim
        self.cond_mlp = nn.Sequential(nn.Linear(cond, config.hidden), nn.SiLU())
        self.inp_x = nn.Linear(n, config.hidden)
        self.inp_c = nn.Linear(config.cond_dim, config.hidden, bias=False)
        self.blocks = nn.ModuleList(_Block(config.hidden, config.hidden) for _ in range(config.blocks))
        self.out = nn.Sequential(nn.LayerNorm(config.hidden), nn.Linear(config.hidden, n))
        self.time_dim = config.time_dim
        self.min_rows = MIN_ROWS

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor,
                groups: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, W, 2) noisy path -> predicted x0 (B, W, 2). ``cond`` (G, cond_dim) and ``t`` (G,) hold one row per
        distinct condition; ``groups`` (B,) says which row each sample uses (None: G == B, or G == 1 for all)."""
        cin, scale1, shift = self.conditioning(cond, t)
        return self.from_conditioning(x, cin, scale1, shift, groups)

    @torch.jit.export
    def conditioning(self, cond: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What depends only on (condition, timestep), per row of ``cond`` (G, cond_dim) and ``t`` (G,): the
        condition's share of the input layer (G, hidden) and every block's FiLM (1 + scale) and shift (blocks, G,
        hidden). The sampler computes it once for all its timesteps, before the loop, not once per step.
        Written for TorchScript too (``scripted``): no recursion, no comprehension over the blocks."""
        # The condition rows always go through the same matrix shapes (padded to a multiple of MIN_ROWS), so a
        # request's result does not depend on what it was batched with.
        g = cond.shape[0]
        pad = (g + self.min_rows - 1) // self.min_rows * self.min_rows - g
        cond_p = torch.cat([cond, cond[-1:].expand(pad, -1)]) if pad > 0 else cond
        t_p = torch.cat([t, t[-1:].expand(pad)]) if pad > 0 else t
        c = self.cond_mlp(torch.cat([cond_p, timestep_embedding(t_p, self.time_dim)], dim=1))
        scales: list[torch.Tensor] = []
        shifts: list[torch.Tensor] = []
        for block in self.blocks:
            scale1, shift = block.modulation(c)
            scales.append(scale1[:g])
            shifts.append(shift[:g])
        return self.inp_c(cond_p)[:g], torch.stack(scales), torch.stack(shifts)

    @torch.jit.export
    def from_conditioning(self, x: torch.Tensor, cin: torch.Tensor, scale1: torch.Tensor, shift: torch.Tensor,
                          groups: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, W, 2) -> predicted x0, given ``conditioning``'s rows (``groups`` as in ``forward``)."""
        b = x.shape[0]
        if b < self.min_rows:  # small products take other kernel paths: pad so few samples compute as in a batch
            reps = (self.min_rows + b - 1) // b
            x = x.repeat(reps, 1, 1)
            if groups is None and cin.shape[0] > 1:  # one condition per sample (training): the copies keep theirs
                groups = torch.arange(b)
            if groups is not None:
                groups = groups.repeat(reps)
        n = x.shape[0]
        if groups is not None:  # index_select: the same copy as fancy indexing, a faster kernel
            cin = cin.index_select(0, groups)
            scale1, shift = scale1.index_select(1, groups), shift.index_select(1, groups)
        h = self.inp_x(x.reshape(n, -1)) + cin
        for i, block in enumerate(self.blocks):
            h = block(h, scale1[i], shift[i])
        return self.out(h).view_as(x)[:b]

    def with_products_in(self, dtype: torch.dtype) -> PathDenoiser:
        """A copy whose blocks' hidden products (fc1 and fc2: 95 % of a sample's FLOPs) run in ``dtype``, e.g.
        bfloat16 where the CPU multiplies it natively (AMX, AVX512-BF16). The norms, the FiLM, the input and output
        layers and the residual stream stay float32: only the products' inputs are rounded, once each."""
        twin = copy.deepcopy(self)
        for block in twin.blocks:
            block.__class__ = _RoundedProductsBlock
            block.fc1.to(dtype)
            block.fc2.to(dtype)
        return twin

    def scripted(self) -> torch.jit.ScriptModule:
        """This network as one TorchScript graph for sampling: the same kernels in the same order (bit-identical,
        tested), without Python between them: a third less time per call for 50 samples, and one release of the
        interpreter lock per call instead of one per operation, which matters when the service's event loop runs
        beside it. Shares this module's parameters. (torch.jit is deprecated in favour of torch.compile, which
        needs a C++ toolchain at run time and seconds of warm-up; the scripted graph needs neither.)"""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return torch.jit.script(self.eval())
