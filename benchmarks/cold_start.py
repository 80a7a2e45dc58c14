"""How fast a fresh install answers: the server's start, its first plan and first step, a first vector batch.

    python benchmarks/cold_start.py [--cold] [--out benchmarks/results/cold_start]

Meant for a fresh clone right after ``make .venv/.installed`` (which runs ``python -m service.warm``). Measures, each
in a new process with a new store:
- ``python -m service`` (one worker): seconds from the process's start to the first 200 of ``/readyz``;
- the first ``POST /v1/plan`` (Prisoner, 30 samples) and the first ``POST /v1/episodes/{id}/step`` answered;
- ``sim.make_vec("prisoner_escape", num_envs=1024)``: its reset and first step, and the import before them.
``--cold`` points numba's cache and the terrain cache at empty folders, as before the install compiled anything:
what a first run cost before. Writes ``warm.json`` or ``cold.json`` with the CPU and the commit.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from deploy.local import ServiceProcess
from sim.machine import cpu_model

ROOT = Path(__file__).resolve().parent.parent
CACHE_VARIABLES = ("NUMBA_CACHE_DIR", "DRP_CACHE_DIR")  # what --cold points at empty folders
PLAN = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "seed": 0}
VECTOR = """
import time
t0 = time.perf_counter()
import numpy as np
import sim
imported = time.perf_counter()
env = sim.make_vec("prisoner_escape", num_envs=1024)
env.reset(seed=0)
reset = time.perf_counter()
env.step(np.zeros((1024, 2), dtype=np.float32))
stepped = time.perf_counter()
print(imported - t0, reset - imported, stepped - reset)
"""


def server_start(env: dict[str, str], data: Path) -> dict[str, float]:
    t0 = time.perf_counter()
    server = ServiceProcess(data, **{k: v for k, v in env.items() if k in CACHE_VARIABLES})
    try:
        server.wait_ready(timeout=600)  # /readyz polled every 0.2 s
        ready = time.perf_counter() - t0
        with httpx.Client(base_url=server.url, timeout=60) as c:
            t1 = time.perf_counter()
            plan = c.post("/v1/plan", json=PLAN)
            plan.raise_for_status()
            first_plan = time.perf_counter() - t1
            episode = c.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan.json()["plan_id"],
                                                   "seed": 0}).json()
            size = c.get("/v1/domains/prisoner_escape").json()["observation"]["size"]
            t2 = time.perf_counter()
            c.post(f"/v1/episodes/{episode['episode_id']}/step", json={"observation": [0.5] * size}).raise_for_status()
            first_step = time.perf_counter() - t2
    finally:
        server.stop()
    return {"ready_s": ready, "first_plan_ms": first_plan * 1000, "first_step_ms": first_step * 1000}


def vector_batch(env: dict[str, str]) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", VECTOR], cwd=ROOT, env=env, capture_output=True, text=True,
                         check=True, timeout=900)
    imported, reset, stepped = map(float, out.stdout.split())
    return {"import_s": imported, "reset_1024_s": reset, "first_step_1024_s": stepped}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cold", action="store_true", help="empty numba and terrain caches (the state before install "
                   "compiled anything)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "cold_start")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ)
        if a.cold:
            env.update(zip(CACHE_VARIABLES, (f"{tmp}/numba", f"{tmp}/cache"), strict=True))
        server = server_start(env, Path(tmp) / "data")
        vector = vector_batch(env)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    result = {"cpu": cpu_model(), "commit": commit, "caches": "empty" if a.cold else "as installed",
              "server": server, "vector": vector}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / ("cold.json" if a.cold else "warm.json")).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
