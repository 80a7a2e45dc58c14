"""Narco against its reference: how often the smuggler is seen, in the world as first built and as the reference's
code has it.

    python benchmarks/narco_fidelity.py [--episodes 200] [--first-seed 1000001]
        [--out benchmarks/results/narco_fidelity]

Two worlds: ``narco_interdiction_sensors`` (the first build: 40 hidden sensors, a start camera, c_v = 1 - 0.8 u, a
deterministic radius, a plane over land) and ``narco_interdiction`` (the default since the reference was read:
none of those; docs/sim.md's Narco section lists every rule with the reference's file and line). Two scripted
routes that need no training, so the table measures the world and nothing learned: the straight line to the nearest
hideout at full speed, and RRT*. Both views, the same seeds in every cell.

Then a ladder in the global view, from the first build to the default one change at a time, so that each rule's
share of the difference shows: no sensors and no start camera; the reference's c_v; the fall-off of the radius (and
its lack of a constant term); the plane kept off land with its battery (which is the default; the script checks it).

Per cell: the share of steps seen (detected steps ÷ counted steps, the final step excluded as the score excludes
it), the detections per episode, and the straight line's detections as a share of RRT*'s (the paper's Narco ratio
of Diffusion-RL-Map to RRT* is 0.07 ÷ 0.38, about 0.18). Writes ``runs.json`` and ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sim.bench import run_benchmark
from sim.domains import DomainConfig, get_domain

WORLDS = {"narco_interdiction_sensors": "first build (40 sensors, start camera, 4x c_v, deterministic)",
          "narco_interdiction": "the reference's rules (the default)"}
METHODS = ("straight", "rrt_star")


def ladder() -> dict[str, DomainConfig]:
    """The first build, changed one rule at a time until it is the default (asserted)."""
    first, default = get_domain("narco_interdiction_sensors"), get_domain("narco_interdiction")
    rungs: dict[str, DomainConfig] = {}
    cfg = first.with_options(cameras=(), seeded_cameras=None, start_camera=False)
    rungs["+ no sensors, no start camera"] = cfg
    cfg = cfg.with_options(terrain=default.terrain)
    rungs["+ c_v = wave height / 15, 0 on land"] = cfg
    cfg = cfg.with_options(detection_falloff=True, detection_offset=0.0)
    rungs["+ the fall-off, no constant term"] = cfg
    cfg = cfg.with_options(pursuers=default.pursuers)
    rungs["+ the plane off land, 200 on / 40 off (= the default)"] = cfg
    same = cfg.with_options(name=default.name, description=default.description, models_from=default.models_from)
    assert same == default, "the ladder must end at the default Narco"
    return {label: c.with_options(name=f"narco_rung_{k}") for k, (label, c) in enumerate(rungs.items())}


def seen_share(episode: dict) -> float:
    """Detected steps over the steps that can count: every step but the final one."""
    return episode["detections"] / max(episode["time"] - 1, 1)


def cell(episodes: list[dict]) -> dict[str, float]:
    det = np.array([e["detections"] for e in episodes], dtype=float)
    return {"share_seen": float(np.mean([seen_share(e) for e in episodes])), "detections": float(det.mean()),
            "detections_se": float(det.std(ddof=1) / np.sqrt(len(det))),
            "success": float(np.mean([e["success"] for e in episodes]))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--first-seed", type=int, default=1_000_001)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/narco_fidelity"))
    a = p.parse_args(argv)
    seeds = list(range(a.first_seed, a.first_seed + a.episodes))
    runs: dict[str, dict[str, dict[str, list[dict]]]] = {}
    for world in WORLDS:
        runs[world] = {view: run_benchmark(world, view, METHODS, seeds, workers=a.workers)
                       for view in ("global", "local")}
    steps = {label: run_benchmark(cfg, "global", METHODS, seeds, workers=a.workers)
             for label, cfg in ladder().items()}
    a.out.mkdir(parents=True, exist_ok=True)
    command = "python benchmarks/narco_fidelity.py " + " ".join(sys.argv[1:] if argv is None else argv)
    (a.out / "runs.json").write_text(json.dumps({"command": command, "seeds": [seeds[0], seeds[-1]], "runs": runs,
                                                   "ladder": steps}))
    lines = [f"Seeds {seeds[0]:,}-{seeds[-1]:,} ({len(seeds)} episodes per cell); `{command.strip()}`\n",
             "| world | view | straight: share of steps seen | straight: detections | RRT*: share of steps seen "
             "| RRT*: detections | straight ÷ RRT* detections | success (straight / RRT*) |",
             "|---|---|---|---|---|---|---|---|"]
    for world, label in WORLDS.items():
        for view, results in runs[world].items():
            s, r = cell(results["straight"]), cell(results["rrt_star"])
            ratio = s["detections"] / r["detections"] if r["detections"] > 0 else float("nan")
            lines.append(f"| {label} | {view} | {s['share_seen']:.3f} | {s['detections']:.1f} ± "
                         f"{s['detections_se']:.1f} | {r['share_seen']:.3f} | {r['detections']:.1f} ± "
                         f"{r['detections_se']:.1f} | {ratio:.2f} | {s['success']:.2f} / {r['success']:.2f} |")
    lines += ["\nOne rule at a time, global view, the same seeds:\n",
              "| world | straight: share seen | straight: detections | RRT*: share seen | RRT*: detections "
              "| straight ÷ RRT* |", "|---|---|---|---|---|---|"]
    first = runs["narco_interdiction_sensors"]["global"]
    for label, results in {"first build": first, **steps}.items():
        s, r = cell(results["straight"]), cell(results["rrt_star"])
        lines.append(f"| {label} | {s['share_seen']:.3f} | {s['detections']:.1f} ± {s['detections_se']:.1f} | "
                     f"{r['share_seen']:.3f} | {r['detections']:.1f} ± {r['detections_se']:.1f} | "
                     f"{s['detections'] / r['detections'] if r['detections'] > 0 else float('nan'):.2f} |")
    lines.append("\n± is one standard error of the mean over the episodes.")
    (a.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
