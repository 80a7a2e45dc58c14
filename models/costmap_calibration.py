"""Calibrate a learned costmap: what a path's cost means in detected steps under the low level.

    python -m models.costmap_calibration --domain prisoner_escape [--view global] [--fit 600] [--check 300]

Rolls out Diffusion-RL (one diffusion path to a random hideout, followed by the shipped SAC low level) on fit
seeds 0.. and check seeds 9,000,001.., scores each episode's path on the domain's learned costmap exactly as plans
are scored (``models.path_scoring.path_costs``), and fits ``detections = a + b · cost`` by least squares on the fit
seeds. R² is reported on both sets; the check seeds are used for nothing else. Writes
``<domain>_costmap_calibration.json`` beside the costmap (with the costmap's sha256, so a rebuilt costmap is not
read with an old calibration).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim.domains import domain_arg, get_domain
from sim.runner import prepare

from .checkpoint import checkpoint_dir
from .costmap import load_costmap
from .path_scoring import path_costs
from .provenance import provenance

CHECK_SEEDS = 9_000_001


def calibration_path(domain: str) -> Path:
    return checkpoint_dir(domain) / f"{get_domain(domain).name}_costmap_calibration.json"


def rollouts(domain: str, view: str, seeds: list[int], batch: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """(path cost on the learned costmap, detections) per episode of Diffusion-RL."""
    grid, resolution, _ = load_costmap(domain)
    costs, detections = [], []
    for k in tqdm(range(0, len(seeds), batch), desc=f"calibration rollouts {get_domain(domain).name}", unit="batch"):
        chunk = seeds[k:k + batch]
        engine, policy = prepare(domain, view, "diffusion_rl", chunk, plugins=[f"{__package__}.learned_methods"])
        costs.append(path_costs(engine.state.waypoints.copy(), grid, resolution)[0])
        while not engine.state.done.all():
            engine.step_live(policy.act(engine.obs))
        detections.append([engine.metrics(i)["detections"] for i in range(len(chunk))])
    return np.concatenate(costs), np.concatenate(detections).astype(np.float64)


def r_squared(y: np.ndarray, predicted: np.ndarray) -> float:
    return float(1.0 - ((y - predicted) ** 2).sum() / max(((y - y.mean()) ** 2).sum(), 1e-12))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m models.costmap_calibration", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="prisoner_escape", type=domain_arg)
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--fit", type=int, default=600, help="episodes to fit on (seeds 0..)")
    p.add_argument("--check", type=int, default=300, help=f"episodes to check on (seeds {CHECK_SEEDS:,}..)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for the calibration file (default: beside the costmap it calibrates)")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    fit_cost, fit_det = rollouts(a.domain, a.view, list(range(a.fit)))
    chk_cost, chk_det = rollouts(a.domain, a.view, list(range(CHECK_SEEDS, CHECK_SEEDS + a.check)))
    b, intercept = np.polyfit(fit_cost, fit_det, 1)
    _, _, manifest = load_costmap(a.domain)
    out = {
        "kind": "costmap_calibration", "domain": get_domain(a.domain).name, "view": a.view,
        "costmap_sha256": manifest["sha256"],
        "model": "expected_detections = intercept + slope * cost", "intercept": float(intercept), "slope": float(b),
        "fit": {"seeds": [0, a.fit - 1], "r2": r_squared(fit_det, intercept + b * fit_cost),
                "mean_detections": float(fit_det.mean())},
        "check": {"seeds": [CHECK_SEEDS, CHECK_SEEDS + a.check - 1], "r2": r_squared(chk_det, intercept + b * chk_cost),
                  "mean_detections": float(chk_det.mean()),
                  "mean_predicted": float((intercept + b * chk_cost).mean())},
        "policy": "diffusion_rl (shipped SAC low level, sampled actions)",
        "command": "python -m models.costmap_calibration " + " ".join(sys.argv[1:] if argv is None else argv),
        "seconds": round(time.perf_counter() - t0, 1), "provenance": provenance(a.domain),
    }
    target = a.out / calibration_path(a.domain).name if a.out else calibration_path(a.domain)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
