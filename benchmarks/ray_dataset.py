"""The fit's RRT* dataset stage on Ray: 1 and 2 workers of a local cluster, beside the local engine, and what N
machines would take from the per-shard cost.

    python benchmarks/ray_dataset.py [--world worlds/valley.toml] [--paths 2000] [--shard 20] [--repeats 2]

Each run builds the same dataset (``models.dataset.build`` of ``--paths`` paths in shards of ``--shard``) into a
fresh folder on a fresh cluster of 1 or 2 CPUs (``deploy.local.LocalRayCluster``); the time is the build's, from
its first task to its file (the cluster's start is not in it; a worker's first task is: its imports and numba's
cache). Every run's file must be byte for byte the first one's. The issue's goal: 2 workers at least 1.7x 1 worker
on 2 cores. Writes ``benchmarks/results/ray_dataset/{table.md,summary.json}``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from deploy.local import LocalRayCluster
from models import dataset
from models.task_engines import LocalEngine, RayEngine
from sim.machine import cpu_model

OUT = Path(__file__).resolve().parent / "results" / "ray_dataset"


def timed_build(world: str, paths: int, shard: int, engine: object) -> tuple[float, bytes]:
    out = Path(tempfile.mkdtemp(prefix="raybench"))
    try:
        t0 = time.perf_counter()
        target = dataset.build(world, paths - paths // 10, paths // 10, out, workers=2, shard=shard,
                               engine=engine)  # type: ignore[arg-type]
        return time.perf_counter() - t0, target.read_bytes()
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world", default="worlds/valley.toml")
    p.add_argument("--paths", type=int, default=2000)
    p.add_argument("--shard", type=int, default=20)
    p.add_argument("--repeats", type=int, default=2)
    a = p.parse_args()

    rows: list[dict] = []
    reference: bytes | None = None
    for label, make in (("local, 1 process", lambda: (None, LocalEngine(1))),
                        ("local, 2 processes", lambda: (None, LocalEngine(2))),
                        ("ray, 1 worker", lambda: (LocalRayCluster(1), None)),
                        ("ray, 2 workers", lambda: (LocalRayCluster(2), None))):
        times = []
        for _ in range(a.repeats):
            cluster, engine = make()
            try:
                if cluster is not None:
                    engine = RayEngine(cluster.address)
                seconds, data = timed_build(a.world, a.paths, a.shard, engine)
            finally:
                if cluster is not None:
                    cluster.stop()  # ray.shutdown() first, then the cluster's processes
            reference = reference or data
            assert data == reference, f"{label}: not the same dataset bytes"
            times.append(seconds)
        rows.append({"engine": label, "seconds": times, "best": min(times)})
        print(f"{label}: {', '.join(f'{t:.1f}' for t in times)} s", flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    if subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                      text=True).stdout.strip():
        commit += " with uncommitted changes"
    by = {r["engine"]: r["best"] for r in rows}
    shards = math.ceil(a.paths / a.shard)
    shard_s = by["ray, 1 worker"] / shards  # one worker runs every shard in turn
    lines = [f"# The RRT* dataset stage on Ray ({a.paths} paths of {a.world}, shards of {a.shard})", "",
             f"CPU: {cpu_model()}; commit {commit}; best of {a.repeats} runs each; every run's dataset byte for "
             "byte the same.", "",
             "| engine | seconds (each run) | best | speed-up over 1 |", "|---|---|---|---|"]
    for r in rows:
        base = by["ray, 1 worker"] if r["engine"].startswith("ray") else by["local, 1 process"]
        lines.append(f"| {r['engine']} | {', '.join(f'{t:.1f}' for t in r['seconds'])} | {r['best']:.1f} | "
                     f"{base / r['best']:.2f}x |")
    lines += ["", f"Per shard ({a.shard} paths) on one Ray worker: {shard_s:.2f} s. On paper, N machines of 2 cores "
              f"each (no start-up, no transfer): {shards} shards / (2N) rounds of {shard_s:.2f} s:", "",
              "| machines | workers | seconds |", "|---|---|---|"]
    for n in (1, 2, 4, 8, 16):
        lines.append(f"| {n} | {2 * n} | {math.ceil(shards / (2 * n)) * shard_s:.1f} |")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "table.md").write_text("\n".join(lines) + "\n")
    (OUT / "summary.json").write_text(json.dumps({"world": a.world, "paths": a.paths, "shard": a.shard,
                                                  "cpu": cpu_model(), "commit": commit, "rows": rows,
                                                  "shard_seconds": shard_s}, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
