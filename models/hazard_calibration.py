"""How well a costmap predicts the game: each held-out path played many times, its mean detections against the
prediction.

    python -m models.hazard_calibration --domain prisoner_escape [--paths 210] [--rollouts 20] [--first-seed 9000001]

One episode's detections are mostly luck (once seen, the pursuers converge), so a path is judged by the mean over
``--rollouts`` episodes that follow it: the same start, hideouts and waypoints, with fresh pursuers and fresh luck
in each (``BatchedEngine.reset(starts=, hideouts=)``), the SAC low level following. The paths are what the service
answers with, in turn: one diffusion path to a random hideout, the cheapest of 30 diffusion paths on the hazard
(Diffusion-RL-Map's choice), and the classical route on the hazard.

The hazard's prediction is used as it is (``Hazard.expected_detections``: nothing is fitted here); the paper's
costmap, whose cost has no unit, gets its best line ``a + b · cost`` fitted on these very paths, which flatters it.
Reported: R² of each, the slope of observed on predicted, per path kind, a reliability plot (paths in deciles of
the prediction, observed mean against predicted), and the band of observed / predicted that the service quotes as
the interval of ``expected_detections``. Writes ``<domain>_hazard_calibration.json`` beside the hazard (with the
hazard's sha256) and the plot beside it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sim.domains import domain_arg, get_domain

from .checkpoint import checkpoint_dir
from .costmap import load_costmap
from .costmap_calibration import r_squared
from .hazard import KINDS, held_out_paths, load_hazard, play
from .path_scoring import path_costs
from .provenance import provenance

CHECK_SEEDS = 9_000_001
REPLICA_SEEDS = 30_000_001  # rollout r of path k plays seed REPLICA_SEEDS + k * rollouts + r


def calibration_path(domain: str) -> Path:
    return checkpoint_dir(domain) / f"{get_domain(domain).name}_hazard_calibration.json"


def agreement(observed: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    """R² of the prediction as it stands, and the line of observed on predicted."""
    slope, intercept = np.polyfit(predicted, observed, 1) if np.ptp(predicted) > 0 else (0.0, float(observed.mean()))
    return {"r2": r_squared(observed, predicted), "slope": float(slope), "intercept": float(intercept),
            "mean_observed": float(observed.mean()), "mean_predicted": float(predicted.mean()), "paths": len(observed)}


def deciles(observed: np.ndarray, predicted: np.ndarray, se: np.ndarray) -> list[dict[str, float]]:
    order = np.argsort(predicted, kind="stable")
    return [{"predicted": float(predicted[g].mean()), "observed": float(observed[g].mean()),
             "se": float(np.sqrt((se[g] ** 2).sum()) / len(g)), "paths": len(g)}
            for g in np.array_split(order, 10) if len(g)]


def draw(report: dict[str, Any], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 5))
    rows = report["hazard"]["deciles"]
    pred = [r["predicted"] for r in rows]
    obs = [r["observed"] for r in rows]
    top = max(max(pred), max(obs)) * 1.08
    ax.plot([0, top], [0, top], color="grey", lw=1, ls="--", label="perfect")
    ax.errorbar(pred, obs, yerr=[2 * r["se"] for r in rows], fmt="o", color="tab:red",
                label=f"hazard (R² {report['hazard']['all']['r2']:.2f}, slope {report['hazard']['all']['slope']:.2f})")
    ax.set_xlabel("predicted detections (decile mean)")
    ax.set_ylabel(f"observed detections (mean of {report['rollouts']} rollouts per path, ±2 SE)")
    ax.set_title(f"{report['domain']}: {report['paths']} held-out paths", fontsize=10)
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def calibrate(domain: str, view: str, paths: int, rollouts: int, first_seed: int) -> dict[str, Any]:
    hazard, manifest = load_hazard(domain)
    seeds = list(range(first_seed, first_seed + paths))
    starts, hideouts, waypoints, kinds = held_out_paths(domain, hazard, seeds)
    detections = play(domain, view, starts, hideouts, waypoints, rollouts, REPLICA_SEEDS)
    observed = detections.mean(axis=1)
    se = detections.std(axis=1, ddof=1) / np.sqrt(rollouts)
    predicted, _ = hazard.expected_detections(waypoints)
    grid, resolution, paper = load_costmap(domain)
    paper_cost, _ = path_costs(waypoints, grid, resolution)
    b, a = np.polyfit(paper_cost, observed, 1)
    kind = np.asarray(kinds)
    ratio = observed / np.maximum(predicted, 1.0)
    return {
        "kind": "hazard_calibration", "domain": get_domain(domain).name, "view": view,
        "hazard_sha256": manifest["sha256"], "costmap_sha256": paper["sha256"],
        "seeds": [seeds[0], seeds[-1]], "paths": paths, "rollouts": rollouts,
        "replica_seeds": [REPLICA_SEEDS, REPLICA_SEEDS + paths * rollouts - 1],
        "hazard": {"all": agreement(observed, predicted),
                   "by_kind": {k: agreement(observed[kind == k], predicted[kind == k]) for k in KINDS},
                   "deciles": deciles(observed, predicted, se),
                   # the band the service quotes around expected_detections: 5 % and 95 % of observed / predicted
                   "interval": {"low": float(np.quantile(ratio, 0.05)), "high": float(np.quantile(ratio, 0.95)),
                                "of": "observed / max(predicted, 1)"}},
        "paper_costmap": {"fitted_line": {"intercept": float(a), "slope": float(b)},
                          "all": agreement(observed, a + b * paper_cost)},
        "single_episode_r2": r_squared(detections[:, 0], predicted),
        "mean_rollout_se": float(se.mean()),
        # the best R² any prediction could reach against means this noisy: the share of the paths' spread that is
        # not the rollouts' own luck
        "noise_ceiling_r2": float(1.0 - (se ** 2).mean() / max(observed.var(), 1e-12)),
        "per_path": [{"seed": s, "kind": k, "predicted": float(p), "observed": float(o), "se": float(e)}
                     for s, k, p, o, e in zip(seeds, kinds, predicted, observed, se, strict=True)],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m models.hazard_calibration", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="prisoner_escape", type=domain_arg)
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--paths", type=int, default=210, help="held-out paths (a multiple of 3: one kind in turn)")
    p.add_argument("--rollouts", type=int, default=200, help="episodes per path (at least 20)")
    p.add_argument("--first-seed", type=int, default=CHECK_SEEDS, help="the paths' conditions: seeds from here")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=None, help="folder (default: beside the hazard)")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    report = calibrate(a.domain, a.view, a.paths, a.rollouts, a.first_seed)
    report.update(command="python -m models.hazard_calibration " + " ".join(sys.argv[1:] if argv is None else argv),
                  seconds=round(time.perf_counter() - t0, 1), provenance=provenance(a.domain))
    target = a.out / calibration_path(a.domain).name if a.out else calibration_path(a.domain)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(report, indent=1) + "\n")
    draw(report, target.with_suffix(".png"))
    h = report["hazard"]
    print(f"{report['domain']}: hazard R² {h['all']['r2']:.3f} slope {h['all']['slope']:.3f} (by kind: "
          + ", ".join(f"{k} {v['r2']:.2f}/{v['slope']:.2f}" for k, v in h["by_kind"].items())
          + f"); noise ceiling {report['noise_ceiling_r2']:.2f}; "
          f"paper costmap (fitted line) R² {report['paper_costmap']['all']['r2']:.3f}; one episode R² "
          f"{report['single_episode_r2']:.3f}; {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
