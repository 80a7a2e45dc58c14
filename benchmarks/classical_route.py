"""The classical route alone: ``models.costmap_planner.plan_on_grid`` on the shipped hazards, as the service runs it.

    python benchmarks/classical_route.py [--requests 250] [--save FILE] [--compare FILE]

Per paper domain, ``--requests`` requests with the start and hideouts of episode seeds 9,000,001 onward (the
simulator's draws), then as many with a start and one to three hideouts uniform over free space (seeded per
request), on the shipped hazard's surface (``Hazard.route_surface``) with a search cache kept across requests, as a
served grid keeps one; every hideout's search is made once first, so that the times are the straightening's and the
route's own. Prints p50 and p90 per request in ms, with the CPU and the commit. ``--save`` writes every route's
waypoints; ``--compare`` reads such a file (from another commit: run this file there with its ``PYTHONPATH``) and
says whether every route is the same, bit for bit. Writes ``benchmarks/results/classical_route/<commit>.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from models import costmap_planner
from models.hazard import load_hazard
from models.learned_methods import shipped_planner
from sim.domains import get_domain
from sim.engine import BatchedEngine
from sim.machine import cpu_model

OUT = Path(__file__).resolve().parent / "results" / "classical_route"
DOMAINS = ("prisoner_escape", "narco_interdiction")


class KeptSearches(dict):
    """Every search and jump kept (the service bounds its cache; here nothing is evicted)."""

    def get(self, key: str) -> Any:  # type: ignore[override]
        return dict.get(self, key)

    def put(self, key: str, value: Any, nbytes: int) -> None:
        self[key] = value


def requests(domain: str, n: int, clear: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    engine = BatchedEngine(get_domain(domain), n)
    engine.reset(seeds=np.arange(9_000_001, 9_000_001 + n))
    out = [(engine.state.evader_pos[i].copy(), engine.state.hideouts[i].copy()) for i in range(n)]
    cfg = get_domain(domain)
    for i in range(n):
        rng = np.random.default_rng(7_000_000 + i)
        pts: list[np.ndarray] = []
        while len(pts) < 1 + int(rng.integers(1, 4)):
            p = rng.uniform((0, 0), (cfg.width - 1, cfg.height - 1)).round()
            if clear(p):
                pts.append(p)
        out.append((pts[0], np.array(pts[1:])))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--requests", type=int, default=250)
    parser.add_argument("--save", type=Path, default=None)
    parser.add_argument("--compare", type=Path, default=None)
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=Path(costmap_planner.__file__).parent).stdout.strip()
    rows, routes = [], {}
    for domain in DOMAINS:
        planner = shipped_planner(get_domain(domain).model_domain)
        geometry = planner.geometry
        surface = load_hazard(domain)[0].route_surface(geometry, KeptSearches())

        def clear(p: np.ndarray, geometry: Any = geometry) -> bool:
            return bool(geometry.clearance(np.repeat(p[None, None], 2, axis=1))[0] > 0)

        asked = requests(domain, args.requests, clear)

        def route(start: np.ndarray, hideouts: np.ndarray, s: Any = surface, w: int = planner.num_waypoints) -> Any:
            return costmap_planner.plan_on_grid(s.per_cell, s.blocked, s.resolution, start, hideouts, w, s.price,
                                                cache=s.cache)

        for start, hideouts in asked:  # the searches from every hideout, made once (and the kernels compiled)
            route(start, hideouts)
        surface.cache.clear()
        for start, hideouts in asked:
            for h in hideouts:
                route(start, h[None])  # searches only: the straightening's jumps are what is measured, so
        for key in [k for k in surface.cache if k.startswith("jumps/")]:  # they start empty
            del surface.cache[key]
        for name, part in (("in distribution", asked[:args.requests]), ("uniform", asked[args.requests:])):
            times, paths = [], []
            for start, hideouts in part:
                t0 = time.perf_counter()
                got = route(start, hideouts)
                times.append((time.perf_counter() - t0) * 1e3)
                paths.append(got.paths)
            ms = np.array(times)
            rows.append({"domain": domain, "requests": name, "p50_ms": round(float(np.median(ms)), 3),
                         "p90_ms": round(float(np.percentile(ms, 90)), 3), "mean_ms": round(float(ms.mean()), 3)})
            routes[f"{domain}/{name}"] = np.concatenate([p.reshape(-1, 2) for p in paths])
            print(rows[-1], flush=True)
    result: dict[str, Any] = {"cpu": cpu_model(), "commit": commit, "rows": rows,
                              "command": f"python benchmarks/classical_route.py --requests {args.requests}"}
    if args.save:
        np.savez(args.save, **routes)
    if args.compare:
        before = np.load(args.compare)
        result["same_routes_as"] = {k: bool(np.array_equal(before[k], routes[k], equal_nan=True)) for k in routes}
        print("the same routes, bit for bit:", result["same_routes_as"])
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{commit}.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
