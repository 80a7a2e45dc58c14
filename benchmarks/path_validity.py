"""What the exact validity rule costs and what it catches, on the shipped planners' own samples.

    python benchmarks/path_validity.py [--requests 20] [--samples 100] [--out benchmarks/results/path_validity]

For each domain (Prisoner, Narco, the harbour bundle): ``--requests`` plan requests drawn from held-out episodes
(the shipped diffusion planner's raw samples, ``--samples`` each, before any resampling), checked three ways:

- ``models.path_validity`` (numba), the rule the service uses: microseconds per path;
- shapely 2 (GEOS), vectorised ``dwithin`` of each path against the prepared union of the obstacles with the same
  keep-out (a land raster as the union of its boundary cells' squares): microseconds per path, and how often the two
  disagree on validity;
- the old rule, 100 dense points per path against the distance field (in numpy here), and how many of its valid
  paths the exact rule refuses.

Writes ``table.md`` and ``results.json`` under ``--out``, with the CPU.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import shapely
import torch
from shapely.geometry import Point, Polygon, box

import models
from models.dataset import episode_conditions
from models.diffusion.geometry import PathGeometry, densify
from sim.domains import get_domain
from sim.machine import cpu_model
from sim.world import get_world

DOMAINS = ("prisoner_escape", "narco_interdiction", "bundles/harbour")


def requests(cfg, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Start and hideouts of ``count`` held-out episodes (the dataset's conditions of seeds no training used)."""
    starts, hideouts, _ = episode_conditions(cfg, np.arange(900_000, 900_000 + count))
    return [(starts[i].astype(np.float64), hideouts[i].astype(np.float64)) for i in range(count)]


def shapely_groups(g: PathGeometry) -> list[tuple[object, float]]:
    """The obstacles as prepared shapely geometries, one per keep-out."""
    groups: dict[float, list] = {}
    for x, y, r, k in g.obstacles.discs:
        groups.setdefault(float(k), []).append(Point(x, y).buffer(r, quad_segs=256) if r > 0 else Point(x, y))
    o = g.obstacles
    for p, k in enumerate(o.ring_keep):
        groups.setdefault(float(k), []).append(Polygon(o.verts[o.rings[p]:o.rings[p + 1]]))
    if o.land is not None:
        groups.setdefault(o.land.keep, []).extend(box(x - .5, y - .5, x + .5, y + .5) for x, y in o.land.cells)
    out = []
    for k, geoms in groups.items():
        union = shapely.union_all(geoms)
        shapely.prepare(union)
        out.append((union, k))
    return out


def old_rule(g: PathGeometry, paths: np.ndarray) -> np.ndarray:
    """The rule before the exact one: 100 dense points, each more than 140 from a circle's centre and (rounded to a
    cell) more than 20 from land on the distance field, and on the map."""
    dense = densify(paths)
    ok = ((dense >= 0) & (dense <= [g.width - 1, g.height - 1])).all(axis=(1, 2))
    for cx, cy in g.circles:
        ok &= (np.hypot(dense[..., 0] - cx, dense[..., 1] - cy) > g.obstacle_clearance).all(axis=1)
    if g.land_distance is not None:
        xi = np.clip(np.rint(dense[..., 0]).astype(int), 0, g.land_distance.shape[0] - 1)
        yi = np.clip(np.rint(dense[..., 1]).astype(int), 0, g.land_distance.shape[1] - 1)
        ok &= (g.land_distance[xi, yi] > g.land_clearance).all(axis=1)
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/path_validity"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for name in DOMAINS:
        cfg = get_domain(name)
        planner = models.load_planner(cfg.name, max_resample=0)
        g = PathGeometry.for_domain(cfg, get_world(cfg))
        paths = np.concatenate([planner.sample_many([(s, h, args.samples, 7 + i)])[0].paths
                                for i, (s, h) in enumerate(requests(cfg, args.requests))])
        g.clearance(paths[:2])  # compiled
        t0 = time.perf_counter()
        exact = g.clearance(paths) > 0
        exact_us = (time.perf_counter() - t0) / len(paths) * 1e6
        groups = shapely_groups(g)
        lines = shapely.linestrings(paths)
        t0 = time.perf_counter()
        near = np.zeros(len(paths), dtype=bool)
        for geom, keep in groups:
            near |= shapely.dwithin(lines, geom, keep)
        inside = ((paths >= 0) & (paths <= [cfg.width - 1, cfg.height - 1])).all(axis=(1, 2))
        by_shapely = ~near & inside
        shapely_us = (time.perf_counter() - t0) / len(paths) * 1e6
        old = old_rule(g, paths)
        rows.append({"domain": cfg.name, "paths": len(paths), "exact_us_per_path": round(exact_us, 2),
                     "shapely_us_per_path": round(shapely_us, 2), "valid_exact": int(exact.sum()),
                     "disagree_with_shapely": int((exact != by_shapely).sum()),
                     "valid_by_old_rule": int(old.sum()), "old_valid_exact_invalid": int((old & ~exact).sum())})
        print(rows[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"cpu": cpu_model(), "command": "python benchmarks/path_validity.py "
            f"--requests {args.requests} --samples {args.samples}", "rows": rows}
    (args.out / "results.json").write_text(json.dumps(meta, indent=2) + "\n")
    lines_md = [f"CPU: {meta['cpu']}. `{meta['command']}`", "",
                "| domain | paths | exact (numba), µs/path | shapely, µs/path | valid (exact) | disagree with shapely "
                "| valid by the old 100-point rule | of those, invalid exactly |", "|---|---|---|---|---|---|---|---|"]
    lines_md += [f"| {r['domain']} | {r['paths']} | {r['exact_us_per_path']} | {r['shapely_us_per_path']} | "
                 f"{r['valid_exact']} | {r['disagree_with_shapely']} | {r['valid_by_old_rule']} | "
                 f"{r['old_valid_exact_invalid']} |" for r in rows]
    (args.out / "table.md").write_text("\n".join(lines_md) + "\n")
    print("\n".join(lines_md))


if __name__ == "__main__":
    main()
