"""The paper's inference-time table on this machine: diffusion (one batched call) against OMPL RRT* (sequential).

    python benchmarks/plan_speed.py [--domain prisoner_escape] [--repeats 30] [--rrt-repeats 5]

For N in 1, 10, 20, 30, 40, 50: the shipped planner's ``sample`` (targets split over the 3 hideouts; sampling,
constraints, un-normalising, densifying, validity and any resampling all timed), and RRT* planning N paths one
after the other (2000 iterations, goal bias 0, step 50, path length, down-sampled to 10 waypoints; method.md §3).
Each repeat uses another held-out condition. Torch runs on one thread (the service's setting).
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import replace

import numpy as np
import torch

import models
from models.dataset import downsample, episode_conditions, planner_settings
from sim.domains import get_domain
from sim.policies.rrt_star import plan_rrt_star
from sim.world import get_world

SIZES = (1, 10, 20, 30, 40, 50)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default="prisoner_escape")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--rrt-repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=None, help="denoising steps (default: the checkpoint's)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = get_domain(args.domain)
    world = get_world(cfg)
    planner = models.load_planner(args.domain, num_inference_steps=args.steps)
    starts, hideouts, _ = episode_conditions(cfg, np.arange(20_000, 20_000 + max(args.repeats, args.rrt_repeats)))
    # The engine's parallel kernels (numba's OpenMP threading layer) leave OpenMP's thread count at theirs, which
    # torch reads: set one thread again, or the products run on two (measured 2026-12-18: no faster, twice the CPU).
    torch.set_num_threads(1)
    planner.sample(starts[0], hideouts[0], 50, seed=0)  # warm-up (numba cache, allocator)
    settings = replace(planner_settings(cfg), goal_bias=0.0)
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__} (1 thread), "
          f"{planner.scheduler.timesteps.numel()} denoising steps, {args.domain}\n")
    print("| paths | diffusion median ms | diffusion p10–p90 ms | all valid | RRT* median s | RRT* min–max s | "
          "speed-up |")
    print("|---|---|---|---|---|---|---|")
    for n in SIZES:
        times, all_valid = [], 0
        for r in range(args.repeats):
            t0 = time.perf_counter()
            out = planner.sample(starts[r], hideouts[r], n, seed=r)
            times.append(time.perf_counter() - t0)
            all_valid += int(out.valid.all())
        rrt = []
        for r in range(args.rrt_repeats):
            t0 = time.perf_counter()
            for k in range(n):
                target = hideouts[r][k % 3]
                raw = plan_rrt_star(starts[r], target, settings, seed=r * 1000 + k + 1,
                                    land_distance=world.land_distance)
                if raw is not None:
                    downsample(raw, cfg.num_waypoints)
            rrt.append(time.perf_counter() - t0)
        d = np.array(times) * 1e3
        print(f"| {n} | {np.median(d):.2f} | {np.percentile(d, 10):.2f}–{np.percentile(d, 90):.2f} | "
              f"{all_valid}/{args.repeats} | {np.median(rrt):.3f} | {min(rrt):.3f}–{max(rrt):.3f} | "
              f"{np.median(rrt) / np.median(d) * 1e3:,.0f}× |", flush=True)


if __name__ == "__main__":
    main()
