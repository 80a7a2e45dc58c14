"""Costmaps of detection risk: built from rollouts of the trained hierarchy (the paper's Algorithm 3), stored as a
checkpoint, drawn as a PNG, with its CLI. Scoring paths on a costmap is ``models.path_scoring``.

    python -m models.costmap --domain prisoner_escape [--episodes 1500] [--view global]
    python -m models.costmap --domain prisoner_escape_new_cameras   # a variant: its own costmap, reused models

Grid convention (method.md §5): ``grid[row, col]`` with row 0 the top of the map, ``resolution`` cells per pixel,
values in [0, 1]; obstacles are 1.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from tqdm import tqdm

from sim.domains import DomainConfig, domain_arg, get_domain
from sim.world import World, get_world

from .checkpoint import CheckpointError, checkpoint_dir, load_weights, save_checkpoint

RESOLUTION = 10.0


def grid_shape(cfg: DomainConfig, resolution: float = RESOLUTION) -> tuple[int, int]:
    return math.ceil(cfg.height / resolution), math.ceil(cfg.width / resolution)


def obstacle_grid(cfg: DomainConfig, world: World, resolution: float = RESOLUTION) -> np.ndarray:
    """1 on the obstacle pixels, 0 elsewhere: the mountain's plus-shaped pixel rule of method.md §5 (generalised to
    every circle obstacle) and every pixel that holds land."""
    rows, cols = grid_shape(cfg, resolution)
    grid = np.zeros((rows, cols))
    i = np.arange(cols)[None, :]
    j = (rows - 1 - np.arange(rows))[:, None]  # y-pixel of each row
    for c in cfg.circles:
        ci, cj = c.center[0] / resolution - 0.5, c.center[1] / resolution - 0.5
        plus = ((np.abs(i - ci) <= 7) & (np.abs(j - cj) <= 14)) | ((np.abs(i - ci) <= 14) & (np.abs(j - cj) <= 7))
        grid[plus] = 1.0
    if world.land is not None:
        land = cv2.resize(world.land.T[::-1].astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA)
        grid[land > 0] = 1.0
    return grid


# ---------------------------------------------------------------------------------------------- building
@dataclass(frozen=True)
class RiskRule:
    epsilon: float  # a pursuer closer than this (cells) to the evader is a risk event
    sigma: float  # Gaussian std, cells


RISK = {"prisoner_escape": RiskRule(20.0, 24.0), "narco_interdiction": RiskRule(30.0, 24.0)}


def risk_rule(domain: str) -> RiskRule:
    """The risk rule of a domain; a variant (new cameras or sensors) keeps the rule of the domain whose models it
    reuses, since ε and σ are properties of the pursuers and the map, which a variant shares. [O] A world of the
    user's own gets ε = max(20, evader speed), which gives both paper domains their spec values, and σ = 24."""
    cfg = get_domain(domain)
    return RISK.get(cfg.model_domain) or RiskRule(max(20.0, float(cfg.evader_speed)), 24.0)


def risk_events(positions: np.ndarray, pursuers: np.ndarray, sees: np.ndarray | None, epsilon: float) -> np.ndarray:
    """Evader positions (B, 2) where some pursuer (B, P, 2) is within epsilon (and seen, when ``sees`` is given)."""
    near = np.linalg.norm(pursuers - positions[:, None, :], axis=2) < epsilon
    if sees is not None:
        near &= sees
    return positions[near.any(axis=1)]


def accumulate(events: np.ndarray, cfg: DomainConfig, sigma: float, resolution: float = RESOLUTION,
               chunk: int = 4096) -> np.ndarray:
    """Sum of isotropic Gaussians (std ``sigma`` cells) at the events, at pixel centres; row 0 = top; unnormalised.
    Separable: sum_i gy_i ⊗ gx_i is one matrix product per chunk of events."""
    rows, cols = grid_shape(cfg, resolution)
    xs = np.arange(cols) * (cfg.width / max(cols - 1, 1))
    ys = np.arange(rows) * (cfg.height / max(rows - 1, 1))
    out = np.zeros((rows, cols))
    for a in range(0, len(events), chunk):
        e = events[a:a + chunk]
        gx = np.exp(-0.5 * ((xs[None, :] - e[:, :1]) / sigma) ** 2)
        gy = np.exp(-0.5 * ((ys[None, :] - e[:, 1:2]) / sigma) ** 2)
        out += gy.T @ gx
    return out[::-1].copy()


