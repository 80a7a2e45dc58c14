"""The calibration table of the shipped hazards, from their calibration files.

    python benchmarks/hazard_calibration_table.py

Reads ``<domain>_hazard_calibration.json`` of each world (written by ``python -m models.hazard_calibration
--domain NAME``) and its hazard's manifest, and writes ``benchmarks/results/hazard_calibration/table.md`` with the
reliability plots copied beside it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from models.hazard import hazard_path
from models.hazard_calibration import calibration_path
from sim.domains import get_domain

WORLDS = ("prisoner_escape", "narco_interdiction", "bundles/harbour")
OUT = Path("benchmarks/results/hazard_calibration")
GOAL = "R² ≥ 0.6 and slope in [0.8, 1.25]"


def row(domain: str) -> tuple[str, dict]:
    cal = json.loads(calibration_path(domain).read_text())
    manifest = json.loads(hazard_path(domain).with_suffix(".json").read_text())
    h, paper = cal["hazard"]["all"], cal["paper_costmap"]["all"]
    met = h["r2"] >= 0.6 and 0.8 <= h["slope"] <= 1.25
    pooling = manifest["metrics"]["pooling"]
    name = get_domain(domain).name
    kinds = ", ".join(f"{k} {v['r2']:.2f} / {v['slope']:.2f}" for k, v in cal["hazard"]["by_kind"].items())
    line = (f"| {name} | {cal['paths']} × {cal['rollouts']} | **{h['r2']:.3f}** | {h['slope']:.3f} | "
            f"{cal['noise_ceiling_r2']:.2f} | {paper['r2']:.3f} | {cal['single_episode_r2']:.3f} | {kinds} | "
            f"blur {pooling['blur']:g} px, m {pooling['prior_steps']:g} | {'yes' if met else 'no'} |")
    return line, {"domain": name, "r2": h["r2"], "slope": h["slope"], "met": met,
                  "interval": cal["hazard"]["interval"], "png": calibration_path(domain).with_suffix(".png")}


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    lines = [f"Held-out paths (conditions from seed 9,000,001), each replayed from its start with fresh pursuers; the "
             f"hazard's prediction as it stands (nothing fitted), the paper's costmap with its best line fitted on "
             f"the same paths. Goal: {GOAL}.", "",
             "| world | paths × rollouts | hazard R² | slope | noise ceiling | paper costmap R² (fitted) | "
             "one-episode R² | by kind: R² / slope | pooling | goal |", "|---|---|---|---|---|---|---|---|---|---|"]
    for domain in WORLDS:
        line, info = row(domain)
        lines.append(line)
        shutil.copyfile(info["png"], OUT / f"{info['domain']}_reliability.png")
    text = "\n".join(lines) + "\n"
    (OUT / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
