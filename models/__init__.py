"""Learned models: the diffusion path planner (and, with issue 6, the SAC follower and costmaps). Built on ``sim``.

    import models
    planner = models.load_planner("prisoner_escape")
    out = planner.sample(start, hideouts, num_samples=50, seed=0)   # out.paths (N, 10, 2), out.hideout_index, out.valid
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from .checkpoint import CHECKPOINT_DIR, CheckpointError
from .diffusion.planner import DiffusionPlanner, PlanSamples


def load_planner(domain: str, checkpoint: str | Path | None = None, num_inference_steps: int | None = None,
                 max_resample: int = 10) -> DiffusionPlanner:
    """The shipped (or a given) diffusion planner of a domain; raises CheckpointError if it is missing or bad."""
    from sim.domains import get_domain
    from sim.world import get_world

    from .checkpoint import load_into, load_weights
    from .diffusion.geometry import PathGeometry
    from .diffusion.network import DenoiserConfig, PathDenoiser

    path = Path(checkpoint) if checkpoint is not None else CHECKPOINT_DIR / f"{domain}_diffusion.safetensors"
    tensors, manifest = load_weights(path, kind="diffusion", domain=domain)
    try:
        config = DenoiserConfig(**manifest["model"])
    except (KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path.name}: manifest has no usable model config ({exc})") from None
    model = PathDenoiser(config)
    load_into(model, tensors, path.name)
    cfg = get_domain(domain)
    steps = num_inference_steps or int(manifest.get("inference_steps", config.num_train_timesteps))
    noise_scale = float(manifest.get("noise_scale", 1.0))
    return DiffusionPlanner(model, PathGeometry.for_domain(cfg, get_world(cfg)), steps, max_resample, domain,
                            noise_scale)


@lru_cache(maxsize=8)
def shipped_planner(domain: str) -> DiffusionPlanner:
    """The shipped planner, loaded once per process."""
    return load_planner(domain)


__all__ = ["CheckpointError", "DiffusionPlanner", "PlanSamples", "load_planner", "shipped_planner"]
