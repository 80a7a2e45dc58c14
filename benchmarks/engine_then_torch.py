"""What the engine's parallel kernels do to torch's thread count, and what it costs a plan.

    python benchmarks/engine_then_torch.py [--plans 500]

numba's OpenMP threading layer (the engine's ``reset_parallel`` and ``step_parallel``) sets OpenMP's thread count to
numba's, and torch reads the same count. This sets one torch thread, resets 100 episodes, prints the count torch
then reports, and times ``--plans`` plans of 50 paths (wall and process CPU) with the count as the engine left it and
after setting one thread again. Writes ``benchmarks/results/engine_then_torch.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

import models
from models.dataset import episode_conditions
from sim.domains import get_domain

OUT = Path(__file__).resolve().parent / "results" / "engine_then_torch.md"


def timed(planner: models.DiffusionPlanner, starts: np.ndarray, hideouts: np.ndarray, n: int) -> tuple[float, float]:
    for r in range(20):
        planner.sample(starts[r], hideouts[r], 50, seed=r)
    wall, cpu = time.perf_counter(), time.process_time()
    for r in range(n):
        planner.sample(starts[r % 100], hideouts[r % 100], 50, seed=r)
    return (time.perf_counter() - wall) / n * 1e3, (time.process_time() - cpu) / n * 1e3


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plans", type=int, default=500)
    args = parser.parse_args()
    torch.set_num_threads(1)
    planner = models.load_planner("prisoner_escape")
    before = torch.get_num_threads()
    starts, hideouts, _ = episode_conditions(get_domain("prisoner_escape"), np.arange(20_000, 20_100))
    after = torch.get_num_threads()
    left = timed(planner, starts, hideouts, args.plans)
    torch.set_num_threads(1)
    again = timed(planner, starts, hideouts, args.plans)
    table = (f"`python benchmarks/engine_then_torch.py --plans {args.plans}`: torch's thread count {before} after "
             f"`torch.set_num_threads(1)`, {after} after the engine reset 100 episodes.\n\n"
             "| torch threads | plan of 50 paths, wall ms | process CPU ms |\n|---|---|---|\n"
             f"| {after} (as the engine left them) | {left[0]:.2f} | {left[1]:.2f} |\n"
             f"| 1 (set again) | {again[0]:.2f} | {again[1]:.2f} |\n")
    OUT.write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