def finish(heat: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Normalise by the maximum and mark the obstacles (element-wise max with 1)."""
    peak = heat.max()
    grid = heat / peak if peak > 0 else heat.copy()
    return np.maximum(grid, obstacles)


class _GridModule(torch.nn.Module):
    def __init__(self, grid: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("grid", torch.from_numpy(np.ascontiguousarray(grid, dtype=np.float64)))


def costmap_path(domain: str) -> Path:
    """Per domain *and* per variant (unlike the planner and the policies): a costmap is what new cameras change."""
    return checkpoint_dir(domain) / f"{get_domain(domain).name}_costmap.safetensors"


def save_costmap(path: Path, grid: np.ndarray, manifest: dict[str, Any]) -> dict[str, Any]:
    return save_checkpoint(path, _GridModule(grid), {**manifest, "kind": "costmap", "shape": list(grid.shape)})


def load_costmap(domain: str, path: str | Path | None = None) -> tuple[np.ndarray, float, dict[str, Any]]:
    """(grid, resolution, manifest) of the shipped learned costmap; CheckpointError if missing or bad."""
    path = Path(path) if path is not None else costmap_path(domain)
    tensors, manifest = load_weights(path, kind="costmap", domain=get_domain(domain).name)
    grid = tensors.get("grid")
    cfg = get_domain(domain)
    resolution = float(manifest.get("resolution", RESOLUTION))
    if grid is None or tuple(grid.shape) != grid_shape(cfg, resolution):
        raise CheckpointError(f"costmap {path.name} has no grid of shape {grid_shape(cfg, resolution)}")
    return grid.numpy().astype(np.float64), resolution, manifest


def draw(grid: np.ndarray, cfg: DomainConfig, world: World, resolution: float, png: Path,
         title: str = "") -> None:
    """The costmap with the cameras on top (white crosses), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6.2))
    im = ax.imshow(grid, cmap="magma", extent=(0, cfg.width, 0, cfg.height), vmin=0, vmax=1)
    cams = np.array([(c.x, c.y) for c in world.cameras])
    if len(cams):
        ax.scatter(cams[:, 0], cams[:, 1], marker="x", c="cyan", s=30, label="cameras")
        ax.legend(loc="lower right")
    ax.set_title(title or f"{cfg.name} learned costmap")
    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def camera_affinity(grid: np.ndarray, world: World, resolution: float, obstacles: np.ndarray,
                    radius: float = 100.0) -> dict[str, float]:
    """How much of the costmap's mass lies within ``radius`` cells of a camera, against the share of the map's
    area that lies there: a ratio above 1 means the hot spots sit near cameras."""
    rows, cols = grid.shape
    xs = (np.arange(cols) + 0.5) * resolution
    ys = (rows - 1 - np.arange(rows) + 0.5) * resolution
    near = np.zeros(grid.shape, dtype=bool)
    for c in world.cameras:
        near |= np.hypot(xs[None, :] - c.x, ys[:, None] - c.y) <= radius
    risk = np.where(obstacles > 0, 0.0, grid)
    mass = float(risk[near].sum() / max(risk.sum(), 1e-12))
    area = float(near[obstacles == 0].mean())
    return {"mass_near_cameras": mass, "area_near_cameras": area, "ratio": mass / max(area, 1e-12)}


