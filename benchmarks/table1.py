"""Table I beside the reference: reads the outputs of ``make table1`` and prints markdown for RESULTS.md.

    python benchmarks/table1.py [benchmarks/results]

Global view: our raw figures beside the reference's logged raw figures (results.md §5). Both views: our normalised
score / detection / goal-reaching (pooled across the 8 methods of the run, results.md §1) beside the paper's
Table I.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ORDER = ["a_star", "rrt_star", "vo", "ddpg", "sac", "diffusion_only", "diffusion_rl", "diffusion_rl_map"]
EXTRA = ["diffusion_rl_det", "diffusion_rl_map_det"]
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


def main(root: Path) -> int:
    for view in ("global", "local"):
        folder = root / f"table1_{view}"
        if not (folder / "episodes.json").exists():
            continue
        raw = json.loads((folder / "episodes.json").read_text())
        episodes = raw["episodes"]
        extra = root / f"table1_{view}_det" / "episodes.json"
        if extra.exists():
            more = json.loads(extra.read_text())
            episodes.update(more["episodes"])
        summary = {m: {k: sum(e[k] for e in eps) / len(eps) for k in ("score", "detections", "success", "time")}
                   for m, eps in episodes.items()}
        methods = [m for m in ORDER if m in episodes]
        norm = normalised(episodes, methods)
        print(f"#### Prisoner Escape, {view} view (100 episodes, seeds 1,000,001-1,000,100)\n")
        head = "| method | score | detections | success | time |"
        if view == "global":
            head += " reference score / detections / success |"
        print(head)
        print("|---" * (head.count("|") - 1) + "|")
        for m in methods + [m for m in EXTRA if m in episodes]:
            s = summary[m]
            row = f"| {m} | {s['score']:.1f} | {s['detections']:.1f} | {s['success']:.2f} | {s['time']:.0f} |"
            if view == "global":
                ref = REF_RAW.get(m)
                row += f" {ref[0]:.1f} / {ref[1]:.1f} / {ref[2]:.2f} |" if ref else " — |"
            print(row)
        print("\nNormalised (pooled over the 8 methods; the _det rows use the same ranges): score ↑ / detection ↓ "
              "/ goal-reaching ↑, ours | paper\n")
        print("| method | ours | paper |")
        print("|---|---|---|")
        for m in methods + [m for m in EXTRA if m in episodes]:
            o = norm[m]
            ref = REF_NORM[view].get(m)
            print(f"| {m} | {o[0]:.3f} / {o[1]:.3f} / {o[2]:.2f} | "
                  + (f"{ref[0]:.2f} / {ref[1]:.2f} / {ref[2]:.2f} |" if ref else "— |"))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("benchmarks/results")))
