"""Danger-zone ablation: a zone over the learned costmap's chosen route moves the choice, and the evader
keeps out of it.

    python benchmarks/zone_ablation.py [--episodes 100] [--radius 300] [--out benchmarks/results/zone_ablation]

For each episode (seeds 1,000,001 onward): Diffusion-RL-Map's 30 candidates are scored on the learned costmap
(``models.path_scoring.select``, the scoring the service runs); a circular zone of cost 1 (the paper's demonstration
radius, 300 cells) is centred on the chosen path's middle waypoint and merged the way the service merges zones
(``service.costmaps.effective_grid``); the selection runs again. Both paths are played by the SAC low level on the
same episode seed. Reported: how often the choice changed, how many steps the evader spent inside the zone on each
path, and the usual metrics. A PNG shows one episode's two paths over the zoned costmap.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

import models
from models.costmap import load_costmap
from models.learned_methods import SacFollower
from models.path_scoring import select
from service.costmaps import Costmap, effective_grid
from service.schemas.costmap import Zone
from sim.domains import get_domain
from sim.engine import BatchedEngine


def play(cfg, seeds: list[int], paths: np.ndarray, view: str, zone: np.ndarray, radius: float) -> list[dict]:
    engine = BatchedEngine(cfg, len(seeds), view=view, waypoints=True)
    engine.reset(seeds=np.asarray(seeds))
    engine.set_waypoints(np.arange(len(seeds)), paths)
    policy = SacFollower(engine)
    policy.reset(engine, np.arange(len(seeds)), np.asarray(seeds))
    inside = np.zeros(len(seeds), dtype=int)
    s = engine.state
    while not s.done.all():
        live = ~s.done
        engine.step_live(policy.act(engine.obs))
        inside += live & (np.hypot(*(s.evader_pos - zone).T) <= radius)
    return [{**engine.metrics(i), "steps_in_zone": int(inside[i])} for i in range(len(seeds))]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--radius", type=float, default=300.0)
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/zone_ablation"))
    a = p.parse_args(argv)
    domain = "prisoner_escape"
    cfg = get_domain(domain)
    planner = models.shipped_planner(domain)
    grid, res, _ = load_costmap(domain)
    rows: list[dict] = []
    example = None
    for seed in tqdm(range(1_000_001, 1_000_001 + a.episodes), desc="zone ablation", unit="episode"):
        engine = BatchedEngine(cfg, 1, waypoints=True)
        engine.reset(seeds=[seed])
        start, hideouts = engine.state.evader_pos[0].copy(), engine.state.hideouts[0].copy()
        out = planner.sample(start, hideouts, 30, seed=seed)
        k = select(out.paths, out.valid, grid, res, out.clearance)
        centre = out.paths[k][5]
        zone = Zone(id="ablation", shape="circle", center=(float(centre[0]), float(centre[1])), radius=a.radius)
        zoned, _ = effective_grid(Costmap("ablation", domain, grid, res, zones=[zone]))
        k2 = select(out.paths, out.valid, zoned, res, out.clearance)
        base, moved = play(cfg, [seed, seed], np.stack([out.paths[k], out.paths[k2]]), a.view, centre, a.radius)
        rows.append({"seed": seed, "changed": bool(k2 != k), "same_hideout": bool(out.hideout_index[k2]
                                                                                  == out.hideout_index[k]),
                     "without": base, "with": moved})
        if example is None and k2 != k:
            example = (zoned, out.paths[k], out.paths[k2], centre)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "episodes.json").write_text(json.dumps(rows, indent=1))

    def mean(key: str, which: str) -> float:
        return float(np.mean([r[which][key] for r in rows]))

    changed = np.mean([r["changed"] for r in rows])
    lines = [f"Danger-zone ablation, Prisoner Escape ({a.view} view), {len(rows)} episodes, zone radius "
             f"{a.radius:g} cells on the chosen path's middle waypoint", "",
             f"choice changed in {changed:.0%} of episodes; the new path goes to another hideout in "
             f"{np.mean([not r['same_hideout'] for r in rows if r['changed']]):.0%} of those", "",
             "| path | steps inside the zone | episodes entering it | detections | success | score |",
             "|---|---|---|---|---|---|"]
    for which, label in (("without", "chosen without the zone"), ("with", "chosen with the zone")):
        entered = np.mean([r[which]["steps_in_zone"] > 0 for r in rows])
        lines.append(f"| {label} | {mean('steps_in_zone', which):.1f} | {entered:.0%} | "
                     f"{mean('detections', which):.1f} | {mean('success', which):.2f} | {mean('score', which):.1f} |")
    table = "\n".join(lines) + "\n"
    (a.out / "table.md").write_text(table)
    print(table)
    if example is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        zoned, before, after, centre = example
        fig, ax = plt.subplots(figsize=(6.5, 6))
        ax.imshow(zoned, cmap="magma", extent=(0, cfg.width, 0, cfg.height), vmin=0, vmax=1)
        ax.plot(*before.T, "o-", c="cyan", label="chosen without the zone")
        ax.plot(*after.T, "o-", c="lime", label="chosen with the zone")
        ax.add_patch(plt.Circle(tuple(centre), a.radius, fill=False, ec="white", ls="--"))
        ax.legend(loc="lower right")
        ax.set_title("danger zone over the chosen route")
        fig.tight_layout()
        fig.savefig(a.out / "example.png", dpi=110)
        plt.close(fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
