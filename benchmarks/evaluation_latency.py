"""How long an evaluation of a plan takes to answer (``POST /v1/plans/{id}/evaluations``), in process.

    python benchmarks/evaluation_latency.py [--plans 5] [--episodes 100]

Per served paper domain: ``--plans`` plans (the start and hideouts of episode seeds 9,000,001 onward, the service's
default request otherwise), each evaluated with ``--episodes`` episodes from seeds of its own (cold: played), then
the same request again (answered from the store), then one evaluation of 1,000 episodes. Times are the client's,
from sending the POST to its 200 (``wait_s`` 60), with the evaluation's own ``elapsed_s``. The issue's goal: 100
episodes in at most 2 s on 2 cores. Writes ``benchmarks/results/evaluation_latency/{table.md,summary.json}``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings
from sim.domains import get_domain
from sim.engine import BatchedEngine
from sim.machine import cpu_model

OUT = Path(__file__).resolve().parent / "results" / "evaluation_latency"
DOMAINS = ("prisoner_escape", "narco_interdiction")


def timed(client: TestClient, plan_id: str, body: dict) -> tuple[float, dict]:
    t0 = time.perf_counter()
    r = client.post(f"/v1/plans/{plan_id}/evaluations", json={**body, "wait_s": 60})
    assert r.status_code == 200, r.text
    return time.perf_counter() - t0, r.json()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plans", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    rows = []
    with tempfile.TemporaryDirectory() as tmp, TestClient(create_app(Settings(data_dir=Path(tmp)))) as client:
        for domain in DOMAINS:
            engine = BatchedEngine(get_domain(domain), args.plans)
            engine.reset(seeds=np.arange(9_000_001, 9_000_001 + args.plans))
            cold, cached, elapsed, steps = [], [], [], []
            plan_ids = []
            for k in range(args.plans):
                body = {"domain": domain, "start": engine.state.evader_pos[k].tolist(),
                        "hideouts": engine.state.hideouts[k].tolist(), "seed": k}
                plan = client.post("/v1/plan", json=body).json()
                plan_ids.append(plan["plan_id"])
                request = {"episodes": args.episodes, "first_seed": 5_000_001 + 10_000 * k}
                if k == 0:
                    timed(client, plan["plan_id"], {**request, "first_seed": 1})  # warm: kernels, actor
                s, ev = timed(client, plan["plan_id"], request)
                cold.append(s)
                elapsed.append(ev["elapsed_s"])
                steps.append(sum(e["steps"] for e in ev["results"]))
                cached.append(timed(client, plan["plan_id"], request)[0])
            s_big, big = timed(client, plan_ids[0], {"episodes": 1000, "first_seed": 6_000_001})
            rows.append({"domain": domain, "plans": args.plans, "episodes": args.episodes,
                         "cold_p50_s": float(np.median(cold)), "cold_max_s": float(np.max(cold)),
                         "played_p50_s": float(np.median(elapsed)),
                         "steps_per_s": float(np.sum(steps) / np.sum(elapsed)),
                         "cached_p50_ms": float(np.median(cached) * 1e3),
                         "episodes_1000_s": s_big, "episodes_1000_played_s": big["elapsed_s"]})
            print(rows[-1], flush=True)
    result = {"cpu": cpu_model(), "commit": commit, "rows": rows,
              "command": f"python benchmarks/evaluation_latency.py --plans {args.plans} --episodes {args.episodes}"}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [f"Evaluations in process, {result['cpu']}, commit {commit} (`{result['command']}`):", "",
             f"| domain | {args.episodes} episodes: answer p50 / max (s) | played p50 (s) | episode steps/s | "
             "asked again p50 (ms) | 1,000 episodes (s) |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['domain']} | {r['cold_p50_s']:.2f} / {r['cold_max_s']:.2f} | {r['played_p50_s']:.2f} | "
                     f"{r['steps_per_s']:,.0f} | {r['cached_p50_ms']:.1f} | {r['episodes_1000_s']:.2f} |")
    (OUT / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
