"""Does the game agree with the objective? The hazard methods against Diffusion-RL-Map, paired per episode.

    python benchmarks/hazard_game.py [--episodes 100] [--worlds prisoner_escape,narco_interdiction,bundles/harbour]
    python benchmarks/hazard_game.py --table-only     # the table again from the runs on disk

For every world, view (global, local) and seed set (the paper's 1,000,001+, and 8,000,001+ on which no choice was
ever made), one ``python -m sim.bench`` run plays the same episodes with:

- ``diffusion_rl_map``: the paper's Diffusion-RL-Map (30 diffusion paths, Algorithm 3's costmap picks);
- ``diffusion_rl_hazard``: the same 30 paths, the hazard's objective picks (``models.hazard``);
- ``classical_rl_hazard``: the classical planner's route on the hazard;
- ``auto_rl_hazard``: both pooled, the hazard's objective picks (the service's ``planner: auto``).

Each row gives a method's mean score and, paired on the same seeds, its difference from Diffusion-RL-Map with the
standard error of that difference. Writes ``benchmarks/results/hazard_game/<world>_<view>_<set>/`` (sim.bench's
files) and ``table.md`` / ``table.json`` beside them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

OUT = Path("benchmarks/results/hazard_game")
METHODS = ("diffusion_rl_map", "diffusion_rl_hazard", "classical_rl_hazard", "auto_rl_hazard")
BASE = "diffusion_rl_map"
SEED_SETS = {"paper": 1_000_001, "held_out": 8_000_001}
VIEWS = ("global", "local")


def folder(world: str, view: str, seeds: str) -> Path:
    return OUT / f"{Path(world).name.removesuffix('.toml')}_{view}_{seeds}"


def run(world: str, view: str, seeds: str, episodes: int, workers: int) -> None:
    cmd = [sys.executable, "-m", "sim.bench", "--domain", world, "--view", view, "--episodes", str(episodes),
           "--first-seed", str(SEED_SETS[seeds]), "--plugin", "models.learned_methods", "--workers", str(workers),
           "--methods", ",".join(METHODS), "--out", str(folder(world, view, seeds))]
    print(" ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, check=True)


def paired(run_dir: Path) -> dict[str, dict[str, float]]:
    data = json.loads((run_dir / "episodes.json").read_text())
    scores = {m: np.array([e["score"] for e in data["episodes"][m]]) for m in METHODS}
    detections = {m: np.array([e["detections"] for e in data["episodes"][m]]) for m in METHODS}
    n = len(scores[BASE])
    out = {}
    for m in METHODS:
        diff = scores[m] - scores[BASE]
        out[m] = {"score": float(scores[m].mean()), "score_se": float(scores[m].std(ddof=1) / np.sqrt(n)),
                  "detections": float(detections[m].mean()),
                  "vs_map": float(diff.mean()), "vs_map_se": float(diff.std(ddof=1) / np.sqrt(n)), "episodes": n}
    return out


def auto_share(world: str, first_seed: int, episodes: int) -> float:
    """The share of those episodes in which ``auto``'s pick is a diffusion sample (the episode's start and hideouts,
    its seed: what ``auto_rl_hazard`` plans at reset)."""
    from models import shipped_planner
    from models.hazard import load_hazard
    from models.planners import ClassicalProposer, DiffusionProposer, PlanQuery, choose
    from sim.domains import get_domain
    from sim.engine import BatchedEngine

    cfg = get_domain(world)
    planner = shipped_planner(cfg.model_domain)
    hazard, _ = load_hazard(world)
    proposers = [DiffusionProposer(planner), ClassicalProposer(planner.geometry, planner.num_waypoints,
                                                               hazard.route_surface(planner.geometry))]
    seeds = np.arange(first_seed, first_seed + episodes)
    engine = BatchedEngine(cfg, len(seeds))
    engine.reset(seeds=seeds)
    s = engine.state
    won = 0
    for i, seed in enumerate(seeds):
        query = PlanQuery(start=s.evader_pos[i].copy(), hideouts=s.hideouts[i].copy(),
                          num_samples=10 * s.hideouts.shape[1], seed=int(seed))
        won += choose([p.propose([query])[0] for p in proposers], hazard.objective).answered_by == "diffusion"
    return won / len(seeds)


def table(worlds: list[str]) -> str:
    rows, record = [], {}
    head = "| world | view | seeds | " + " | ".join(METHODS) + " | auto's pick a diffusion path |"
    rows += [head, "|" + "---|" * (4 + len(METHODS))]
    shares: dict[tuple[str, str], float] = {}
    for world in worlds:
        for view in VIEWS:
            for seeds in SEED_SETS:
                d = folder(world, view, seeds)
                if not (d / "episodes.json").exists():
                    continue
                got = paired(d)
                n = got[BASE]["episodes"]
                if (world, seeds) not in shares:  # the pick does not depend on the view
                    shares[(world, seeds)] = auto_share(world, SEED_SETS[seeds], n)
                got["auto_diffusion_share"] = shares[(world, seeds)]  # type: ignore[assignment]
                record[d.name] = got
                cells = [f"{got[BASE]['score']:.1f} ± {got[BASE]['score_se']:.1f}"] + [
                    f"{got[m]['score']:.1f} ({got[m]['vs_map']:+.1f} ± {got[m]['vs_map_se']:.1f})"
                    for m in METHODS[1:]] + [f"{shares[(world, seeds)]:.0%}"]
                rows.append(f"| {Path(world).name.removesuffix('.toml')} | {view} | {seeds} "
                            f"({SEED_SETS[seeds]:,}+) | " + " | ".join(cells) + " |")
    (OUT / "table.json").write_text(json.dumps(record, indent=1) + "\n")
    text = ("Score, mean ± SE over the episodes; for the hazard methods, in brackets, the paired difference from "
            "diffusion_rl_map ± its SE.\n\n" + "\n".join(rows) + "\n")
    (OUT / "table.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--worlds", default="prisoner_escape,narco_interdiction,bundles/harbour")
    p.add_argument("--views", default=",".join(VIEWS))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--table-only", action="store_true")
    a = p.parse_args(argv)
    worlds = a.worlds.split(",")
    OUT.mkdir(parents=True, exist_ok=True)
    if not a.table_only:
        for world in worlds:
            for view in a.views.split(","):
                for seeds in SEED_SETS:
                    run(world, view, seeds, a.episodes, a.workers)
    print(table(worlds))
    return 0


if __name__ == "__main__":
    sys.exit(main())
