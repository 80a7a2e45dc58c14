"""Plan latency in-process, as a client of the app sees it (FastAPI's TestClient, one worker, SQLite).

    python benchmarks/plan_latency.py [--plans 150] [--out FILE]

Per domain (Prisoner; Narco), ``--plans`` requests back to back after 10 to warm up, each another seed: the
default request of the docs (3 hideouts, the service's default samples, ``planner: auto``) with and without an
impassable zone on the way; then ``--plans`` requests with the start and hideouts of episode seeds 9,000,001 onward
(the simulator's draws: the classical route is new for each), where the answer's ``timings.classical_ms`` is
reported too. Prints p50 and p90 in ms with the CPU and the commit; run it at two commits back to back to compare
them (the file has no imports of the project's that a commit before it lacks).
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

REQUESTS = {
    "prisoner_escape": {"start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
                        "zone": {"shape": "circle", "center": [1300, 1700], "radius": 60, "impassable": True}},
    "narco_interdiction": {"start": [7000, 2500], "hideouts": [[1500, 800], [2600, 2900], [800, 2200]],
                           "zone": {"shape": "circle", "center": [4500, 2000], "radius": 120, "impassable": True}},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plans", type=int, default=150)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    rows = []
    with tempfile.TemporaryDirectory() as tmp, TestClient(create_app(Settings(data_dir=Path(tmp)))) as client:
        for domain, spec in REQUESTS.items():
            for zoned in (False, True):
                cid = f"{domain}-default"
                zones = [{**spec["zone"], "id": "bench"}] if zoned else []
                assert client.put(f"/v1/costmaps/{cid}/zones", json={"zones": zones}).status_code == 200
                times = []
                for i in range(args.plans + 10):
                    body = {"domain": domain, "start": spec["start"], "hideouts": spec["hideouts"], "seed": i}
                    t0 = time.perf_counter()
                    r = client.post("/v1/plan", json=body)
                    if i >= 10:
                        times.append((time.perf_counter() - t0) * 1e3)
                    assert r.status_code in (200, 422), r.text
                rows.append({"domain": domain, "zone": zoned, "p50_ms": round(float(np.percentile(times, 50)), 2),
                             "p90_ms": round(float(np.percentile(times, 90)), 2)})
                print(rows[-1], flush=True)
            engine = BatchedEngine(get_domain(domain), args.plans + 10)
            engine.reset(seeds=np.arange(9_000_001, 9_000_011 + args.plans))
            times, classical = [], []
            for i in range(args.plans + 10):
                body = {"domain": domain, "start": engine.state.evader_pos[i].tolist(),
                        "hideouts": engine.state.hideouts[i].tolist(), "seed": i}
                t0 = time.perf_counter()
                r = client.post("/v1/plan", json=body)
                if i >= 10:
                    times.append((time.perf_counter() - t0) * 1e3)
                    if r.status_code == 200:
                        classical.append(r.json()["timings"]["classical_ms"])
                assert r.status_code in (200, 422), r.text
            rows.append({"domain": domain, "zone": "random requests",
                         "p50_ms": round(float(np.percentile(times, 50)), 2),
                         "p90_ms": round(float(np.percentile(times, 90)), 2),
                         "classical_p50_ms": round(float(np.percentile(classical, 50)), 3),
                         "classical_p90_ms": round(float(np.percentile(classical, 90)), 3)})
            print(rows[-1], flush=True)
    result = {"cpu": cpu_model(), "commit": commit, "plans": args.plans, "rows": rows}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
