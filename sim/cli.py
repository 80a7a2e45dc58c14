"""``python -m sim run``: play episodes with a built-in evader, print the metrics, write renders.
``python -m sim check WORLD``: read a world file, say what it was understood to mean, and draw it."""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .domains import domain_arg
from .domains.world_file import WorldFileError, WorldFileWarning
from .metrics import format_table, summarize
from .policies import policy_names
from .render import draw_state, draw_world, write_png, write_video
from .runner import prepare, run_episodes
from .world.checks import checked_world, describe_world


def play(domain: str, policy_name: str, seeds: list[int], view: str = "global",
         plugins: list[str] | None = None) -> list[dict[str, float]]:
    """Play one batch of episodes (one per seed) to the end; returns each episode's metrics."""
    return [{k: v for k, v in e.items() if k != "seed"}
            for e in run_episodes(domain, view, policy_name, seeds, plugins or [])]


def render_episode(domain: str, policy_name: str, seed: int, out: Path, view: str = "global",
                   fps: int = 20) -> dict[str, float]:
    """Replay one episode alone (same seed, so the same episode) and write its final PNG and a WebM video."""
    engine, policy = prepare(domain, view, policy_name, [seed])
    trail = [engine.state.evader_pos[0].copy()]
    frames = [draw_state(engine, 0, trail=np.asarray(trail))]
    while not engine.state.done[0]:
        engine.step(policy.act(engine.obs))
        trail.append(engine.state.evader_pos[0].copy())
        frames.append(draw_state(engine, 0, trail=np.asarray(trail)))
    stem = out / f"{engine.config.name}_{policy_name}_{seed}"
    write_png(stem.with_suffix(".png"), frames[-1])
    write_video(stem.with_suffix(".webm"), frames, fps=fps)
    return engine.metrics(0)


def check(path: str, picture: Path | None) -> int:
    """``python -m sim check``: 0 when the world is playable, 1 (with every problem by key and line) when not."""
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always", WorldFileWarning)
        try:
            cfg, world = checked_world(path)
        except WorldFileError as exc:
            print(exc, file=sys.stderr)
            return 1
    for w in said:
        print(f"warning: {w.message}", file=sys.stderr)
    print(describe_world(cfg, world))
    if picture is not None:
        write_png(picture, draw_world(world))
        print(f"picture: {picture}")
    return 0


def main(argv: list[str] | None = None) -> int:
    # plugins first: the methods they register are valid --policy choices
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--plugin", action="append", default=[])
    for plugin in pre.parse_known_args(argv)[0].plugin:
        importlib.import_module(plugin)
    parser = argparse.ArgumentParser(prog="python -m sim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="play episodes with a built-in evader policy")
    run.add_argument("--domain", default="prisoner_escape", type=domain_arg,
                     help="a shipped world (worlds/), a world file or a fitted bundle folder")
    run.add_argument("--policy", default="straight", choices=policy_names())
    run.add_argument("--view", default="global", choices=["global", "local"])
    run.add_argument("--episodes", type=int, default=5)
    run.add_argument("--first-seed", type=int, default=1_000_001)
    run.add_argument("--render", type=Path, default=None, help="folder for a PNG and a WebM video per episode")
    run.add_argument("--plugin", action="append", default=[], help="module that registers more methods "
                     "(models.learned_methods: the learned ones)")
    checking = sub.add_parser("check", help="read a world file, say what it means, draw it")
    checking.add_argument("world", help="a world file")
    checking.add_argument("--picture", type=Path, default=None, help="a PNG of the world to write")
    args = parser.parse_args(argv)
    if args.command == "check":
        return check(args.world, args.picture)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    episodes = play(args.domain, args.policy, seeds, args.view, args.plugin)
    print(f"{args.domain} ({args.view} view), policy {args.policy}, seeds {seeds[0]}..{seeds[-1]}\n")
    print("| seed | " + " | ".join(episodes[0]) + " |")
    print("|---" * (len(episodes[0]) + 1) + "|")
    for seed, m in zip(seeds, episodes, strict=True):
        print(f"| {seed} | " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in m.values()) + " |")
    print()
    print(format_table({args.policy: summarize(episodes)}))
    if args.render is not None:
        for seed, m in tqdm(list(zip(seeds, episodes, strict=True)), desc="rendering", unit="episode"):
            replay = render_episode(args.domain, args.policy, seed, args.render, args.view)
            if replay != m:  # the engine promises per-seed determinism; say so loudly if it ever breaks
                print(f"warning: replay of seed {seed} differs: {replay} vs {m}", file=sys.stderr)
        print(f"\nrenders written to {args.render}/")
    return 0
