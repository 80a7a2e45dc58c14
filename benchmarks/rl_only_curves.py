"""Learning curves of the RL-only baselines against the low level's env-step budget (issue 13 item 4).

    python benchmarks/rl_only_curves.py [--runs out/narco_rl_fair] [--domain prisoner_escape]

Reads the training logs (``<domain>_{sac,ddpg}_rl_{global,local}_log.csv``) from ``--runs`` (default, and where a
log is missing there: the shipped ones in models/checkpoints; a run still training writes its own folder), and the
low level's manifests for its budget, and writes ``benchmarks/results/rl_only_curves/<domain>.png`` (success and
detections per training episode against env-steps, the low level's budget marked) and ``<domain>.md`` (each run's
env-steps so far, as a share of that budget, and, for the shipped checkpoints, how many distinct actions the
deterministic actor takes on the observations of 64 fresh episodes: 1 means it has collapsed onto one action).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "models" / "checkpoints"


def budget(domain: str, view: str) -> int:
    m = json.loads((SHIPPED / f"{domain}_sac_{view}.json").read_text())["metrics"]
    return int(m.get("total_env_steps", m["env_steps"]))


def distinct_actions(domain: str, view: str, algo: str, episodes: int = 64) -> int:
    """Distinct deterministic actions (to 3 decimals) of a shipped RL-only actor on ``episodes`` fresh resets."""
    import numpy as np

    from models.trained_actor import load_actor
    from sim.domains import get_domain
    from sim.engine import BatchedEngine

    engine = BatchedEngine(get_domain(domain), episodes, view=view)  # type: ignore[arg-type]
    engine.reset(seeds=np.arange(1_000_001, 1_000_001 + episodes))
    actions = load_actor(domain, view, f"{algo}_only").act_vectors(engine.state.obs.copy())
    return len(np.unique(actions.round(3), axis=0))


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=Path, default=SHIPPED)
    p.add_argument("--domain", default="prisoner_escape")
    a = p.parse_args(argv)
    out = ROOT / "benchmarks" / "results" / "rl_only_curves"
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex="col")
    rows = [f"RL-only baselines on {a.domain}: env-steps trained so far against the low level's budget "
            f"(logs from `{a.runs.relative_to(ROOT) if a.runs.is_relative_to(ROOT) else a.runs}`)", "",
            "| run | env-steps (checkpoint) | low level's budget | share | last success | last detections | "
            "distinct actions, 64 resets |", "|---|---|---|---|---|---|---|"]
    for col, view in enumerate(("global", "local")):
        limit = budget(a.domain, view)
        for algo in ("sac", "ddpg"):
            name = f"{a.domain}_{algo}_rl_{view}"
            log = a.runs / f"{name}_log.csv"
            log = log if log.exists() else SHIPPED / f"{name}_log.csv"
            data = list(csv.DictReader(log.open()))
            x = [int(r["env_steps"]) / 1e6 for r in data]
            for row, key in enumerate(("success", "detections")):
                axes[row, col].plot(x, [float(r[key]) for r in data], label=algo.upper())
            last = data[-1]
            # the checkpoint a resume starts from (the log runs on to the moment the run was stopped)
            steps = int(json.loads(log.parent.joinpath(f"{name}.json").read_text())["metrics"]["env_steps"])
            distinct = distinct_actions(a.domain, view, algo) if log.parent == SHIPPED else "—"
            rows.append(f"| {name} | {steps:,} | {limit:,} | {steps / limit:.0%} | "
                        f"{float(last['success']):.2f} | {float(last['detections']):.1f} | {distinct} |")
        for row, key in enumerate(("success", "detections per episode")):
            ax = axes[row, col]
            ax.axvline(limit / 1e6, color="k", ls="--", lw=1)
            ax.set_xlim(0, limit / 1e6 * 1.05)
            ax.set_title(f"{view} view: {key}")
            ax.grid(alpha=0.3)
            ax.legend()
        axes[1, col].set_xlabel("env-steps (millions); dashed: the low level's budget")
    fig.suptitle(f"{a.domain}: RL-only baselines (reward 'rl', no waypoints) while they train")
    fig.tight_layout()
    fig.savefig(out / f"{a.domain}.png", dpi=100)
    (out / f"{a.domain}.md").write_text("\n".join(rows) + "\n")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
