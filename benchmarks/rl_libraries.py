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


def torchrl_ppo(domain: str = "prisoner_escape", num_envs: int = 16, frames: int = 20_480,
                per_batch: int = 2048) -> tuple[float, list[float]]:
    """PPO written with TorchRL's own parts (collector, GAE, clipped loss) on its ``GymWrapper`` of the batched
    engine; env-steps/s over the whole training, and the loss after each batch."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.envs import GymWrapper
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    torch.manual_seed(0)
    env = GymWrapper(sim.make_vec(domain, num_envs=num_envs, action_mode="vector", autoreset_mode="SameStep"))
    size = env.observation_spec["observation"].shape[-1]
    net = nn.Sequential(MLP(in_features=size, out_features=4, num_cells=[64, 64]), NormalParamExtractor())
    policy = ProbabilisticActor(TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
                                spec=env.action_spec, in_keys=["loc", "scale"], distribution_class=TanhNormal,
                                distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True)
    value = ValueOperator(MLP(in_features=size, out_features=1, num_cells=[64, 64]), in_keys=["observation"])
    collector = Collector(env, policy, frames_per_batch=per_batch, total_frames=frames,
                          auto_register_policy_transforms=False)  # the policy needs none
    buffer = ReplayBuffer(storage=LazyTensorStorage(per_batch), sampler=SamplerWithoutReplacement())
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=value, average_gae=True)
    loss = ClipPPOLoss(policy, value)
    optimiser = torch.optim.Adam(loss.parameters(), 3e-4)
    losses, seen, t = [], 0, time.perf_counter()
    for data in collector:
        seen += data.numel()
        advantage(data)
        buffer.extend(data.reshape(-1))
        for _ in range(per_batch // 256):
            out = loss(buffer.sample(256))
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optimiser.zero_grad()
            total.backward()
            optimiser.step()
        losses.append(float(total.detach()))
    collector.shutdown()
    return seen / (time.perf_counter() - t), losses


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
    rows.append(("PPO learning (TorchRL's collector, GAE and clipped loss, 20k env-steps)",
                 "TorchRL GymWrapper of make_vec, autoreset SAME_STEP", torchrl_ppo(num_envs=n)[0]))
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
