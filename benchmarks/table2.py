"""Table II (generalisation to a new camera layout) beside the paper's: reads a ``sim.bench --out`` folder.

    python benchmarks/table2.py [benchmarks/results/table2_prisoner]

The folder holds the 8 methods of Table I on ``prisoner_escape_new_cameras`` (planner and low level trained on the
original cameras, the costmap rebuilt on the new ones) and, when present, ``diffusion_rl_map_old_costmap`` (the same
hierarchy selecting on the original cameras' costmap), in ``episodes.json`` or in a second folder named by
``--extra``. Raw figures first; then normalised score / detection / goal-reaching, min-max pooled over the 8 methods
only (results.md §1: the extra row is placed on the same ranges, so it does not move the others), beside the paper's
Table II (results.md §3).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim.metrics import SCORE_FORMULA

ORDER = ["a_star", "rrt_star", "vo", "ddpg", "sac", "diffusion_only", "diffusion_rl", "diffusion_rl_map"]
EXTRA = ["diffusion_rl_map_old_costmap"]
# results.md §3: normalised score / detection / goal-reaching, mean ± std (Prisoner, global view, new cameras)
PAPER = {"a_star": ((0.694, 0.185), (0.376, 0.229), (0.970, 0.171)),
         "rrt_star": ((0.701, 0.179), (0.367, 0.220), (0.970, 0.171)),
         "vo": ((0.728, 0.104), (0.336, 0.131), (0.980, 0.140)),
         "ddpg": ((0.136, 0.241), (0.847, 0.264), (0.070, 0.255)),
         "sac": ((0.670, 0.203), (0.195, 0.226), (0.130, 0.336)),
         "diffusion_only": ((0.767, 0.080), (0.292, 0.100), (1.000, 0.000)),
         "diffusion_rl": ((0.864, 0.111), (0.155, 0.116), (0.940, 0.237)),
         "diffusion_rl_map": ((0.910, 0.075), (0.113, 0.093), (1.000, 0.000))}
KEYS = ("score", "detections", "success")


def _mean_std(values: list[float]) -> tuple[float, float]:
    m = sum(values) / len(values)
    return m, (sum((v - m) ** 2 for v in values) / len(values)) ** 0.5


def ranges(episodes: dict[str, list[dict]], methods: list[str]) -> dict[str, tuple[float, float]]:
    """Pooled min and max of score and detections over the given methods; success is a rate, its range [0, 1]."""
    pool = [e for m in methods for e in episodes[m]]
    out = {k: (float(min(e[k] for e in pool)), float(max(e[k] for e in pool))) for k in ("score", "detections")}
    out["success"] = (0.0, 1.0)
    return out


def normalised(eps: list[dict], rng: dict[str, tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for k in KEYS:
        lo, hi = rng[k]
        out.append(_mean_std([(e[k] - lo) / (hi - lo) if hi > lo else 0.0 for e in eps]))
    return out


def main(folder: Path, extra: Path | None = None) -> int:
    raw = json.loads((folder / "episodes.json").read_text())
    episodes: dict[str, list[dict]] = raw["episodes"]
    if extra is not None:
        episodes.update(json.loads((extra / "episodes.json").read_text())["episodes"])
    methods = [m for m in ORDER if m in episodes]
    rows = methods + [m for m in EXTRA if m in episodes]
    n, first = len(episodes[methods[0]]), int(raw["seeds"][0])
    print(f"#### Table II: {raw['domain']}, {raw['view']} view ({n} episodes, seeds {first:,}-{first + n - 1:,})\n")
    print(f"↑ higher is better, ↓ lower; {SCORE_FORMULA}.\n")
    print("| method | score ↑ | detections ↓ | success ↑ |")
    print("|---|---|---|---|")
    for m in rows:
        s = {k: _mean_std([float(e[k]) for e in episodes[m]]) for k in KEYS}
        print(f"| {m} | {s['score'][0]:.1f} ± {s['score'][1]:.1f} | {s['detections'][0]:.1f} ± "
              f"{s['detections'][1]:.1f} | {s['success'][0]:.2f} |")
    rng = ranges(episodes, methods)
    print(f"\nNormalised, pooled over the {len(methods)} methods (score [{rng['score'][0]:g}, {rng['score'][1]:g}], "
          f"detections [{rng['detections'][0]:g}, {rng['detections'][1]:g}]; the extra row on the same ranges): "
          "score ↑ / detection ↓ / goal-reaching ↑, ours | paper (results.md §3)\n")
    print("| method | ours | paper |")
    print("|---|---|---|")
    for m in rows:
        o = normalised(episodes[m], rng)
        ours = " / ".join(f"{v:.3f}±{s:.3f}" for v, s in o)
        ref = PAPER.get(m)
        paper = " / ".join(f"{v:.3f}±{s:.3f}" for v, s in ref) if ref else "—"
        print(f"| {m} | {ours} | {paper} |")
    if "diffusion_rl_map" in episodes and "diffusion_rl_map_old_costmap" in episodes:
        # Paired by seed (same start, hideouts and planner samples): the gain from rebuilding the costmap alone.
        new, old = episodes["diffusion_rl_map"], episodes["diffusion_rl_map_old_costmap"]
        if [e["seed"] for e in new] == [e["seed"] for e in old]:
            same = sum(a == b for a, b in zip(new, old, strict=True))
            parts = []
            for k in KEYS:
                d = [float(a[k]) - float(b[k]) for a, b in zip(new, old, strict=True)]
                m, sd = _mean_std(d)
                se = sd * (len(d) / max(len(d) - 1, 1)) ** 0.5 / len(d) ** 0.5
                parts.append(f"{k} {m:+.2f} ± {se:.2f}")
            print(f"\nRebuilt minus original costmap, paired by seed (mean ± standard error): {', '.join(parts)}; "
                  f"{same} of {len(new)} episodes identical (the same path chosen on both costmaps).")
    print(f"\nCommand: `{raw['command']}`")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", nargs="?", type=Path, default=Path("benchmarks/results/table2_prisoner"))
    parser.add_argument("--extra", type=Path, default=None, help="a second sim.bench folder with more rows")
    args = parser.parse_args()
    sys.exit(main(args.folder, args.extra))
