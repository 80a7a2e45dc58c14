"""Is the denoiser as good in bf16 as in fp32? The three checks a precision must pass before it may be the default.

    python benchmarks/precision_check.py [--conditions 1000] [--precision bf16] [--skip-table1]

1. **Validity**: 50 paths over the 3 hideouts per held-out condition, by an independent check (the exact distance
   from every segment to the mountain's centre > 140 cells, and every waypoint on the map), on the first round (no
   resampling) and as returned (resampling on).
2. **Coverage**: 50 paths to the held-out RRT* path's own target; covered when one of them comes within 100 cells
   of it (pointwise mean); the standard error is the binomial one.
3. **Table I's Diffusion-RL-Map**, both views, on both seed sets (the paper's 1,000,001+, 100 episodes, and the
   held-out 8,000,001+, 300): ``python -m sim.bench --methods diffusion_rl_map`` with ``DRP_PLANNER_PRECISION`` set,
   beside the fp32 rows of ``make table1`` (``benchmarks/results/table1_<view>[_heldout]``, the same seeds); the
   gap in units of the fp32 mean's standard error.

Held-out conditions are the diffusion dataset's validation seeds (10,000 onward, never trained on); their RRT*
paths are planned here with the dataset's own ``make_shard`` (cached under ``out/precision``). Both precisions run
the same conditions and noise seeds. Prisoner Escape (the domain with a disc obstacle to check exactly). Writes
``benchmarks/results/precision/table.md`` and ``runs.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from plan_quality import exact_valid, pointwise  # noqa: E402

import models  # noqa: E402  (run as a script from the repository)
from models.dataset import make_shard  # noqa: E402
from models.diffusion.planner import PRECISION_ENV  # noqa: E402
from sim.domains import get_domain  # noqa: E402

DOMAIN = "prisoner_escape"
FIRST_HELD_OUT = 10_000  # models.dataset: the validation seeds follow the 10,000 training seeds
SEED_SETS = (("paper's seeds 1,000,001+", 1_000_001, 100, ""), ("held-out seeds 8,000,001+", 8_000_001, 300,
                                                                  "_heldout"))
OUT = ROOT / "benchmarks" / "results" / "precision"


def held_out(n: int) -> dict[str, np.ndarray]:
    cache = ROOT / "out" / "precision" / f"{DOMAIN}_{FIRST_HELD_OUT}_{n}.npz"
    if not cache.exists():
        cache.parent.mkdir(parents=True, exist_ok=True)
        print(f"planning {n} held-out RRT* paths (cached in {cache})", file=sys.stderr)
        make_shard(DOMAIN, list(range(FIRST_HELD_OUT, FIRST_HELD_OUT + n)), str(cache))
    with np.load(cache) as f:
        return {k: f[k] for k in f.files}


def planner_checks(precision: str, data: dict[str, np.ndarray]) -> dict[str, float]:
    cfg = get_domain(DOMAIN)
    circles = [c.center for c in cfg.circles]
    planner = models.load_planner(DOMAIN, precision=precision)
    first, returned, covered, failed = [], [], [], 0
    t0 = time.perf_counter()
    for i in tqdm(range(len(data["seeds"])), desc=f"planner {precision}", unit="condition"):
        start, hideouts, seed = data["start"][i].astype(float), data["hideouts"][i].astype(float), int(data["seeds"][i])
        planner.max_resample = 0
        once = planner.sample(start, hideouts, 50, seed=seed)
        planner.max_resample = 10
        out = planner.sample(start, hideouts, 50, seed=seed)
        for paths, sink in ((once.paths, first), (out.paths[out.valid], returned)):
            on_map = ((paths >= 0) & (paths <= [cfg.width - 1, cfg.height - 1])).all(axis=(1, 2))
            sink.append(exact_valid(paths, circles) & on_map)
        failed += int((~out.valid).sum())
        target = hideouts[data["target"][i]]
        to_target = planner.sample(start, target[None], 50, seed=seed + 1)
        covered.append(pointwise(to_target.paths, data["waypoints"][i][None].astype(float)).min() <= 100.0)
    f, r, c = np.concatenate(first), np.concatenate(returned), np.array(covered, dtype=float)
    return {"first_round_valid": float(f.mean()), "first_round_paths": int(f.size),
            "returned_valid": float(r.mean()), "returned_paths": int(r.size), "not_returned_valid": failed,
            "coverage": float(c.mean()), "coverage_se": float(c.std(ddof=1) / np.sqrt(len(c))),
            "conditions": len(c), "seconds": time.perf_counter() - t0}


def table1_row(precision: str, view: str, first_seed: int, episodes: int) -> list[dict]:
    with tempfile.TemporaryDirectory(prefix="drp-precision-") as out:
        cmd = [sys.executable, "-m", "sim.bench", "--domain", DOMAIN, "--plugin", "models.learned_methods",
               "--methods", "diffusion_rl_map", "--view", view, "--episodes", str(episodes), "--first-seed",
               str(first_seed), "--workers", "2", "--out", out]
        subprocess.run(cmd, cwd=ROOT, check=True, env={**os.environ, PRECISION_ENV: precision},
                       stdout=subprocess.DEVNULL)
        return json.loads((Path(out) / "episodes.json").read_text())["episodes"]["diffusion_rl_map"]


def mean_se(values: list[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std(ddof=1) / np.sqrt(len(a)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--conditions", type=int, default=1000)
    parser.add_argument("--precision", default="bf16", help="the precision held to fp32")
    parser.add_argument("--skip-table1", action="store_true", help="only the planner's checks")
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = held_out(args.conditions)
    runs: dict = {"machine": {"native_bf16": models.diffusion.planner.native_bf16(),
                              "cpu_capability": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__},
                  "planner": {p: planner_checks(p, data) for p in ("fp32", args.precision)}, "table1": []}
    if not args.skip_table1:
        for label, first, n, suffix in SEED_SETS:
            for view in ("global", "local"):
                reference = json.loads((ROOT / "benchmarks" / "results" / f"table1_{view}{suffix}" /
                                        "episodes.json").read_text())
                base = reference["episodes"]["diffusion_rl_map"]
                assert [e["seed"] for e in base] == list(range(first, first + n)), "the fp32 rows' seeds differ"
                print(f"Table I, {view} view, {label}, {args.precision}", file=sys.stderr)
                runs["table1"].append({"seeds": label, "view": view, "fp32_commit": reference["git_commit"],
                                       "fp32": base, args.precision: table1_row(args.precision, view, first, n)})
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "runs.json").write_text(json.dumps(runs, indent=1))
    table = render(runs, args.precision)
    (OUT / "table.md").write_text(table)
    print(table)
    return 0


def render(runs: dict, other: str) -> str:
    p = runs["planner"]
    fp, lo = p["fp32"], p[other]
    lines = [f"Machine: CPU capability {runs['machine']['cpu_capability']}, native bf16 "
             f"{'yes' if runs['machine']['native_bf16'] else 'no'}, torch {runs['machine']['torch']}.\n",
             f"Planner, {fp['conditions']} held-out conditions (seeds {FIRST_HELD_OUT:,}+), 50 paths each:\n",
             f"| check | fp32 | {other} | passes |", "|---|---|---|---|"]
    lines.append(f"| valid on the first round, independent check | {fp['first_round_valid']:.4%} | "
                 f"{lo['first_round_valid']:.4%} | {'yes' if lo['first_round_valid'] >= 0.999 else 'no'} (≥ 99.9 %) |")
    lines.append(f"| valid as returned, independent check | {fp['returned_valid']:.4%} | {lo['returned_valid']:.4%} | "
                 f"{'yes' if lo['returned_valid'] >= 0.999 else 'no'} (≥ 99.9 %) |")
    gap = abs(lo["coverage"] - fp["coverage"])
    noise = 2 * float(np.hypot(lo["coverage_se"], fp["coverage_se"]))
    lines.append(f"| held-out RRT* paths covered within 100 cells | {fp['coverage']:.3f} ± {fp['coverage_se']:.3f} | "
                 f"{lo['coverage']:.3f} ± {lo['coverage_se']:.3f} | {'yes' if gap <= noise else 'no'} "
                 f"(gap {gap:.3f}, 2 SE of the gap {noise:.3f}) |")
    lines.append(f"| seconds for the planner's checks | {fp['seconds']:.0f} | {lo['seconds']:.0f} | |")
    if runs["table1"]:
        lines += ["", "Table I, Diffusion-RL-Map (mean ± standard error of the mean; the gap in fp32 standard "
                  "errors):\n", f"| seeds | view | figure | fp32 | {other} | gap / SE | within 1 SE |",
                  "|---|---|---|---|---|---|---|"]
        for row in runs["table1"]:
            for key in ("score", "detections", "success"):
                m0, s0 = mean_se([e[key] for e in row["fp32"]])
                m1, s1 = mean_se([e[key] for e in row[other]])
                ratio = abs(m1 - m0) / s0 if s0 > 0 else (0.0 if m1 == m0 else float("inf"))
                lines.append(f"| {row['seeds']} | {row['view']} | {key} | {m0:.2f} ± {s0:.2f} | {m1:.2f} ± {s1:.2f} "
                             f"| {ratio:.2f} | {'yes' if ratio <= 1 else 'no'} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
