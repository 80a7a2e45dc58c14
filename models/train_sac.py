"""SAC (and DDPG) for the low-level evader, on the batched engine, in one file (CleanRL style).

    python -m models.train_sac --domain prisoner_escape --view global [--total-steps 3000000] [--out DIR]

The agent sees the evader observation with the current diffusion waypoint (27 values in Prisoner) and outputs a 2-D
tanh-squashed vector (speed = v_max · norm, heading = its angle). With ``--reward piece`` (the hierarchy's low level)
every episode draws its waypoints from the shipped diffusion planner, seeded by the episode (the paper's
Algorithm 2); ``--reward rl --waypoints none`` trains the SAC-only / DDPG-only baselines (``--algo ddpg``).

Differences from the reference's schedule (method.md §4), chosen for this machine: many environments step
together and the networks update ``--updates-per-step`` times per batched step instead of once per episode; c_d
anneals linearly over the run. Hyper-parameters are in ``Args``. Progress: a tqdm bar, ``<name>_log.csv``, a PNG
learning curve; checkpoints (safetensors + manifest) every ``--checkpoint-every`` steps, from which ``--resume``
continues (the replay buffer and Adam moments start afresh).

This is the training code of issue 6; the trained checkpoints and Table I are not shipped yet.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from torch import nn
from tqdm import tqdm

import sim

from . import diffusion_waypoints
from .checkpoint import CHECKPOINT_DIR, save_checkpoint
from .sac import Actor, Critic, FeatureSpec, sub_state


@dataclass
class Args:
    domain: str = "prisoner_escape"
    view: str = "global"
    algo: str = "sac"  # or "ddpg"
    reward: str = "piece"  # "rl" for the RL-only baselines
    waypoints: str = "diffusion"  # or "none"
    seed: int = 0
    num_envs: int = 64
    total_steps: int = 3_000_000  # environment steps, all envs together
    learning_starts: int = 20_000
    buffer_size: int = 1_048_576
    batch_size: int = 256
    gamma: float = 0.97
    tau: float = 0.01
    lr: float = 3e-3
    updates_per_step: int = 2  # gradient updates per batched env step
    target_entropy: float = -2.0
    ddpg_noise: float = 0.1
    cd_start: float = 1.0
    cd_end: float = 0.05
    hidden: int = 256
    detection_penalty: float = 1.0  # reward per HS-detected step is -detection_penalty (the spec's is 1)
    init_from: str = ""  # start the networks from another run's checkpoint (e.g. the global view's for local)
    prior_gain: float = 2.0  # residual waypoint-follower prior (models/sac.py); 0 turns it off
    checkpoint_every: int = 200_000
    out: str = ""  # default: models/checkpoints
    name: str = ""  # default: <domain>_<algo>_<view>
    resume: bool = False
    threads: int = 2


class Replay:
    def __init__(self, size: int, obs_dim: int) -> None:
        self.obs = np.zeros((size, obs_dim), np.float32)
        self.next = np.zeros((size, obs_dim), np.float32)
        self.act = np.zeros((size, 2), np.float32)
        self.rew = np.zeros(size, np.float32)
        self.done = np.zeros(size, np.float32)
        self.size, self.pos, self.full = size, 0, False

    def add(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, nxt: np.ndarray, done: np.ndarray) -> None:
        n = len(obs)
        idx = (self.pos + np.arange(n)) % self.size
        self.obs[idx], self.act[idx], self.rew[idx], self.next[idx], self.done[idx] = obs, act, rew, nxt, done
        self.full |= self.pos + n >= self.size
        self.pos = int((self.pos + n) % self.size)

    def __len__(self) -> int:
        return self.size if self.full else self.pos

    def sample(self, n: int, rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
        i = rng.integers(0, len(self), n)
        return tuple(torch.from_numpy(a[i]) for a in (self.obs, self.act, self.rew, self.next, self.done))


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.mul_(1 - tau).add_(tau * s)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.train_sac", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        if f.type == "bool" or isinstance(f.default, bool):
            parser.add_argument(f"--{f.name.replace('_', '-')}", action="store_true", default=f.default)
        else:
            parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    args = Args(**vars(parser.parse_args(argv)))
    if args.algo not in ("sac", "ddpg"):
        parser.error("--algo must be sac or ddpg")
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    # the low level is <domain>_sac_<view>; the RL-only baselines <domain>_<algo>_rl_<view> (models.sac.ROLES)
    name = args.name or (f"{args.domain}_{args.algo}_{args.view}" if args.reward == "piece"
                         else f"{args.domain}_{args.algo}_rl_{args.view}")
    out = Path(args.out) if args.out else CHECKPOINT_DIR
    out.mkdir(parents=True, exist_ok=True)

    provider = diffusion_waypoints(args.domain) if args.waypoints == "diffusion" else None
    env = sim.make_vec(args.domain, num_envs=args.num_envs, view=args.view, reward=args.reward,  # type: ignore[arg-type]
                       waypoints=provider is not None, waypoint_provider=provider, action_mode="vector",
                       autoreset_mode="SameStep")
    obs_dim = env.single_observation_space.shape[0]
    spec = FeatureSpec.for_domain(sim.get_domain(args.domain), waypoints=provider is not None,
                                  prior_gain=args.prior_gain)
    assert spec.obs_dim == obs_dim
    actor = Actor(spec, args.hidden, stochastic=args.algo == "sac")
    critic = Critic(spec, args.hidden)
    critic_t = Critic(spec, args.hidden)
    critic_t.load_state_dict(critic.state_dict())
    actor_t = Actor(spec, args.hidden, stochastic=False) if args.algo == "ddpg" else None
    if actor_t is not None:
        actor_t.load_state_dict(actor.state_dict())
    log_alpha = torch.zeros(1, requires_grad=True)
    opt_a = torch.optim.Adam(actor.parameters(), lr=args.lr)
    opt_c = torch.optim.Adam(critic.parameters(), lr=args.lr)
    opt_alpha = torch.optim.Adam([log_alpha], lr=args.lr)
    start_step = start_episodes = 0
    t0_offset = 0.0
    history: list[dict] = []
    weights = out / f"{name}.safetensors"
    source = weights if args.resume and weights.exists() else Path(args.init_from) if args.init_from else None
    if source is not None:
        state = load_file(str(source))
        actor.load_state_dict(sub_state(state, "actor."))
        critic.load_state_dict(sub_state(state, "critic."))
        critic_t.load_state_dict(sub_state(state, "critic_t."))
        log_alpha.data.copy_(state["log_alpha"])
        if source == weights:
            previous = json.loads(weights.with_suffix(".json").read_text())
            start_step = int(previous["metrics"]["env_steps"])
            start_episodes = int(previous["metrics"].get("episodes", 0))
            # the clock and the history carry over, so the manifest describes the whole run
            t0_offset = float(previous.get("training_seconds", 0.0))
            history = [*previous.get("history", []), {"command": previous.get("command"),
                                                      "until_env_steps": start_step}]

    buffer = Replay(args.buffer_size, obs_dim)
    obs, _ = env.reset(seed=args.seed * 1_000_003 + start_step)
    log_path = out / f"{name}_log.csv"
    log_file = log_path.open("a", newline="")
    writer = csv.writer(log_file)
    if start_step == 0:
        writer.writerow(["env_steps", "episodes", "return_mean", "success", "detections", "q_loss", "actor_loss",
                         "alpha", "seconds"])
    t0 = time.perf_counter() - t0_offset
    episodes, recent = start_episodes, []
    q_loss = a_loss = float("nan")
    step = start_step
    bar = tqdm(total=args.total_steps, initial=start_step, desc=name, unit="step")
    returns = np.zeros(args.num_envs)
    while step < args.total_steps:
        env.distance_coef = max(args.cd_end, args.cd_start - (args.cd_start - args.cd_end) * step / args.total_steps)
        if step < args.learning_starts and not spec.prior_gain:  # with the prior, the untrained actor explores
            act = rng.uniform(-1, 1, (args.num_envs, 2)).astype(np.float32)
        else:
            with torch.no_grad():
                act = actor(torch.from_numpy(obs))[0].numpy()
            if args.algo == "ddpg":
                act = np.clip(act + rng.normal(0, args.ddpg_noise, act.shape), -1, 1).astype(np.float32)
        reweigh = args.detection_penalty != 1.0
        before = env.engine.state.detections.copy() if reweigh else None
        nxt, rew, term, trunc, info = env.step(act)
        done = term | trunc
        if reweigh:
            after = np.where(done, info["episode"]["detections"], env.engine.state.detections) if done.any() \
                else env.engine.state.detections
            rew = rew - (args.detection_penalty - 1.0) * (after - before)
        real_next = nxt.copy()
        if done.any():
            real_next[done] = info["final_obs"][done]
            for i in np.flatnonzero(done):
                recent.append((returns[i] + rew[i], info["episode"]["success"][i], info["episode"]["detections"][i]))
            episodes += int(done.sum())
        returns = np.where(done, 0.0, returns + rew)
        buffer.add(obs, act, rew.astype(np.float32), real_next, done.astype(np.float32))
        obs = nxt
        step += args.num_envs
        bar.update(args.num_envs)
        if len(buffer) >= max(args.batch_size, args.learning_starts):  # also refills the buffer after --resume
            for _ in range(args.updates_per_step):
                o, a, r, o2, d = buffer.sample(args.batch_size, rng)
                with torch.no_grad():
                    if args.algo == "sac":
                        a2, logp2 = actor(o2)
                        q1t, q2t = critic_t(o2, a2)
                        target = r + args.gamma * (1 - d) * (torch.min(q1t, q2t) - log_alpha.exp() * logp2)
                    else:
                        assert actor_t is not None
                        a2, _ = actor_t(o2)
                        q1t, q2t = critic_t(o2, a2)
                        target = r + args.gamma * (1 - d) * torch.min(q1t, q2t)
                q1, q2 = critic(o, a)
                loss_c = ((q1 - target) ** 2).mean() + ((q2 - target) ** 2).mean()
                opt_c.zero_grad(set_to_none=True)
                loss_c.backward()
                opt_c.step()
                new_a, logp = actor(o)
                q1n, q2n = critic(o, new_a)
                if args.algo == "sac":
                    loss_a = (log_alpha.exp().detach() * logp - torch.min(q1n, q2n)).mean()
                else:
                    loss_a = -q1n.mean()
                opt_a.zero_grad(set_to_none=True)
                loss_a.backward()
                opt_a.step()
                if args.algo == "sac":
                    loss_alpha = -(log_alpha * (logp.detach() + args.target_entropy)).mean()
                    opt_alpha.zero_grad(set_to_none=True)
                    loss_alpha.backward()
                    opt_alpha.step()
                soft_update(critic_t, critic, args.tau)
                if actor_t is not None:
                    soft_update(actor_t, actor, args.tau)
                q_loss, a_loss = float(loss_c.detach()), float(loss_a.detach())
        if len(recent) >= 4 * args.num_envs or step >= args.total_steps:
            ret, succ, det = ((float(np.mean(x)) for x in zip(*recent, strict=True)) if recent
                              else (float("nan"),) * 3)  # no episode finished yet
            writer.writerow([step, episodes, ret, succ, det, q_loss, a_loss, float(log_alpha.detach().exp()),
                             round(time.perf_counter() - t0, 1)])
            log_file.flush()
            bar.set_postfix(ret=f"{ret:.1f}", succ=f"{succ:.2f}", det=f"{det:.0f}")
            recent = []
        if step % args.checkpoint_every < args.num_envs or step >= args.total_steps:
            _save(weights, actor, critic, critic_t, log_alpha, args, name, step, episodes, t0, argv, history)
    bar.close()
    log_file.close()
    _plot(log_path, out / f"{name}_curve.png")
    return 0


def _save(weights: Path, actor: Actor, critic: Critic, critic_t: Critic, log_alpha: torch.Tensor, args: Args,
          name: str, step: int, episodes: int, t0: float, argv: list[str] | None, history: list[dict]) -> None:
    bundle = nn.Module()
    bundle.actor, bundle.critic, bundle.critic_t = actor, critic, critic_t
    bundle.register_buffer("log_alpha", log_alpha.detach().clone())
    save_checkpoint(weights, bundle, {
        "kind": args.algo, "domain": args.domain, "view": args.view, "name": name,
        "obs_dim": actor.spec.obs_dim, "features": actor.spec.to_dict(), "hidden": args.hidden,
        "train_args": dataclasses.asdict(args),
        "command": "python -m models.train_sac " + " ".join(sys.argv[1:] if argv is None else argv),
        "training_seconds": round(time.perf_counter() - t0, 1), "torch": torch.__version__, "history": history,
        "metrics": {"env_steps": step, "episodes": episodes},
    })


def _plot(log_path: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    if not rows:
        return
    x = [int(r["env_steps"]) for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
    for ax, key in zip(axes, ("return_mean", "success", "detections"), strict=True):
        ax.plot(x, [float(r[key]) for r in rows])
        ax.set_title(key)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
