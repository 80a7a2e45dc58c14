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

Reading order: ``Args``, the replay buffer, the networks and their optimisers (``Agent``), one update function per
algorithm (``sac_update``, ``ddpg_update``, chosen once in ``main``), then ``main``'s loop: act, step, store, update,
log, checkpoint. The file is a little over 400 lines on purpose: as in CleanRL, the whole training algorithm reads in
one place; about a quarter of it is the ``Args`` docstrings.
"""

from __future__ import annotations

import argparse
import ast
import csv
import dataclasses
import itertools
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file
from torch import nn
from tqdm import tqdm

import sim
from sim.domains import get_domain

from . import diffusion_waypoints, provenance
from .checkpoint import checkpoint_dir, save_checkpoint, sha256_file
from .sac import Actor, Critic, FeatureSpec, sub_state


@dataclass
class Args:
    domain: str = "prisoner_escape"
    """the domain to train in (a registered name)"""
    view: str = "global"
    """the evader's view: global (every pursuer seen) or local (only those it detects)"""
    algo: str = "sac"
    """sac or ddpg"""
    reward: str = "piece"
    """piece: the hierarchy's waypoint-following reward; rl: the RL-only baselines' reward"""
    waypoints: str = "diffusion"
    """diffusion: waypoints from the shipped diffusion planner in the observation; none: no waypoints (RL only)"""
    seed: int = 0
    """seed of the networks' initialisation, the exploration and the environments"""
    num_envs: int = 64
    """environments stepped together in one batched engine"""
    total_steps: int = 3_000_000
    """environment steps to train for, all environments together"""
    learning_starts: int = 20_000
    """replay transitions to collect before the first update"""
    buffer_size: int = 1_048_576
    """replay buffer capacity, in transitions"""
    batch_size: int = 256
    """transitions per gradient update"""
    gamma: float = 0.97
    """discount factor"""
    tau: float = 0.01
    """target networks' soft-update rate"""
    lr: float = 3e-3
    """Adam learning rate of the actor, the critics and the entropy coefficient"""
    updates_per_step: int = 2
    """gradient updates per batched environment step"""
    target_entropy: float = -2.0
    """SAC's entropy target for the automatic temperature"""
    ddpg_noise: float = 0.1
    """std of DDPG's Gaussian exploration noise on the action vector"""
    cd_start: float = 1.0
    """distance coefficient c_d of the reward at the start; it anneals linearly to cd_end"""
    cd_end: float = 0.05
    """distance coefficient c_d at the end of the run"""
    hidden: int = 256
    """width of the actor's and the critics' hidden layers"""
    detection_penalty: float = 1.0
    """reward per step the evader is detected is -detection_penalty (the spec's is 1)"""
    init_from: str = ""
    """start the networks from another run's checkpoint (e.g. the global view's for local)"""
    prior_gain: float = 2.0
    """gain of the residual waypoint-follower prior (models/sac.py); 0 turns it off"""
    checkpoint_every: int = 200_000
    """environment steps between checkpoints"""
    max_minutes: float = 0.0
    """wall-clock minutes this run may train (0: no limit): at the deadline it saves and stops with the steps it
    has, and c_d's anneal follows the clock as well as the steps, so that it ends at cd_end either way"""
    out: str = ""
    """folder for checkpoints, log and curve (default: models/checkpoints)"""
    name: str = ""
    """run name (default: <domain>_<algo>_<view>, or <domain>_<algo>_rl_<view> for --reward rl)"""
    resume: bool = False
    """continue from the run's own checkpoint in --out, if there is one"""
    threads: int = 2
    """torch CPU threads"""


def field_docs(cls: type) -> dict[str, str]:
    """Each dataclass field's docstring (the string literal under it): the help ``--help`` shows, written once
    beside the field as CleanRL writes it for tyro. Read from this file's source by path, not with
    ``inspect.getsource``, which cannot find the class when the module runs as ``__main__`` through runpy."""
    tree = ast.parse(Path(__file__).read_text(encoding="utf-8"))
    body = next(node.body for node in tree.body if isinstance(node, ast.ClassDef) and node.name == cls.__name__)
    docs = {}
    for node, after in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            docs[node.target.id] = after.value.value
    return docs


