"""``python -m sim.bench``: every method measured on the same episodes, with the paper's tables.

    python -m sim.bench --domain prisoner_escape --view global --methods a_star,rrt_star,vo --episodes 100

Episode e uses seed first_seed + e (1,000,001 onward, as the paper). Each method runs its episodes in batches
(one engine per batch); ``--workers`` spreads (method, batch) tasks over processes. Outputs in ``--out``:
``episodes.json`` (every episode's figures and seed, the command, the git commit), ``episodes.csv`` (the same
figures as a table), ``summary.json`` (per method:
mean and std of each metric), ``table.md`` (raw, then min-max normalised across the methods of the run) and
``boxplot.png``. Learned methods come from higher layers through ``--plugin MODULE`` (a module that calls
``sim.policies.register``); this module imports none of them itself.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ._cache import single_threaded_numba
from .domains import DomainConfig, domain_arg, get_domain
from .metrics import METRICS, SCORE_FORMULA, header, summarize
from .policies import policy_names
from .runner import Placement, record_trails, run_episodes

NORMALISED = ("score", "detections", "success")
LABELS = {"score": "score", "detections": "detection", "success": "goal-reaching"}


def _worker_init() -> None:
    single_threaded_numba()  # processes, not threads, share the cores


def run_benchmark(domain: str | DomainConfig, view: str, methods: Sequence[str], seeds: Sequence[int], workers: int = 1,
                  batch: int = 25, plugins: Sequence[str] = (), progress: bool = True,
                  placement: Placement | None = None) -> dict[str, list[dict[str, Any]]]:
    """Every method on every seed; per method the episodes in seed order. With ``placement`` every episode plays
    that one plan (``sim.runner.prepare``)."""
    tasks = [(m, list(seeds[k:k + batch])) for m in methods for k in range(0, len(seeds), batch)]
    results: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
    name = domain if isinstance(domain, str) else domain.name
    bar = tqdm(total=len(seeds) * len(methods), desc=f"{name}/{view}", unit="episode", disable=not progress)
    if workers <= 1:
        for m, chunk in tasks:
            results[m] += run_episodes(domain, view, m, chunk, plugins, placement)
            bar.update(len(chunk))
    else:
        ctx = get_context("spawn")  # numba's thread pool and OMPL do not survive fork
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init) as pool:
            futures = {pool.submit(run_episodes, domain, view, m, chunk, tuple(plugins), placement): (m, len(chunk))
                       for m, chunk in tasks}
            for fut in as_completed(futures):
                m, n = futures[fut]
                results[m] += fut.result()
                bar.update(n)
    bar.close()
    for m in methods:
        results[m].sort(key=lambda e: e["seed"])
    return results


def pooled_ranges(results: dict[str, list[dict[str, Any]]]) -> dict[str, tuple[float, float]]:
    """Min and max of each metric over all episodes of all methods (results.md §1). Success is already a rate:
    its range is always [0, 1], so a run where every episode succeeds reads 1.0, not 0/0."""
    out = {}
    for metric in METRICS:
        values = [e[metric] for eps in results.values() for e in eps]
        out[metric] = (0.0, 1.0) if metric == "success" else (float(min(values)), float(max(values)))
    return out


def normalise(results: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, tuple[float, float]]]:
    """Per method: mean and population std of the min-max normalised per-episode values."""
    ranges = pooled_ranges(results)
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for m, eps in results.items():
        out[m] = {}
        for metric in METRICS:
            lo, hi = ranges[metric]
            v = np.array([e[metric] for e in eps], dtype=np.float64)
            n = (v - lo) / (hi - lo) if hi > lo else np.zeros_like(v)
            out[m][metric] = (float(n.mean()), float(n.std(ddof=0)))
    return out


def markdown(results: dict[str, list[dict[str, Any]]], title: str) -> str:
    raw = {m: summarize(eps) for m, eps in results.items()}
    norm = normalise(results)
    ranges = pooled_ranges(results)
    lines = [f"### {title}", "", f"Raw (mean ± population std; ↑ higher is better, ↓ lower; {SCORE_FORMULA}):", "",
             header(METRICS), "|---" * (len(METRICS) + 1) + "|"]
    for m, s in raw.items():
        lines.append(f"| {m} | " + " | ".join(f"{s[k][0]:.2f} ± {s[k][1]:.2f}" for k in METRICS) + " |")
    lines += ["", "Normalised across the methods of this run (pooled ranges: "
              + ", ".join(f"{k} [{lo:g}, {hi:g}]" for k, (lo, hi) in ranges.items()) + "):", "",
              header(NORMALISED, LABELS), "|---" * (len(NORMALISED) + 1) + "|"]
    for m, s in norm.items():
        lines.append(f"| {m} | " + " | ".join(f"{s[k][0]:.3f} ± {s[k][1]:.3f}" for k in NORMALISED) + " |")
    return "\n".join(lines) + "\n"


def boxplot(results: dict[str, list[dict[str, Any]]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(1, 2, figsize=(max(6.0, 1.3 * len(names) * 2), 4.0))
    for ax, metric in zip(axes, ("score", "detections"), strict=True):
        ax.boxplot([[e[metric] for e in results[m]] for m in names], tick_labels=names)
        ax.set_title(metric)
        ax.tick_params(axis="x", rotation=30)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default="prisoner_escape", type=domain_arg,
                        help="a shipped world (worlds/), a world file or a fitted bundle folder")
    parser.add_argument("--view", default="global", choices=["global", "local"])
    parser.add_argument("--methods", default="a_star,rrt_star,vo")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--first-seed", type=int, default=1_000_001)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--batch", type=int, default=25, help="episodes per engine (and per worker task)")
    parser.add_argument("--out", type=Path, default=None, help="folder for JSON, markdown and the box plot")
    parser.add_argument("--map-seed", type=int, default=None, help="synthesize the map from this seed instead")
    parser.add_argument("--plugin", action="append", default=[], help="module that registers more methods")
    parser.add_argument("--trails", type=int, default=0, metavar="N", help="also write trails.json under --out: "
                        "the first N episodes of each method step by step, for the console's replay")
    parser.add_argument("--plan", type=Path, default=None, help="play this one plan in every episode: a stored "
                        "plan's JSON as GET /v1/plans/{id} answers it (its start, hideouts and best path); the "
                        "methods that follow waypoints follow its path")
    parser.add_argument("--server", default=None, help="play the served methods through this API (loads the "
                        "client's plugin 'clients.served_methods' by name)")
    args = parser.parse_args(argv)
    if args.server:
        os.environ["DRP_BENCH_SERVER"] = args.server  # read by the plugin in this process and in the workers
        args.plugin.append("clients.served_methods")
    for plugin in args.plugin:
        importlib.import_module(plugin)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if args.server:  # the served form of every method that has one (the client's plugin registers served_<m>)
        methods = [f"served_{m}" if f"served_{m}" in policy_names() else m for m in methods]
    unknown = [m for m in methods if m not in policy_names()]
    if unknown:
        parser.error(f"unknown methods {unknown}; known: {policy_names()}")
    if args.episodes < 1 or args.batch < 1 or args.workers < 1:
        parser.error("--episodes, --batch and --workers must be >= 1")
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    domain: str | DomainConfig = args.domain
    if args.map_seed is not None:
        cfg = get_domain(args.domain)
        domain = cfg.with_options(terrain=replace(cfg.terrain, map_seed=args.map_seed))
    t0 = time.perf_counter()
    placement = Placement.read(args.plan) if args.plan is not None else None
    results = run_benchmark(domain, args.view, methods, seeds, args.workers, args.batch, args.plugin,
                            placement=placement)
    elapsed = time.perf_counter() - t0
    title = f"{args.domain}, {args.view} view, {args.episodes} episodes from seed {args.first_seed}"
    if args.map_seed is not None:
        title += f", map_seed {args.map_seed}"
    if args.plan is not None:
        title += f", every episode on the plan {args.plan.name}"
    table = markdown(results, title)
    print(table)
    print(f"({elapsed:.1f} s with {args.workers} worker(s))")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        command = "python -m sim.bench " + " ".join(sys.argv[1:] if argv is None else argv)
        meta = {"command": command, "git_commit": git_commit(), "domain": args.domain, "map_seed": args.map_seed,
                "view": args.view,
                "seeds": seeds, "methods": methods, "elapsed_s": elapsed}
        (args.out / "episodes.json").write_text(json.dumps({**meta, "episodes": results}, indent=1))
        summary = {m: {k: {"mean": v[0], "std": v[1]} for k, v in summarize(eps).items()}
                   for m, eps in results.items()}
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
        (args.out / "table.md").write_text(table)
        rows = ["method,seed," + ",".join(METRICS)]
        rows += [f"{m},{e['seed']}," + ",".join(str(e[k]) for k in METRICS) for m, eps in results.items() for e in eps]
        (args.out / "episodes.csv").write_text("\n".join(rows) + "\n")
        boxplot(results, args.out / "boxplot.png", title)
        if args.trails:  # played again alone, same seeds, so the same episodes
            trails = {m: record_trails(domain, args.view, m, seeds[:args.trails], args.plugin, placement)
                      for m in methods}
            (args.out / "trails.json").write_text(json.dumps({**meta, "episodes": trails}))
        print(f"written to {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
