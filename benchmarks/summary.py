"""The README's Table I summary, made from the committed benchmark artifacts (and checked against the README).

    python benchmarks/summary.py            # print the table
    python benchmarks/summary.py --write    # replace the block between the markers in README.md
    python benchmarks/summary.py --check    # exit 1 if README.md's block differs from what the artifacts give

Reads ``benchmarks/results/<prefix>table1_<view>[_heldout]/episodes.json`` (``make table1``, ``make table1
DOMAIN=narco_interdiction``). Settings whose artifacts are missing are listed as not run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
BEGIN, END = "<!-- table1-summary:begin (python benchmarks/summary.py --write) -->", "<!-- table1-summary:end -->"
SETTINGS = [("Prisoner Escape", "", "global"), ("Prisoner Escape", "", "local"),
            ("Narco Interdiction", "narco_", "global"), ("Narco Interdiction", "narco_", "local")]
SEED_SETS = [("", "paper's"), ("_heldout", "held out")]


def _mean(eps: list[dict], key: str) -> float:
    return sum(float(e[key]) for e in eps) / len(eps)


def _sem(eps: list[dict], key: str) -> float:
    m = _mean(eps, key)
    return math.sqrt(sum((float(e[key]) - m) ** 2 for e in eps) / max(len(eps) - 1, 1) / len(eps))


def _bold(score: float, best: bool) -> str:
    """Diffusion-RL-Map's score, in bold only where it is the best of the 8 methods."""
    return f"**{score:.1f}**" if best else f"{score:.1f}"


def rows() -> list[str]:
    out = ["| setting | seeds | Diffusion-RL-Map score ↑ / detections ↓ / success ↑ | best other method (score) | "
           "RRT* detections | detections ÷ RRT*'s ↓ | goal met |", "|---|---|---|---|---|---|---|"]
    for title, prefix, view in SETTINGS:
        for suffix, label in SEED_SETS:
            path = RESULTS / f"{prefix}table1_{view}{suffix}" / "episodes.json"
            setting = f"{title}, {view}"
            if not path.exists():
                out.append(f"| {setting} | {label} | not run yet | | | | |")
                continue
            raw = json.loads(path.read_text())
            eps = raw["episodes"]
            seeds = raw["seeds"]
            ours = eps["diffusion_rl_map"]
            others = {m: _mean(e, "score") for m, e in eps.items() if m != "diffusion_rl_map"}
            best = max(others, key=lambda m: others[m])
            ratio = _mean(ours, "detections") / _mean(eps["rrt_star"], "detections")
            met = (_mean(ours, "score") > others[best] and _mean(ours, "success") >= 0.95 and ratio <= 0.25)
            out.append(f"| {setting} | {label}: {len(seeds)} from {seeds[0]:,} | "
                       f"{_bold(_mean(ours, 'score'), _mean(ours, 'score') > others[best])} ± "
                       f"{_sem(ours, 'score'):.1f} / "
                       f"{_mean(ours, 'detections'):.1f} / {_mean(ours, 'success'):.2f} | "
                       f"{best} ({others[best]:.1f}) | {_mean(eps['rrt_star'], 'detections'):.1f} | {ratio:.2f} | "
                       f"{'yes' if met else 'no'} |")
    return out


def block() -> str:
    return "\n".join([BEGIN, "", *rows(), "", END])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--write", action="store_true")
    p.add_argument("--check", action="store_true")
    p.add_argument("--readme", type=Path, default=ROOT / "README.md")
    a = p.parse_args(argv)
    if not (a.write or a.check):
        print("\n".join(rows()))
        return 0
    text = a.readme.read_text()
    if BEGIN not in text or END not in text:
        print(f"{a.readme} has no summary markers", file=sys.stderr)
        return 1
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = head + block() + tail
    if a.check:
        if new != text:
            print(f"{a.readme}'s Table I summary differs from the artifacts: run python benchmarks/summary.py "
                  "--write", file=sys.stderr)
            return 1
        return 0
    a.readme.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