def parse_args(argv: list[str] | None) -> Args:
    parser = argparse.ArgumentParser(prog="python -m models.train_sac", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    docs = field_docs(Args)
    for f in dataclasses.fields(Args):
        flag, help_text = f"--{f.name.replace('_', '-')}", f"{docs[f.name]} (default: {f.default!r})"
        if f.type == "bool" or isinstance(f.default, bool):
            parser.add_argument(flag, action="store_true", default=f.default, help=help_text)
        else:
            parser.add_argument(flag, type=type(f.default), default=f.default, help=help_text)
    args = Args(**vars(parser.parse_args(argv)))
    if args.algo not in UPDATES:
        parser.error("--algo must be sac or ddpg")
    return args


def run_name(args: Args) -> str:
    """The low level is <domain>_sac_<view>; the RL-only baselines <domain>_<algo>_rl_<view>
    (``models.trained_actor.ROLES`` finds them by these names)."""
    if args.name:
        return args.name
    if args.reward == "piece":
        return f"{get_domain(args.domain).name}_{args.algo}_{args.view}"
    return f"{get_domain(args.domain).name}_{args.algo}_rl_{args.view}"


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
        """(observations, actions, rewards, next observations, dones) of n transitions drawn with replacement."""
        i = rng.integers(0, len(self), n)
        return tuple(torch.from_numpy(a[i]) for a in (self.obs, self.act, self.rew, self.next, self.done))


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.mul_(1 - tau).add_(tau * s)


@dataclass
class Agent:
    """The networks and their optimisers. DDPG has a target actor; SAC samples its next actions from the actor
    itself. Both keep the entropy coefficient (unused by DDPG) so every checkpoint has the same tensors."""

    actor: Actor
    critic: Critic
    critic_target: Critic
    actor_target: Actor | None
    log_alpha: torch.Tensor
    actor_optimizer: torch.optim.Optimizer
    critic_optimizer: torch.optim.Optimizer
    alpha_optimizer: torch.optim.Optimizer

    @classmethod
    def build(cls, args: Args, spec: FeatureSpec) -> Agent:
        # Built in this order (actor, critic, critic target, actor target): each draws its initial weights from
        # torch's generator in turn, so a seed gives the same networks as every earlier run of this script.
        actor = Actor(spec, args.hidden, stochastic=args.algo == "sac")
        critic = Critic(spec, args.hidden)
        critic_target = Critic(spec, args.hidden)
        critic_target.load_state_dict(critic.state_dict())
        actor_target = Actor(spec, args.hidden, stochastic=False) if args.algo == "ddpg" else None
        if actor_target is not None:
            actor_target.load_state_dict(actor.state_dict())
        log_alpha = torch.zeros(1, requires_grad=True)
        return cls(actor, critic, critic_target, actor_target, log_alpha,
                   torch.optim.Adam(actor.parameters(), lr=args.lr), torch.optim.Adam(critic.parameters(), lr=args.lr),
                   torch.optim.Adam([log_alpha], lr=args.lr))

    def load(self, state: dict[str, torch.Tensor]) -> None:
        """Weights from a checkpoint bundle. (A DDPG target actor is not in the bundle: it keeps its initial copy
        of the actor, as it always has on resume.)"""
        self.actor.load_state_dict(sub_state(state, "actor."))
        self.critic.load_state_dict(sub_state(state, "critic."))
        self.critic_target.load_state_dict(sub_state(state, "critic_t."))
        self.log_alpha.data.copy_(state["log_alpha"])


def update_critic(agent: Agent, obs: torch.Tensor, act: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    qf1, qf2 = agent.critic(obs, act)
    qf_loss = ((qf1 - target) ** 2).mean() + ((qf2 - target) ** 2).mean()
    agent.critic_optimizer.zero_grad(set_to_none=True)
    qf_loss.backward()
    agent.critic_optimizer.step()
    return qf_loss


def step_optimizer(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


def sac_update(agent: Agent, batch: tuple[torch.Tensor, ...], args: Args) -> tuple[float, float]:
    """One SAC update (twin critics, the actor, the temperature, the critic target); (critic loss, actor loss)."""
    obs, act, rew, next_obs, done = batch
    with torch.no_grad():
        next_act, next_logp = agent.actor(next_obs)
        qf1_next_target, qf2_next_target = agent.critic_target(next_obs, next_act)
        soft_value = torch.min(qf1_next_target, qf2_next_target) - agent.log_alpha.exp() * next_logp
        target = rew + args.gamma * (1 - done) * soft_value
    qf_loss = update_critic(agent, obs, act, target)
    new_act, logp = agent.actor(obs)
    qf1_new, qf2_new = agent.critic(obs, new_act)
    actor_loss = (agent.log_alpha.exp().detach() * logp - torch.min(qf1_new, qf2_new)).mean()
    step_optimizer(agent.actor_optimizer, actor_loss)
    step_optimizer(agent.alpha_optimizer, -(agent.log_alpha * (logp.detach() + args.target_entropy)).mean())
    soft_update(agent.critic_target, agent.critic, args.tau)
    return float(qf_loss.detach()), float(actor_loss.detach())


def ddpg_update(agent: Agent, batch: tuple[torch.Tensor, ...], args: Args) -> tuple[float, float]:
    """One DDPG update (the critics toward the target actor's value, the actor up the first critic, both targets);
    (critic loss, actor loss)."""
    obs, act, rew, next_obs, done = batch
    assert agent.actor_target is not None
    with torch.no_grad():
        next_act, _ = agent.actor_target(next_obs)
        qf1_next_target, qf2_next_target = agent.critic_target(next_obs, next_act)
        target = rew + args.gamma * (1 - done) * torch.min(qf1_next_target, qf2_next_target)
    qf_loss = update_critic(agent, obs, act, target)
    new_act, _ = agent.actor(obs)
    qf1_new, _ = agent.critic(obs, new_act)
    actor_loss = -qf1_new.mean()
    step_optimizer(agent.actor_optimizer, actor_loss)
    soft_update(agent.critic_target, agent.critic, args.tau)
    soft_update(agent.actor_target, agent.actor, args.tau)
    return float(qf_loss.detach()), float(actor_loss.detach())


Update = Callable[[Agent, tuple[torch.Tensor, ...], Args], tuple[float, float]]
UPDATES: dict[str, Update] = {"sac": sac_update, "ddpg": ddpg_update}


def explore(agent: Agent, obs: np.ndarray, step: int, args: Args, rng: np.random.Generator) -> np.ndarray:
    """The actions to take: uniform before learning starts (unless the prior already steers the untrained actor
    along the path), then the actor's (a sample for SAC, the mean plus Gaussian noise for DDPG)."""
    if step < args.learning_starts and not agent.actor.spec.prior_gain:
        return rng.uniform(-1, 1, (args.num_envs, 2)).astype(np.float32)
    with torch.no_grad():
        act = agent.actor(torch.from_numpy(obs))[0].numpy()
    if args.algo == "ddpg":
        act = np.clip(act + rng.normal(0, args.ddpg_noise, act.shape), -1, 1).astype(np.float32)
    return act


@dataclass
class Progress:
    """Where a run stands; what a resumed run takes over from its checkpoint."""

    step: int = 0
    episodes: int = 0
    seconds_before: float = 0.0  # training time of the earlier sessions of this run
    history: list[dict[str, Any]] = field(default_factory=list)  # the earlier sessions' commands
    init_from: dict[str, Any] | None = None  # the checkpoint a fine-tune started from (its sha256, command, steps)


def restore(agent: Agent, args: Args, weights: Path) -> Progress:
    """Resume the run's own checkpoint (--resume), or start from another run's weights (--init-from), or fresh."""
    source = weights if args.resume and weights.exists() else Path(args.init_from) if args.init_from else None
    if source is None:
        return Progress()
    agent.load(load_file(str(source)))
    if source != weights:  # a fine-tune: its own count starts at 0, the lineage records what it started from
        provenance.note_read(source, sha256_file(source))  # its start is one of its inputs
        earlier = json.loads(source.with_suffix(".json").read_text())
        return Progress(init_from={"sha256": earlier.get("sha256"), "command": earlier.get("command"),
                                   "env_steps": int(earlier["metrics"].get("total_env_steps",
                                                                           earlier["metrics"]["env_steps"])),
                                   "history": earlier.get("history", [])})
    previous = json.loads(weights.with_suffix(".json").read_text())
    step = int(previous["metrics"]["env_steps"])
    # the clock and the history carry over, so the manifest describes the whole run
    return Progress(step, int(previous["metrics"].get("episodes", 0)), float(previous.get("training_seconds", 0.0)),
                    [*previous.get("history", []), {"command": previous.get("command"), "until_env_steps": step}],
                    previous.get("init_from"))


def detection_reweighted(env: Any, rew: np.ndarray, done: np.ndarray, info: dict[str, Any], before: np.ndarray,
                         penalty: float) -> np.ndarray:
    """The reward with each detected step costing ``penalty`` instead of the environment's 1."""
    after = np.where(done, info["final_info"]["metrics"]["detections"], env.engine.state.detections) if done.any() \
        else env.engine.state.detections
    return rew - (penalty - 1.0) * (after - before)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    name = run_name(args)
    out = Path(args.out) if args.out else checkpoint_dir(args.domain)
    out.mkdir(parents=True, exist_ok=True)

    provider = diffusion_waypoints(args.domain) if args.waypoints == "diffusion" else None
    env = sim.make_vec(args.domain, num_envs=args.num_envs, view=args.view, reward=args.reward,  # type: ignore[arg-type]
                       waypoints=provider is not None, waypoint_provider=provider, action_mode="vector",
                       autoreset_mode="SameStep")
    obs_dim = env.single_observation_space.shape[0]
    spec = FeatureSpec.for_domain(sim.get_domain(args.domain), waypoints=provider is not None,
                                  prior_gain=args.prior_gain)
    assert spec.obs_dim == obs_dim
    agent = Agent.build(args, spec)
    update = UPDATES[args.algo]
    weights = out / f"{name}.safetensors"
    progress = restore(agent, args, weights)
    step, episodes = progress.step, progress.episodes

    buffer = Replay(args.buffer_size, obs_dim)
    obs, _ = env.reset(seed=args.seed * 1_000_003 + step)
    log_path = out / f"{name}_log.csv"
    log_file = log_path.open("a", newline="")
    writer = csv.writer(log_file)
    if step == 0:
        writer.writerow(["env_steps", "episodes", "return_mean", "success", "detections", "q_loss", "actor_loss",
                         "alpha", "seconds"])
    t0 = time.perf_counter() - progress.seconds_before
    recent: list[tuple[float, float, float]] = []  # (return, success, detections) of episodes since the last row
    q_loss = actor_loss = float("nan")
    bar = tqdm(total=args.total_steps, initial=step, desc=name, unit="step")
    returns = np.zeros(args.num_envs)
    started = time.perf_counter()
    budget_s = args.max_minutes * 60.0 if args.max_minutes > 0 else float("inf")
    stopped = False  # at the deadline
    while step < args.total_steps and not stopped:
        # how far along the run is: by its steps, or by its clock when that comes first
        done_share = max(step / args.total_steps, (time.perf_counter() - started) / budget_s)
        env.distance_coef = max(args.cd_end, args.cd_start - (args.cd_start - args.cd_end) * done_share)
        act = explore(agent, obs, step, args, rng)
        reweigh = args.detection_penalty != 1.0
        before = env.engine.state.detections.copy() if reweigh else None
        next_obs, rew, term, trunc, info = env.step(act)
        done = term | trunc
        if before is not None:
            rew = detection_reweighted(env, rew, done, info, before, args.detection_penalty)
        real_next_obs = next_obs.copy()  # the stored transition ends where the episode did, not at the reset
        if done.any():
            real_next_obs[done] = np.stack(info["final_obs"][done])  # SAME_STEP: the ended sub-envs' last obs
            metrics = info["final_info"]["metrics"]
            for i in np.flatnonzero(done):
                recent.append((returns[i] + rew[i], metrics["success"][i], metrics["detections"][i]))
            episodes += int(done.sum())
        returns = np.where(done, 0.0, returns + rew)
        buffer.add(obs, act, rew.astype(np.float32), real_next_obs, done.astype(np.float32))
        obs = next_obs
        step += args.num_envs
        bar.update(args.num_envs)

        if len(buffer) >= max(args.batch_size, args.learning_starts):  # also refills the buffer after --resume
            for _ in range(args.updates_per_step):
                q_loss, actor_loss = update(agent, buffer.sample(args.batch_size, rng), args)

        stopped = time.perf_counter() - started >= budget_s
        if len(recent) >= 4 * args.num_envs or step >= args.total_steps or stopped:
            ret, succ, det = ((float(np.mean(x)) for x in zip(*recent, strict=True)) if recent
                              else (float("nan"),) * 3)  # no episode finished yet
            writer.writerow([step, episodes, ret, succ, det, q_loss, actor_loss, float(agent.log_alpha.detach().exp()),
                             round(time.perf_counter() - t0, 1)])
            log_file.flush()
            bar.set_postfix(ret=f"{ret:.1f}", succ=f"{succ:.2f}", det=f"{det:.0f}")
            recent = []
        if step % args.checkpoint_every < args.num_envs or step >= args.total_steps or stopped:
            _save(weights, agent, args, name, step, episodes, t0, argv, progress, stopped)
    bar.close()
    log_file.close()
    _plot(log_path, out / f"{name}_curve.png")
    return 0


def _save(weights: Path, agent: Agent, args: Args, name: str, step: int, episodes: int, t0: float,
          argv: list[str] | None, progress: Progress, stopped: bool = False) -> None:
    # the bundle's names (actor., critic., critic_t., log_alpha) are the checkpoint format ``load_actor`` reads
    bundle = nn.Module()
    bundle.actor, bundle.critic, bundle.critic_t = agent.actor, agent.critic, agent.critic_target
    bundle.register_buffer("log_alpha", agent.log_alpha.detach().clone())
    actor = agent.actor
    save_checkpoint(weights, bundle, {
        "kind": args.algo, "domain": get_domain(args.domain).name, "view": args.view, "name": name,
        "obs_dim": actor.spec.obs_dim, "features": actor.spec.to_dict(), "hidden": args.hidden,
        "train_args": dataclasses.asdict(args),
        "command": "python -m models.train_sac " + " ".join(sys.argv[1:] if argv is None else argv),
        "training_seconds": round(time.perf_counter() - t0, 1), "torch": torch.__version__, "history": progress.history,
        "init_from": progress.init_from,
        "metrics": {"env_steps": step, "episodes": episodes,  # this run's; with a fine-tune's start, in all:
                    "total_env_steps": step + (progress.init_from["env_steps"] if progress.init_from else 0),
                    "stopped_at_deadline": stopped},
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
