"""The diffusion path planner: N paths from a start to one or more hideouts in one batched pass.

``planner.sample(start, hideouts, num_samples, seed=...)`` splits the samples across the hideouts
(num_samples // k each, the remainder to the last), inpaints start and target at every step, projects the
constraints (map bounds, obstacle discs, land) at every step, then checks every path and resamples the invalid ones
as one batch, at most ``max_resample`` times. A path that is still invalid is returned with ``valid = False``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from .geometry import PathGeometry
from .network import PathDenoiser
from .schedule import DiffusionScheduler, SchedulerConfig


@dataclass
class PlanSamples:
    paths: np.ndarray  # (N, W, 2) cells
    hideout_index: np.ndarray  # (N,) index into the hideouts given
    valid: np.ndarray  # (N,) bool
    rounds: int  # sampling rounds used (1 = no resampling)
    clearance: np.ndarray  # (N,) smallest margin to a constraint, cells (negative: violated)
    first_round_valid: np.ndarray  # (N,) bool: valid without resampling


PRECISIONS = {"fp32": torch.float32, "bf16": torch.bfloat16}
PRECISION_ENV = "DRP_PLANNER_PRECISION"  # the service's setting of the same name, and every benchmark's default


def native_bf16() -> bool:
    """Does this CPU multiply bfloat16 in hardware (AMX tiles or AVX512-BF16)? Without, torch emulates it, several
    times slower than float32 (benchmarks/plan_roofline.py measures both)."""
    return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())


def resolve_precision(precision: str | None = None) -> str:
    """"fp32", "bf16", or "auto" (bf16 where the CPU has it natively, else fp32); None: ``DRP_PLANNER_PRECISION``,
    else fp32."""
    chosen = precision or os.environ.get(PRECISION_ENV) or "fp32"
    if chosen == "auto":
        return "bf16" if native_bf16() else "fp32"
    if chosen not in PRECISIONS:
        raise ValueError(f"precision must be one of {sorted(PRECISIONS)} or 'auto', got {chosen!r}")
    return chosen


class DiffusionPlanner:
    def __init__(self, model: PathDenoiser, geometry: PathGeometry, scheduler: SchedulerConfig | None = None,
                 max_resample: int = 10, domain: str = "", precision: str | None = None) -> None:
        """``scheduler``: the sampling settings (default: every training timestep, noise scale 1). ``precision``:
        the dtype of the denoiser's hidden products while sampling, "fp32", "bf16" (``with_products_in``) or
        "auto" (``resolve_precision``)."""
        precision = resolve_precision(precision)
        self.model = model.eval()
        self.precision = precision
        # What sampling calls: in fp32 it shares ``model``'s weights; in bf16 it is a rounded copy.
        self.graph = (model if precision == "fp32" else model.with_products_in(PRECISIONS[precision])).scripted()
        self.geometry = geometry
        config = scheduler or SchedulerConfig(model.config.num_train_timesteps)
        if config.num_train_timesteps != model.config.num_train_timesteps:
            raise ValueError(f"the scheduler has {config.num_train_timesteps} training timesteps, the denoiser was "
                             f"trained with {model.config.num_train_timesteps}")
        self.scheduler = DiffusionScheduler(config)
        self.max_resample = max_resample
        self.domain = domain
        self.num_waypoints = model.config.num_waypoints
        self.max_hideouts = model.config.cond_dim // 2 - 1

    def condition(self, start: np.ndarray, hideouts: np.ndarray) -> np.ndarray:
        """The model's condition vector: normalised start and hideouts, padded by repeating the last hideout."""
        h = np.asarray(hideouts, dtype=np.float64).reshape(-1, 2)
        if len(h) < self.max_hideouts:
            h = np.concatenate([h, np.repeat(h[-1:], self.max_hideouts - len(h), axis=0)])
        return self.geometry.normalise(np.concatenate([np.asarray(start, dtype=np.float64)[None], h])).ravel()

    @torch.inference_mode()
    def denoise(self, cond: torch.Tensor, groups: torch.Tensor | None, start: torch.Tensor, target: torch.Tensor,
                generators: list[torch.Generator], sizes: list[int]) -> torch.Tensor:
        """One batched reverse pass over several requests; all tensors normalised. cond (G, 8) one row per
        condition, groups (B,) the row of each sample (None: one row for all); start and target (B, 2). Request r
        owns ``sizes[r]`` consecutive samples and draws all their noise from ``generators[r]``, so its result does
        not depend on what it was batched with."""
        g = self.geometry

        def noise() -> torch.Tensor:
            return torch.cat([torch.randn((n, self.num_waypoints, 2), generator=gen, dtype=torch.float32)
                              for gen, n in zip(generators, sizes, strict=True)])

        x = g.inpaint(noise(), start, target)
        steps = self.scheduler.timesteps
        k = cond.shape[0]
        # every step's condition rows in one pass before the loop: per step, the network then only sees the samples
        cin, scale1, shift = self.graph.conditioning(cond.repeat(len(steps), 1), steps.repeat_interleave(k))
        for i in range(len(steps)):
            rows = slice(i * k, (i + 1) * k)
            x0 = self.graph.from_conditioning(x, cin[rows], scale1[:, rows], shift[:, rows], groups)
            # the scheduler's step between the constraints, in one call (in place on x: the network is done with it)
            g.constrained_step(x0, x, noise() if self.scheduler.needs_noise(i) else None, self.scheduler, i, start,
                               target)
        return g.repair(x)

    def sample(self, start: np.ndarray, hideouts: np.ndarray, num_samples: int, seed: int | None = None,
               ) -> PlanSamples:
        return self.sample_many([(start, hideouts, num_samples, seed)])[0]

    def sample_many(self, requests: list[tuple[np.ndarray, np.ndarray, int, int | None]]) -> list[PlanSamples]:
        """Several requests in one batched pass per sampling round.

        Args:
            requests: per request ``(start, hideouts, num_samples, seed)``: the start (2,) and the candidate
                hideouts (H, 2) in cells (x east, y north), how many paths to draw (spread over the hideouts), and
                the seed of its noise (None: a random one); the same seed gives the same paths.

        Returns:
            One ``PlanSamples`` per request, in order: the paths (N, W, 2) in cells, start first and hideout last,
            each one's hideout index and exact validity (``models.path_validity``), the rounds used and every
            path's clearance. Invalid samples are drawn again up to ``max_resample`` rounds; what is still invalid
            then is returned marked so.
        """
        jobs = [_Job.build(self, *r) for r in requests]
        for rounds in range(self.max_resample + 1):
            active = [j for j in jobs if j.todo.size]
            if not active:
                break
            conds, groups, starts, targets = [], [], [], []
            for j in active:
                groups.append(j.group[j.todo] + sum(len(c) for c in conds))
                conds.append(j.cond)
                starts.append(np.repeat(j.start_n[None], j.todo.size, 0))
                targets.append(j.target_n[j.todo])
            single = len(active) == 1 and len(active[0].cond) == 1
            x = self.denoise(torch.from_numpy(np.concatenate(conds)).float(),
                             None if single else torch.from_numpy(np.concatenate(groups)),
                             torch.from_numpy(np.concatenate(starts)).float(),
                             torch.from_numpy(np.concatenate(targets)).float(),
                             [j.generator for j in active], [int(j.todo.size) for j in active])
            cells = self.geometry.cells(x.numpy())
            sizes = [int(j.todo.size) for j in active]
            owners = np.repeat(np.arange(len(active)), sizes)
            starts_c = np.stack([j.start for j in active])[owners]
            targets_c = np.concatenate([j.hideouts[j.index[j.todo]] for j in active])
            cells[:, 0] = starts_c
            cells[:, -1] = targets_c
            margin = self.geometry.clearance(cells)  # one check for every sample of the round
            offset = 0
            for j, n in zip(active, sizes, strict=True):
                j.update(cells[offset:offset + n], margin[offset:offset + n], rounds)
                offset += n
        return [PlanSamples(j.paths, j.index, j.valid, j.rounds, j.margin, j.first) for j in jobs]


