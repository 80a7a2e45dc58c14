"""Who answers ``POST /v1/plan``, and how good the answer is against the grid optimum of the same objective.

    python benchmarks/fallback_planner.py [--domains prisoner_escape,narco_interdiction] [--requests 1000]

Per domain, two request sets, sent one at a time to the service in process (``planner: auto``, the default):
- in distribution: the start and three hideouts of episode seeds 9,000,001 onward (the simulator's resets, as the
  diffusion planner's training conditions were drawn; no seed of this range was ever used to choose anything);
- uniform: a start and one to three hideouts drawn uniformly over free space (clear of obstacles and land by the
  planner's clearance), seeded per request.

For every answer: the planner that answered and why; the objective the service ranks by (on the default costmap, the
shipped hazard's: expected detections plus the time price, ``Hazard.objective``) of the returned path over the grid
optimum, which is the classical planner run on the hazard's own pixels (no pooling) to the same hideouts, measured
the same way; and the service's latency (``timings.total_ms``) and the classical route's share
(``timings.classical_ms``). Writes ``benchmarks/results/who_answers/{summary.json,table.md}``
(``fallback_planner/`` holds the runs on the paper costmap, before the hazard).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from models.costmap_planner import plan_on_grid  # noqa: E402
from models.dataset import episode_conditions  # noqa: E402
from models.planners import ALIASES  # noqa: E402
from sim.domains import get_domain  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "who_answers"  # fallback_planner/: the runs on the paper costmap, before


def uniform_requests(domain: str, n: int, clear: object, seed0: int = 7_000_000) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` requests with every point uniform over free space (``clear``: a point -> bool)."""
    cfg = get_domain(domain)
    out = []
    for i in range(n):
        rng = np.random.default_rng(seed0 + i)
        pts = []
        while len(pts) < 1 + int(rng.integers(1, 4)):
            p = rng.uniform((0, 0), (cfg.width - 1, cfg.height - 1)).round()
            if clear(p):  # type: ignore[operator]
                pts.append(p)
        out.append((pts[0], np.array(pts[1:])))
    return out


def kind(reason: str | None) -> str:
    if reason is None:
        return "diffusion"
    for key, label in (("training distribution", "outside training"), ("cheaper", "cheaper route"),
                       ("no sampled", "no valid sample"), ("no valid", "no valid sample")):
        if key in reason:
            return label
    return "other"


def run(domain: str, n: int) -> dict:
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.config import Settings

    rows = {}
    with tempfile.TemporaryDirectory() as tmp, TestClient(create_app(Settings(data_dir=Path(tmp)))) as client:
        dom = client.app.state.services.served.domain(domain)  # type: ignore[attr-defined]
        geometry = dom.planner.geometry
        hazard = dom.hazard
        assert hazard is not None, f"{domain} serves no hazard"
        surface = hazard.route_surface(geometry)  # no cache: each optimum searched afresh

        def clear(p: np.ndarray) -> bool:
            return bool(geometry.clearance(np.repeat(p[None, None], 2, axis=1))[0] > 0)

        starts, hideouts, _ = episode_conditions(get_domain(domain), np.arange(9_000_001, 9_000_001 + n))
        sets = {"in distribution": list(zip(starts, hideouts, strict=True)),
                "uniform": uniform_requests(domain, n, clear)}
        for name, requests in sets.items():
            recs = []
            for i, (s, h) in enumerate(tqdm(requests, desc=f"{domain} {name}", unit="plan")):
                body = {"domain": domain, "start": s.tolist(), "hideouts": h.tolist(), "seed": i}
                r = client.post("/v1/plan", json=body)
                optimum = plan_on_grid(surface.per_cell, surface.blocked, surface.resolution, s, h,
                                       dom.planner.num_waypoints, surface.price, factor=1)
                best_opt = (float(hazard.objective(optimum.paths[optimum.reached])[0].min())
                            if optimum.reached.any() else np.nan)
                if r.status_code != 200:
                    recs.append({"status": r.status_code, "code": r.json()["error"]["code"]})
                    continue
                plan = r.json()
                wp = np.array(plan["best"]["waypoints"])[None]
                recs.append({"status": 200, "planner": ALIASES.get(plan["planner"], plan["planner"]),
                             "why": kind(plan["reason"]), "ratio": float(hazard.objective(wp)[0][0]) / best_opt,
                             "total_ms": plan["timings"]["total_ms"],
                             "classical_ms": plan["timings"]["classical_ms"]})
            rows[name] = recs
    return rows


def summarise(recs: list[dict]) -> dict:
    ok = [r for r in recs if r["status"] == 200]
    out: dict = {"requests": len(recs), "answered": len(ok),
                 "errors": sorted({r["code"] for r in recs if r["status"] != 200})}
    for planner in ("diffusion", "classical"):
        mine = [r for r in ok if r["planner"] == planner]
        out[planner] = {"share": len(mine) / max(len(recs), 1)}
        if mine:
            ms = np.array([r["total_ms"] for r in mine])
            out[planner].update({"p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
                                 "classical_p50_ms": float(np.median([r["classical_ms"] for r in mine]))})
    why: dict[str, int] = {}
    for r in ok:
        why[r["why"]] = why.get(r["why"], 0) + 1
    out["why"] = why
    ratio = np.array([r["ratio"] for r in ok])
    # No grid optimum: the full-resolution search cannot leave a start (or reach a hideout) that lies within the
    # blocked margin on every side, where the pooled search the service runs still can. Counted, not averaged.
    out["no_grid_optimum"] = int((~np.isfinite(ratio)).sum())
    ratio = ratio[np.isfinite(ratio)]
    out["ratio"] = {"median": float(np.median(ratio)), "p95": float(np.percentile(ratio, 95)),
                    "max": float(ratio.max()), "min": float(ratio.min())}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--domains", default="prisoner_escape,narco_interdiction")
    ap.add_argument("--requests", type=int, default=1000, help="per request set and domain")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    t0 = time.time()
    summary = {"command": "python benchmarks/fallback_planner.py" + (f" --requests {a.requests}" if a.requests != 1000
                                                                      else ""),
               "objective": "the shipped hazard's (expected detections + the time price)", "domains": {}}
    lines = ["| domain | requests | diffusion answers | classical answers (why) | no valid path | ratio median |"
             " ratio p95 | ratio max | diffusion p50 ms | classical p50 ms | classical p95 ms |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for domain in a.domains.split(","):
        for name, recs in run(domain, a.requests).items():
            s = summarise(recs)
            summary["domains"].setdefault(domain, {})[name] = s
            why = ", ".join(f"{k} {v}" for k, v in sorted(s["why"].items()) if k != "diffusion")
            d, f = s["diffusion"], s["classical"]
            lost = s["requests"] - s["answered"]
            lines.append(f"| {domain} | {name} ({s['requests']}) | {d['share']:.2f} | {f['share']:.2f} ({why}) | "
                         f"{lost} | "
                         f"{s['ratio']['median']:.3f} | {s['ratio']['p95']:.3f} | {s['ratio']['max']:.3f} | "
                         f"{d.get('p50_ms', float('nan')):.1f} | {f.get('p50_ms', float('nan')):.1f} | "
                         f"{f.get('p95_ms', float('nan')):.1f} |")
    summary["seconds"] = round(time.time() - t0, 1)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    table = "\n".join(lines) + "\n"
    (a.out / "table.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
