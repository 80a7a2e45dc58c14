"""The diffusion path planner: N paths from a start to one or more hideouts in one batched pass.

``planner.sample(start, hideouts, num_samples, seed=...)`` splits the samples across the hideouts
(num_samples // k each, the remainder to the last), inpaints start and target at every step, projects the
constraints (map bounds, obstacle discs, land) at every step, then checks every path and resamples the invalid ones
as one batch, at most ``max_resample`` times. A path that is still invalid is returned with ``valid = False``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .geometry import PathGeometry
from .network import PathDenoiser
from .schedule import DiffusionScheduler


@dataclass
class PlanSamples:
    paths: np.ndarray  # (N, W, 2) cells
    hideout_index: np.ndarray  # (N,) index into the hideouts given
    valid: np.ndarray  # (N,) bool
    rounds: int  # sampling rounds used (1 = no resampling)
    clearance: np.ndarray  # (N,) smallest margin to a constraint, cells (negative: violated)
    first_round_valid: np.ndarray  # (N,) bool: valid without resampling


class DiffusionPlanner:
    def __init__(self, model: PathDenoiser, geometry: PathGeometry, num_inference_steps: int = 10,
                 max_resample: int = 10, domain: str = "", noise_scale: float = 1.0) -> None:
        self.model = model.eval()
        self.geometry = geometry
        self.scheduler = DiffusionScheduler(model.config.num_train_timesteps, noise_scale)
        self.scheduler.set_timesteps(num_inference_steps)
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
    def denoise(self, cond: torch.Tensor, start: torch.Tensor, target: torch.Tensor,
                generator: torch.Generator) -> torch.Tensor:
        """One batched reverse pass; all tensors normalised: cond (1, 8) shared by the batch (or (B, 8)),
        start and target (B, 2)."""
        g = self.geometry
        x = torch.randn((start.shape[0], self.num_waypoints, 2), generator=generator, dtype=torch.float32)
        g.inpaint(x, start, target)
        for i, t in enumerate(self.scheduler.timesteps.tolist()):
            tt = torch.full((cond.shape[0],), t, dtype=torch.long)
            x0 = g.inpaint(self.model(x, tt, cond), start, target)
            x = self.scheduler.step(x0, i, x, generator)
            g.project(g.inpaint(x, start, target))
        return g.repair(x)

    def sample(self, start: np.ndarray, hideouts: np.ndarray, num_samples: int, seed: int | None = None,
               ) -> PlanSamples:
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
        generator = torch.Generator().manual_seed(int(seed) if seed is not None else int(torch.seed() % 2**63))
        # The model is conditioned on up to max_hideouts hideouts: more are taken in groups of that size, each
        # sample conditioned on its target's group (one shared condition row when they all fit in one).
        m = self.max_hideouts
        groups = np.stack([self.condition(start, hideouts[g:g + m]) for g in range(0, k, m)])
        cond_all = torch.from_numpy(groups[index // m] if len(groups) > 1 else groups).float()
        start_n = torch.from_numpy(np.repeat(self.geometry.normalise(start)[None], num_samples, 0)).float()
        target_n = torch.from_numpy(self.geometry.normalise(hideouts[index])).float()
        paths = np.empty((num_samples, self.num_waypoints, 2))
        todo = np.arange(num_samples)
        rounds = 0
        valid = np.zeros(num_samples, dtype=bool)
        first = valid
        while todo.size and rounds <= self.max_resample:
            x = self.denoise(cond_all[todo] if len(groups) > 1 else cond_all, start_n[todo], target_n[todo], generator)
            cells = self.geometry.cells(x.numpy())
            cells[:, 0] = start
            cells[:, -1] = hideouts[index[todo]]
            paths[todo] = cells
            ok = self.geometry.valid(cells, start, hideouts[index[todo]])
            valid[todo] = ok
            if rounds == 0:
                first = valid.copy()
            todo = todo[~ok]
            rounds += 1
        return PlanSamples(paths, index, valid, rounds, self.geometry.clearance(paths), first)