def build(domain: str, view: str, episodes: int, batch: int, seed0: int = 0,
          method: str = "diffusion_rl") -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Roll out the hierarchy (``diffusion_rl``: 1 diffusion path to a random hideout, the SAC follower) on seeds
    seed0..seed0+episodes-1 and record the risk events. Returns (grid, events, stats)."""
    from sim.runner import prepare

    cfg = get_domain(domain)
    rule = risk_rule(domain)
    events: list[np.ndarray] = []
    stats = {"episodes": 0, "success": 0.0, "detections": 0.0, "steps": 0}
    seeds = list(range(seed0, seed0 + episodes))
    for a in tqdm(range(0, episodes, batch), desc=f"costmap rollouts {cfg.name}", unit="batch"):
        chunk = seeds[a:a + batch]
        engine, policy = prepare(domain, view, method, chunk, plugins=[f"{__package__}.learned_methods"])
        s = engine.state
        while not s.done.all():
            live = ~s.done
            engine.step_live(policy.act(engine.obs))
            sees = s.evader_sees[live] if view == "local" else None
            events.append(risk_events(s.evader_pos[live], s.pursuer_pos[live], sees, rule.epsilon))
            stats["steps"] += int(live.sum())
        stats["episodes"] += len(chunk)
        stats["success"] += float(s.success.sum())
        stats["detections"] += float(s.detections.sum())
    ev = np.concatenate(events) if events else np.zeros((0, 2))
    world = get_world(cfg)
    grid = finish(accumulate(ev, cfg, rule.sigma), obstacle_grid(cfg, world))
    stats["success"] /= max(stats["episodes"], 1)
    stats["detections"] /= max(stats["episodes"], 1)
    stats["events"] = len(ev)
    return grid, ev, stats


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m models.costmap", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="prisoner_escape", type=domain_arg,
                   help="a shipped world (worlds/), a world file or a fitted bundle folder")
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--episodes", type=int, default=1500)
    p.add_argument("--batch", type=int, default=250)
    p.add_argument("--out", default="", help="folder (default: models/checkpoints)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--method", default="diffusion_rl",
                   help="the rolled-out method (Algorithm 3 uses the hierarchy, diffusion_rl; any registered method "
                        "name, e.g. a scripted one to exercise the code path without a trained low level)")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    grid, _events, stats = build(a.domain, a.view, a.episodes, a.batch, method=a.method)
    cfg = get_domain(a.domain)
    world = get_world(cfg)
    obstacles = obstacle_grid(cfg, world)
    out = Path(a.out) if a.out else checkpoint_dir(a.domain)
    weights = out / f"{cfg.name}_costmap.safetensors"
    free = grid[obstacles == 0]
    summary = {"mean": float(free.mean()), "share_above_0.5": float((free > 0.5).mean()),
               "share_above_0.2": float((free > 0.2).mean()), "share_above_0.01": float((free > 0.01).mean())}
    peak = np.unravel_index(np.argmax(np.where(obstacles > 0, -1, grid)), grid.shape)
    summary["peak_world"] = [float((peak[1] + 0.5) * RESOLUTION), float((grid.shape[0] - 1 - peak[0] + 0.5)
                                                                          * RESOLUTION)]
    summary.update(camera_affinity(grid, world, RESOLUTION, obstacles))
    manifest = save_costmap(weights, grid, {
        "domain": cfg.name, "view": a.view, "resolution": RESOLUTION, "rule": vars(risk_rule(a.domain)),
        "models_from": cfg.model_domain,
        "command": "python -m models.costmap " + " ".join(sys.argv[1:] if argv is None else argv),
        "rollout_seeds": [0, a.episodes - 1],
        "policy": ("diffusion_rl (shipped SAC follower, stochastic)" if a.method == "diffusion_rl" else a.method),
        "training_seconds": round(time.perf_counter() - t0, 1), "metrics": {**stats, **summary}})
    draw(grid, cfg, world, RESOLUTION, out / f"{cfg.name}_costmap.png",
         f"{cfg.name}: risk from {stats['episodes']} rollouts ({stats['events']} events)")
    print({k: manifest[k] for k in ("weights", "sha256")}, manifest["metrics"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
