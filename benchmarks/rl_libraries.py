"""Env-steps/s of the simulator through RL libraries nobody here wrote: Stable-Baselines3 over the batched engine
(``sim.sb3.BatchedVecEnv``) against its usual fallback, a ``DummyVecEnv`` of single envs; PPO and SAC learning
through both; TorchRL's ``GymWrapper`` of the batched engine. One process, one torch thread.

    python benchmarks/rl_libraries.py [--envs 16] [--out benchmarks/results/rl_libraries]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import sim
from sim.sb3 import BatchedVecEnv

ROOT = Path(__file__).resolve().parents[1]


def raw_steps(env, steps: int) -> float:
    env.reset()
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, env.num_envs, 2)).astype(np.float32)
    t = time.perf_counter()
    for a in acts:
        env.step(a)
    return env.num_envs * steps / (time.perf_counter() - t)


def learning(algo, env, steps: int, **kw) -> float:
    model = algo("MlpPolicy", env, seed=0, device="cpu", **kw)
    t = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - t)


def main(argv: list[str] | None = None) -> int:
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor
    from torchrl.envs import GymWrapper

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "rl_libraries")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    n = a.envs
    batched = lambda: VecMonitor(BatchedVecEnv("prisoner_escape", num_envs=n))  # noqa: E731
    singles = lambda: VecMonitor(DummyVecEnv([lambda: gym.make("PrisonerEscape-v0")] * n))  # noqa: E731
    rows = [("stepping, random actions", "BatchedVecEnv", raw_steps(batched(), 2000)),
            ("stepping, random actions", "DummyVecEnv of single envs", raw_steps(singles(), 500))]
    for name, make in (("BatchedVecEnv", batched), ("DummyVecEnv of single envs", singles)):
        rows.append(("PPO learning (n_steps 128, 20k env-steps)", name,
                     learning(PPO, make(), 20_480, n_steps=128, batch_size=256)))
        rows.append(("SAC learning (4k env-steps)", name, learning(SAC, make(), 4_096, learning_starts=256)))
    wrapped = GymWrapper(sim.make_vec("prisoner_escape", num_envs=n, action_mode="vector", autoreset_mode="Disabled"))
    wrapped.rollout(10, break_when_any_done=False)
    t = time.perf_counter()
    wrapped.rollout(500, break_when_any_done=False)
    rows.append(("TorchRL GymWrapper rollout (random actions)", "make_vec, autoreset DISABLED",
                 n * 500 / (time.perf_counter() - t)))
    table = [f"Prisoner Escape, {n} episodes at once, one process, one torch thread "
             f"(`python benchmarks/rl_libraries.py --envs {n}`); env-steps/s ↑", "",
             "| what | through | env-steps/s |", "|---|---|---|"]
    table += [f"| {what} | {how} | {rate:,.0f} |" for what, how, rate in rows]
    text = "\n".join(table) + "\n"
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
