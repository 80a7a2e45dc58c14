"""Env-steps per second of the batched engine, pursuit heuristic and detection included.

    python benchmarks/sim_speed.py [--steps 200000] [--batches 1,64,1024] [--out benchmarks/results/sim_speed]

Each batch size runs a fixed number of env-steps with a random-heading full-speed evader; ended episodes are
reset in place (their resets are counted in the time). Two rows per domain and batch: the raw engine and the
Gymnasium VectorEnv (action checks, info arrays, autoreset) on top of it. Then the kernel choice: Prisoner's engine
at B = 64 and 1,024 on the serial kernel, the parallel one and the measured choice (``sim/engine/kernel_choice.py``),
on an idle machine and with one busy process per core beside it. Writes ``sim_speed.json`` (CPU, commit, every
row) and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

import sim
from sim.engine import BatchedEngine, kernels
from sim.machine import cpu_model

KERNELS = {"serial": (kernels.step_serial, kernels.reset_serial),
           "parallel": (kernels.step_parallel, kernels.reset_parallel)}


def bench_engine(domain: str, batch: int, steps: int, kernel: str = "measured") -> float:
    engine = BatchedEngine(sim.get_domain(domain), batch)
    if kernel in KERNELS:
        engine.fix_kernels(*KERNELS[kernel])
    engine.reset(seeds=np.arange(batch))
    rng = np.random.default_rng(0)
    speed = engine.config.evader_speed
    actions = np.stack([np.full(batch, speed), rng.uniform(-np.pi, np.pi, batch)], axis=1)
    engine.step_live(actions)  # warm-up (numba cache load)
    n = max(20, steps // batch)
    t0 = time.perf_counter()
    for _ in range(n):
        engine.step_live(actions)
        ended = np.flatnonzero(engine.state.done)
        if ended.size:
            engine.reset(ended)
    return n * batch / (time.perf_counter() - t0)


def bench_vector_env(domain: str, batch: int, steps: int) -> float:
    env = sim.make_vec(domain, num_envs=batch, reward="rl")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    speed = env.config.evader_speed
    actions = np.stack([np.full(batch, speed), rng.uniform(-np.pi, np.pi, batch)], axis=1)
    env.step(actions)
    n = max(20, steps // batch)
    t0 = time.perf_counter()
    for _ in range(n):
        env.step(actions)
    return n * batch / (time.perf_counter() - t0)


def bench_single_env(domain: str, steps: int) -> float:
    """Microseconds per step of the one-episode gymnasium.Env (info dict and copies included)."""
    env = sim.make(domain, reward="rl")
    env.reset(seed=0)
    action = np.array([env.config.evader_speed, -2.3])
    n = min(steps, 20_000)
    t0 = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()
    return (time.perf_counter() - t0) / n * 1e6


def _busy(stop: float) -> None:
    while time.time() < stop:
        pass


def kernel_rows(steps: int) -> list[dict[str, object]]:
    """Prisoner's engine on each kernel and on the measured choice, idle and beside one busy process per core."""
    rows = []
    for load in ("idle", "loaded"):
        hogs = []
        if load == "loaded":
            ctx = multiprocessing.get_context("spawn")
            hogs = [ctx.Process(target=_busy, args=(time.time() + 600,)) for _ in range(os.cpu_count() or 1)]
            for h in hogs:
                h.start()
            time.sleep(1.0)
        try:
            for batch in (64, 1024):
                for kernel in ("serial", "parallel", "measured"):
                    rows.append({"load": load, "batch": batch, "kernel": kernel,
                                 "steps_per_s": bench_engine("prisoner_escape", batch, steps, kernel)})
                    print(f"| {load} | {batch} | {kernel} | {rows[-1]['steps_per_s']:,.0f} |", flush=True)
        finally:
            for h in hogs:
                h.terminate()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200_000, help="env-steps per measurement")
    parser.add_argument("--batches", default="1,64,1024")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "sim_speed")
    args = parser.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    print(f"machine: {cpu_model()}, python {platform.python_version()}\n")
    print("| domain | B | engine steps/s | engine µs/step (batch) | VectorEnv steps/s |")
    print("|---|---|---|---|---|")
    rows = []
    for domain in ("prisoner_escape", "narco_interdiction"):
        for b in batches:
            e = bench_engine(domain, b, args.steps)
            v = bench_vector_env(domain, b, args.steps)
            rows.append({"domain": domain, "batch": b, "engine_steps_per_s": e, "vector_env_steps_per_s": v})
            print(f"| {domain} | {b} | {e:,.0f} | {b / e * 1e6:,.1f} | {v:,.0f} |", flush=True)
    print("\n| domain | gymnasium.Env µs/step (B = 1) |\n|---|---|")
    single = {}
    for domain in ("prisoner_escape", "narco_interdiction"):
        single[domain] = bench_single_env(domain, args.steps)
        print(f"| {domain} | {single[domain]:.1f} |", flush=True)
    print("\n| load | B | kernel | engine steps/s |\n|---|---|---|---|")
    choice = kernel_rows(args.steps)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parent).stdout.strip()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sim_speed.json").write_text(json.dumps({
        "cpu": cpu_model(), "commit": commit, "date": time.strftime("%Y-%m-%d"), "steps": args.steps,
        "rows": rows, "single_env_us": single, "kernel_choice": choice}, indent=1) + "\n")


if __name__ == "__main__":
    main()