@dataclass
class _Job:
    """One request's samples while they are being drawn."""

    start: np.ndarray
    hideouts: np.ndarray
    index: np.ndarray  # target hideout per sample
    group: np.ndarray  # condition row per sample (hideouts beyond the model's condition size come in groups)
    cond: np.ndarray  # (G, 8)
    start_n: np.ndarray
    target_n: np.ndarray
    generator: torch.Generator
    paths: np.ndarray
    valid: np.ndarray
    first: np.ndarray
    todo: np.ndarray
    margin: np.ndarray
    rounds: int = 0

    @classmethod
    def build(cls, planner: DiffusionPlanner, start: np.ndarray, hideouts: np.ndarray, num_samples: int,
              seed: int | None) -> _Job:
        start = np.asarray(start, dtype=np.float64).reshape(2)
        hideouts = np.asarray(hideouts, dtype=np.float64).reshape(-1, 2)
        k = len(hideouts)
        if k < 1:
            raise ValueError("hideouts: at least one is needed")
        if num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {num_samples}")
        counts = [num_samples // k] * k
        counts[-1] += num_samples - sum(counts)
        index = np.repeat(np.arange(k), counts)
        m = planner.max_hideouts
        cond = np.stack([planner.condition(start, hideouts[g:g + m]) for g in range(0, k, m)])
        gen = torch.Generator().manual_seed(int(seed) if seed is not None else int(torch.seed() % 2**63))
        g = planner.geometry
        valid = np.zeros(num_samples, dtype=bool)
        return cls(start, hideouts, index, index // m, cond, g.normalise(start), g.normalise(hideouts[index]), gen,
                   np.empty((num_samples, planner.num_waypoints, 2)), valid, valid.copy(), np.arange(num_samples),
                   np.full(num_samples, -np.inf))

    def update(self, cells: np.ndarray, margin: np.ndarray, round_index: int) -> None:
        """Record a round's paths (endpoints already exact) and their constraint margins."""
        self.paths[self.todo] = cells
        self.margin[self.todo] = margin
        ok = margin > 0
        self.valid[self.todo] = ok
        if round_index == 0:
            self.first = self.valid.copy()
        self.todo = self.todo[~ok]
        self.rounds = round_index + 1
