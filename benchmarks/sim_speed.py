"""Env-steps per second of the batched engine, pursuit heuristic and detection included.

    python benchmarks/sim_speed.py [--steps 20000] [--batches 1,64,1024]

Each batch size runs a fixed number of env-steps with a random-heading full-speed evader; ended episodes are
reset in place (their resets are counted in the time). Two rows per domain and batch: the raw engine and the
Gymnasium VectorEnv (action checks, info arrays, autoreset) on top of it.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import sim
from sim.engine import BatchedEngine


def bench_engine(domain: str, batch: int, steps: int) -> float:
    engine = BatchedEngine(sim.get_domain(domain), batch)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200_000, help="env-steps per measurement")
    parser.add_argument("--batches", default="1,64,1024")
    args = parser.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}\n")
    print("| domain | B | engine steps/s | engine µs/step (batch) | VectorEnv steps/s |")
    print("|---|---|---|---|---|")
    for domain in ("prisoner_escape", "narco_interdiction"):
        for b in batches:
            e = bench_engine(domain, b, args.steps)
            v = bench_vector_env(domain, b, args.steps)
            print(f"| {domain} | {b} | {e:,.0f} | {b / e * 1e6:,.1f} | {v:,.0f} |", flush=True)
    print("\n| domain | gymnasium.Env µs/step (B = 1) |\n|---|---|")
    for domain in ("prisoner_escape", "narco_interdiction"):
        print(f"| {domain} | {bench_single_env(domain, args.steps):.1f} |", flush=True)


if __name__ == "__main__":
    main()
