"""A world uploaded through the API, fitted in a job, and planned on: the held-out world's end-to-end trial.

    python benchmarks/api_fit.py [--world benchmarks/heldout_worlds/alpine_pass.toml] [--budget-minutes 30]
                                 [--plans 60] [--samples 30]

Starts the service (``deploy.local.ServiceProcess``, no built-in world), uploads the world with the typed client
(``upload_world``), starts its fit (``fit``) and follows it to the end (stage, progress, ETA, printed as it goes),
then asks for ``--plans`` plans from starts drawn on the world's spawn cells to all its hideout candidates, with
every candidate returned. Every path the service marks valid is checked here, independently of the service's own
geometry: 200 points per segment on the world's obstacle raster, each more than the planners' 20-cell clearance
from any obstacle cell (a distance transform) and inside the map. Writes ``benchmarks/results/api_fit/`` (the fit's
record and report, the plans' counts, ``table.md``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from clients import PlannerClient
from deploy.local import ServiceProcess
from sim.domains.world_file import load_world_file
from sim.machine import cpu_model
from sim.world import PLANNER_CLEARANCE, build_world

OUT = Path(__file__).resolve().parent / "results" / "api_fit"


def violations(path: np.ndarray, land_distance: np.ndarray | None, width: int, height: int) -> int:
    """Points of the path (200 per segment) off the map or within the clearance of an obstacle."""
    dense = np.concatenate([np.linspace(p, q, 200) for p, q in itertools.pairwise(path)])
    off = (dense[:, 0] < 0) | (dense[:, 1] < 0) | (dense[:, 0] > width - 1) | (dense[:, 1] > height - 1)
    if land_distance is None:
        return int(off.sum())
    inside = np.clip(np.rint(dense).astype(int), 0, [width - 1, height - 1])
    near = land_distance[inside[:, 0], inside[:, 1]] <= PLANNER_CLEARANCE - 1.0  # a cell's worth of rounding
    return int((off | near).sum())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world", type=Path, default=Path(__file__).parent / "heldout_worlds" / "alpine_pass.toml")
    p.add_argument("--budget-minutes", type=float, default=30.0)
    p.add_argument("--plans", type=int, default=60)
    p.add_argument("--samples", type=int, default=30)
    a = p.parse_args()
    cfg = load_world_file(a.world)
    world = build_world(cfg)
    data = Path(tempfile.mkdtemp(prefix="api-fit-"))
    server = ServiceProcess(data, DRP_DOMAINS="[]", DRP_BUNDLES_DIR=str(data / "none"))
    t0 = time.perf_counter()
    try:
        server.wait_ready()
        with PlannerClient(server.url, timeout=120) as client:
            uploaded = client.upload_world(a.world)
            print(f"uploaded {uploaded.name} {uploaded.version[:12]}", flush=True)
            fit = client.fit(uploaded.name, budget_minutes=a.budget_minutes)
            last = ""
            while fit.status == "running":
                time.sleep(20)
                fit = client.fit_status(fit.fit_id)
                pr = fit.progress
                line = (f"{time.perf_counter() - t0:6.0f} s  {pr.stage}  {pr.done}/{pr.total} {pr.unit or ''}  "
                        f"eta {pr.eta_s}  done {','.join(pr.stages_done)}")
                if line != last:
                    print(line, flush=True)
                    last = line
            fitted_s = time.perf_counter() - t0
            assert fit.status == "done", (fit.error, fit.progress.log_tail)
            rng = np.random.default_rng(0)
            hideouts = [list(h) for h in cfg.hideouts_known + cfg.hideouts_unknown]
            counted = {"plans": 0, "paths": 0, "valid": 0, "violations": 0, "paths_with_violations": 0}
            for _ in range(a.plans):
                start = world.spawn_cells[rng.integers(len(world.spawn_cells))].tolist() if len(world.spawn_cells) \
                    else [float(rng.integers(cfg.spawn_box[0], cfg.spawn_box[1] + 1)),
                          float(rng.integers(cfg.spawn_box[2], cfg.spawn_box[3] + 1))]
                r = client._request("POST", "/v1/plan", json={
                    "domain": cfg.name, "start": start, "hideouts": hideouts, "num_samples": a.samples,
                    "seed": int(rng.integers(2**31)), "return_candidates": True}).json()
                counted["plans"] += 1
                for cand in r["candidates"]:
                    counted["paths"] += 1
                    if not cand["valid"]:
                        continue
                    counted["valid"] += 1
                    bad = violations(np.asarray(cand["waypoints"]), world.land_distance, cfg.width, cfg.height)
                    counted["violations"] += bad
                    counted["paths_with_violations"] += bad > 0
            record = json.loads((data / "fits" / fit.fit_id / "bundle" / "fit.json").read_text())
    finally:
        server.stop()
    OUT.mkdir(parents=True, exist_ok=True)
    bundle = data / "fits" / fit.fit_id / "bundle"
    for name in ("fit.json", "report.md", "evaluation.md"):
        if (bundle / name).exists():
            shutil.copyfile(bundle / name, OUT / name)
    if (bundle / "report").is_dir():
        shutil.copytree(bundle / "report", OUT / "report", dirs_exist_ok=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    if subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                      text=True).stdout.strip():
        commit += " with uncommitted changes"
    summary = {"world": str(a.world), "name": cfg.name, "world_version": uploaded.version, "fit_id": fit.fit_id,
               "bundle_version": fit.bundle_version, "budget_minutes": a.budget_minutes,
               "fit_wall_seconds": round(fitted_s, 1),
               "stage_seconds": {k: v.get("seconds") for k, v in record["stages"].items()},
               "cpu": cpu_model(), "commit": commit, **counted}
    (OUT / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    lines = [f"# {cfg.name} uploaded through the API, fitted in a job, planned on", "",
             f"CPU: {cpu_model()}; commit {commit}; `python benchmarks/api_fit.py --budget-minutes "
             f"{a.budget_minutes:g} --plans {a.plans} --samples {a.samples}`.", "",
             f"Fit: {fitted_s / 60:.1f} min from upload to done (budget {a.budget_minutes:g} min), bundle "
             f"{fit.bundle_version[:12]}; stage seconds: "
             + ", ".join(f"{k} {v}" for k, v in summary["stage_seconds"].items()) + ".", "",
             "| plans | paths returned | marked valid | valid paths with a violation | violating points |",
             "|---|---|---|---|---|",
             f"| {counted['plans']} | {counted['paths']} | {counted['valid']} | {counted['paths_with_violations']} | "
             f"{counted['violations']} |", "",
             "A violation: one of 200 points per segment off the map or within the planners' 20-cell clearance "
             "of an obstacle (checked on the world's own raster, not by the service)."]
    (OUT / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
