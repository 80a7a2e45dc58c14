"""Learned models: the diffusion path planner, the SAC low level, the learned costmaps. Built on ``sim``.

    import models
    planner = models.load_planner("prisoner_escape")
    out = planner.sample(start, hideouts, num_samples=50, seed=0)   # out.paths (N, 10, 2), out.hideout_index, out.valid
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np

from .checkpoint import CheckpointError, checkpoint_dir
from .diffusion.planner import DiffusionPlanner, PlanSamples


def load_planner(domain: str, checkpoint: str | Path | None = None, num_inference_steps: int | None = None,
                 max_resample: int = 10, precision: str | None = None) -> DiffusionPlanner:
    """The shipped (or a given) diffusion planner of a domain; raises CheckpointError if it is missing or bad. A
    variant (``DomainConfig.models_from``) gets the planner of the domain it reuses, on its own (identical) map.
    ``precision``: see ``DiffusionPlanner`` (None: ``DRP_PLANNER_PRECISION``, else fp32)."""
    from sim.domains import get_domain
    from sim.world import get_world

    from .checkpoint import load_into, load_weights
    from .diffusion.geometry import PathGeometry
    from .diffusion.network import DenoiserConfig, PathDenoiser
    from .diffusion.schedule import SchedulerConfig

    owner = get_domain(domain).model_domain
    path = Path(checkpoint) if checkpoint is not None else checkpoint_dir(owner) / f"{owner}_diffusion.safetensors"
    tensors, manifest = load_weights(path, kind="diffusion", domain=owner)
    try:
        config = DenoiserConfig(**manifest["model"])
    except (KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path.name}: manifest has no usable model config ({exc})") from None
    model = PathDenoiser(config)
    load_into(model, tensors, path.name)
    cfg = get_domain(domain)
    scheduler = SchedulerConfig.from_manifest(manifest, config.num_train_timesteps, num_inference_steps)
    return DiffusionPlanner(model, PathGeometry.for_domain(cfg, get_world(cfg)), scheduler, max_resample, domain,
                            precision)


@lru_cache(maxsize=8)
def shipped_planner(domain: str) -> DiffusionPlanner:
    """The shipped planner, loaded once per process."""
    return load_planner(domain)


def diffusion_waypoints(domain: str) -> Callable[[np.ndarray, np.ndarray, int], np.ndarray]:
    """A waypoint provider for the simulator: one diffusion path per episode, to a hideout drawn by the episode
    seed, sampled with that seed (the Diffusion-only baseline and the paper's Algorithm 2)."""
    planner = shipped_planner(domain)

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        target = hideouts[np.random.default_rng(seed).integers(len(hideouts))]
        return planner.sample(start, target[None], 1, seed=seed).paths[0]

    return provider


__all__ = ["CheckpointError", "DiffusionPlanner", "PlanSamples", "diffusion_waypoints", "load_planner",
           "shipped_planner"]
