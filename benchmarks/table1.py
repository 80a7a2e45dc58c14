"""Table I beside the reference: reads the outputs of ``make table1`` and prints markdown for RESULTS.md.

    python benchmarks/table1.py [benchmarks/results] [--domain narco_interdiction] [--suffix _heldout]

Folders: ``<prefix>table1_<view>[<suffix>]`` with prefix "" for Prisoner Escape and "narco_" for Narco
Interdiction; the suffix names a seed set (none: the paper's seeds 1,000,001+).

Global view: our raw figures beside the reference's logged raw figures (results.md §5). Both views: our normalised
score / detection / goal-reaching (pooled across the 8 methods of the run, results.md §1) beside the paper's
Table I.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim.metrics import SCORE_FORMULA

ORDER = ["a_star", "rrt_star", "vo", "ddpg", "sac", "diffusion_only", "diffusion_rl", "diffusion_rl_map"]
EXTRA = ["diffusion_rl_det", "diffusion_rl_map_det", "diffusion_rl_replan", "diffusion_rl_map_replan"]
EXTRA_FOLDERS = ["_det", "_replan"]  # <prefix>table1_<view><extra><suffix>: the same seeds, more rows
# results.md §5: score, detections, success (Prisoner, global view, seeds 1,000,001-1,000,100)
REF_RAW = {"a_star": (-89.11, 137.11, 0.98), "rrt_star": (-84.02, 128.02, 0.94), "vo": (-80.92, 128.92, 0.98),
           "ddpg": (-332.40, 289.40, 0.07), "sac": (-60.06, 23.06, 0.13), "diffusion_only": (-60.04, 110.04, 1.00),
           "diffusion_rl": (-0.35, 46.35, 0.96), "diffusion_rl_map": (20.76, 27.24, 0.98)}
# results.md §2: normalised score / detection / goal-reaching, Prisoner global and local
REF_NORM = {
    "global": {"a_star": (0.72, 0.34, 0.98), "rrt_star": (0.73, 0.32, 0.94), "vo": (0.74, 0.32, 0.98),
               "ddpg": (0.23, 0.73, 0.07), "sac": (0.78, 0.06, 0.13), "diffusion_only": (0.78, 0.28, 1.00),
               "diffusion_rl": (0.90, 0.12, 0.96), "diffusion_rl_map": (0.94, 0.07, 0.98)},
    "local": {"a_star": (0.801, 0.248, 1.0), "rrt_star": (0.766, 0.292, 1.0), "vo": (0.731, 0.334, 0.99),
              "ddpg": (0.231, 0.729, 0.07), "sac": (0.731, 0.098, 0.05), "diffusion_only": (0.789, 0.264, 1.0),
              "diffusion_rl": (0.896, 0.106, 0.9), "diffusion_rl_map": (0.947, 0.054, 0.95)},
}
# results.md §2, the Narco columns
REF_NORM_NARCO = {
    "global": {"a_star": (0.64, 0.39, 0.80), "rrt_star": (0.66, 0.38, 0.83), "vo": (0.64, 0.43, 1.00),
               "ddpg": (0.31, 0.65, 0.00), "sac": (0.49, 0.43, 0.01), "diffusion_only": (0.78, 0.26, 1.00),
               "diffusion_rl": (0.89, 0.12, 0.94), "diffusion_rl_map": (0.94, 0.07, 1.00)},
    "local": {"a_star": (0.53, 0.51, 0.76), "rrt_star": (0.59, 0.46, 0.84), "vo": (0.64, 0.43, 1.00),
              "ddpg": (0.26, 0.70, 0.00), "sac": (0.51, 0.41, 0.00), "diffusion_only": (0.78, 0.26, 1.00),
              "diffusion_rl": (0.89, 0.11, 0.91), "diffusion_rl_map": (0.94, 0.06, 0.95)},
}
NAMES = {"prisoner_escape": ("", "Prisoner Escape", REF_NORM), "narco_interdiction": ("narco_", "Narco Interdiction",
                                                                                       REF_NORM_NARCO)}


def normalised(episodes: dict[str, list[dict]], methods: list[str]) -> dict[str, tuple[float, float, float]]:
    pool = [e for m in methods for e in episodes[m]]
    out = {}
    for m in episodes:
        vals = []
        for key in ("score", "detections"):
            lo, hi = min(e[key] for e in pool), max(e[key] for e in pool)
            vals.append(sum((e[key] - lo) / (hi - lo) for e in episodes[m]) / len(episodes[m]))
        vals.append(sum(e["success"] for e in episodes[m]) / len(episodes[m]))
        out[m] = (vals[0], vals[1], vals[2])
    return out


def main(root: Path, domain: str = "prisoner_escape", suffix: str = "") -> int:
    prefix, title, ref_norm = NAMES[domain]
    for view in ("global", "local"):
        folder = root / f"{prefix}table1_{view}{suffix}"
        if not (folder / "episodes.json").exists():
            continue
        raw = json.loads((folder / "episodes.json").read_text())
        episodes = raw["episodes"]
        first, n = int(raw["seeds"][0]), len(next(iter(episodes.values())))
        for extra_folder in EXTRA_FOLDERS:
            extra = root / f"{prefix}table1_{view}{extra_folder}{suffix}" / "episodes.json"
            if extra.exists():
                episodes.update(json.loads(extra.read_text())["episodes"])
        summary = {m: {k: sum(e[k] for e in eps) / len(eps) for k in ("score", "detections", "success", "time")}
                   for m, eps in episodes.items()}
        methods = [m for m in ORDER if m in episodes]
        norm = normalised(episodes, methods)
        print(f"#### {title}, {view} view ({n} episodes, seeds {first:,}-{first + n - 1:,})\n")
        print(f"↑ higher is better, ↓ lower; {SCORE_FORMULA}.\n")
        head = "| method | score ↑ | detections ↓ | success ↑ | time ↓ |"
        with_raw_ref = view == "global" and domain == "prisoner_escape" and first == 1_000_001
        if with_raw_ref:
            head += " reference score / detections / success |"
        print(head)
        print("|---" * (head.count("|") - 1) + "|")
        for m in methods + [m for m in EXTRA if m in episodes]:
            s = summary[m]
            row = f"| {m} | {s['score']:.1f} | {s['detections']:.1f} | {s['success']:.2f} | {s['time']:.0f} |"
            if with_raw_ref:
                ref = REF_RAW.get(m)
                row += f" {ref[0]:.1f} / {ref[1]:.1f} / {ref[2]:.2f} |" if ref else " — |"
            print(row)
        print("\nNormalised (pooled over the 8 methods; the _det and _replan rows use the same ranges): score ↑ / "
              "detection ↓ / goal-reaching ↑, ours | paper\n")
        print("| method | ours | paper |")
        print("|---|---|---|")
        for m in methods + [m for m in EXTRA if m in episodes]:
            o = norm[m]
            ref = ref_norm[view].get(m)
            print(f"| {m} | {o[0]:.3f} / {o[1]:.3f} / {o[2]:.2f} | "
                  + (f"{ref[0]:.2f} / {ref[1]:.2f} / {ref[2]:.2f} |" if ref else "— |"))
        paired = [(m, m.removesuffix("_replan")) for m in EXTRA if m.endswith("_replan") and m in episodes]
        if paired:
            print("\nReplanning against the same method without it, episode by episode (same seeds):\n")
            print("| method | episodes that differ | score difference (mean ± SE) | success, without → with |")
            print("|---|---|---|---|")
            for m, base in paired:
                print(paired_row(m, episodes[m], episodes[base]))
        print()
    return 0


def paired_row(name: str, with_: list[dict], without: list[dict]) -> str:
    if [e["seed"] for e in with_] != [e["seed"] for e in without]:
        raise ValueError(f"{name}: the two runs are not of the same seeds")
    diff = [a["score"] - b["score"] for a, b in zip(with_, without, strict=True)]
    n = len(diff)
    mean = sum(diff) / n
    se = (sum((d - mean) ** 2 for d in diff) / n) ** 0.5 / n ** 0.5
    success = [sum(e["success"] for e in eps) / n for eps in (without, with_)]
    return (f"| {name} | {sum(d != 0 for d in diff)} of {n} | {mean:+.2f} ± {se:.2f} | "
            f"{success[0]:.2f} → {success[1]:.2f} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", nargs="?", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--domain", default="prisoner_escape", choices=sorted(NAMES))
    parser.add_argument("--suffix", default="", help="the seed set's folder suffix, e.g. _heldout")
    args = parser.parse_args()
    sys.exit(main(args.root, args.domain, args.suffix))
