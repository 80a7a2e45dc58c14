"""Quality of the shipped diffusion planner on held-out conditions, with OMPL RRT* as the yardstick.

    python benchmarks/plan_quality.py --domain prisoner_escape [--conditions 1000] [--rrt-conditions 100]

Held-out conditions are the dataset's validation seeds (never trained on). Per condition:
- validity: 50 paths split over the 3 hideouts in one call; the fraction valid on the first round (no resampling),
  by the planner's check (100 dense points clear of the constraints, exact endpoints, in bounds) and, for circle
  obstacles, by an exact segment-to-disc distance;
- diversity: the mean pairwise distance (pointwise mean over the 10 waypoints) between paths to the same hideout;
- coverage: 50 paths to the held-out RRT* path's own target; covered if some sample comes within 100 cells of it
  (pointwise mean distance).
The same diversity and coverage figures for OMPL RRT* itself (50 fresh RRT* paths with other seeds, down-sampled
the same way) on the first ``--rrt-conditions`` conditions.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch
from tqdm import tqdm

import models
from models.dataset import downsample, load_dataset, planner_settings
from models.diffusion.schedule import DiffusionScheduler
from sim.domains import get_domain
from sim.policies.rrt_star import plan_rrt_star, segment_clearance
from sim.world import get_world


def pointwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean distance between corresponding waypoints; a (n, W, 2), b (m, W, 2) -> (n, m)."""
    return np.hypot(a[:, None, :, 0] - b[None, :, :, 0], a[:, None, :, 1] - b[None, :, :, 1]).mean(axis=2)


def mean_pairwise(paths: np.ndarray) -> float:
    if len(paths) < 2:
        return float("nan")
    d = pointwise(paths, paths)
    return float(d[np.triu_indices(len(paths), 1)].mean())


def exact_valid(paths: np.ndarray, circles: list[tuple[float, float]], clearance: float = 140.0) -> np.ndarray:
    ok = np.ones(len(paths), dtype=bool)
    for n, p in enumerate(paths):
        for (cx, cy) in circles:
            if min(segment_clearance(*p[k], *p[k + 1], cx, cy) for k in range(len(p) - 1)) <= clearance:
                ok[n] = False
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default="prisoner_escape")
    parser.add_argument("--data", default=None)
    parser.add_argument("--conditions", type=int, default=1000)
    parser.add_argument("--rrt-conditions", type=int, default=100)
    parser.add_argument("--samples", type=int, default=50)
    parser.add_argument("--steps", type=int, default=None, help="denoising steps (default: the checkpoint's)")
    parser.add_argument("--checkpoint", default=None, help="weights file (default: the shipped one)")
    parser.add_argument("--noise-scale", type=float, default=None, help="sampler noise scale (default: planner's)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = get_domain(args.domain)
    world = get_world(cfg)
    planner = models.load_planner(args.domain, checkpoint=args.checkpoint, num_inference_steps=args.steps)
    planner.max_resample = 0
    if args.noise_scale is not None:
        planner.scheduler = DiffusionScheduler(replace(planner.scheduler.config, noise_scale=args.noise_scale))
    arrays, _ = load_dataset(args.data or f"data/{args.domain}_paths.npz")
    held = np.flatnonzero(arrays["split"] == "val")[: args.conditions]
    circles = [c.center for c in cfg.circles]
    first_valid, exact_ok, div, covered = [], [], [], []
    t0 = time.perf_counter()
    for i in tqdm(held, desc="diffusion", unit="condition"):
        start, hideouts = arrays["start"][i].astype(float), arrays["hideouts"][i].astype(float)
        out = planner.sample(start, hideouts, args.samples, seed=int(arrays["seeds"][i]))
        first_valid.append(out.first_round_valid)
        if circles:
            exact_ok.append(exact_valid(out.paths, circles))
        div += [mean_pairwise(out.paths[out.hideout_index == h]) for h in range(len(hideouts))]
        target = hideouts[arrays["target"][i]]
        to_target = planner.sample(start, target[None], args.samples, seed=int(arrays["seeds"][i]) + 1)
        covered.append(pointwise(to_target.paths, arrays["waypoints"][i][None].astype(float)).min() <= 100.0)
    elapsed = time.perf_counter() - t0
    settings = planner_settings(cfg)
    rrt_div, rrt_cov = [], []
    for i in tqdm(held[: args.rrt_conditions], desc="RRT* yardstick", unit="condition"):
        start, hideouts = arrays["start"][i].astype(float), arrays["hideouts"][i].astype(float)
        target = hideouts[arrays["target"][i]]
        paths = []
        for k in range(args.samples):
            raw = plan_rrt_star(start, target, settings, seed=(int(arrays["seeds"][i]) * 101 + k + 1) % (2**32 - 1),
                                land_distance=world.land_distance)
            if raw is not None:
                paths.append(downsample(raw, cfg.num_waypoints))
        p = np.array(paths)
        rrt_div.append(mean_pairwise(p))
        rrt_cov.append(pointwise(p, arrays["waypoints"][i][None].astype(float)).min() <= 100.0)
    fv = np.concatenate(first_valid)
    print(f"\n{args.domain}: {len(held)} held-out conditions (dataset validation seeds), {args.samples} paths each, "
          f"{planner.scheduler.timesteps.numel()} denoising steps, noise scale {planner.scheduler.noise_scale}\n")
    print("| figure | diffusion | OMPL RRT* |")
    print("|---|---|---|")
    print(f"| valid on the first round (planner's check) | {fv.mean():.4%} ({(~fv).sum()} of {fv.size} invalid) | "
          "by construction |")
    if exact_ok:
        ev = np.concatenate(exact_ok)
        print(f"| valid by exact segment distance > 140 | {ev.mean():.4%} | by construction (> 150) |")
    rrt_d = f"{np.nanmean(rrt_div):.1f} ({len(rrt_div)} conditions)" if rrt_div else "not run"
    rrt_c = f"{np.mean(rrt_cov):.3f} ({len(rrt_cov)} conditions)" if rrt_cov else "not run"
    print(f"| mean pairwise distance, same hideout (cells) | {np.nanmean(div):.1f} | {rrt_d} |")
    print(f"| held-out RRT* paths covered within 100 cells | {np.mean(covered):.3f} | {rrt_c} |")
    print(f"\n({elapsed:.1f} s for the diffusion side)")


if __name__ == "__main__":
    main()
