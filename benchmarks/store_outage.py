"""A PostgreSQL outage under load: what a replica answers while its database is stopped, and how soon it is ready
after the database returns.

    python benchmarks/store_outage.py [--outage 10] [--outage 120] [--out benchmarks/results/store_outage]

One replica (``python -m service``, one worker) on a throwaway PostgreSQL (``deploy.local``); a client plans and
replaces zones in a loop, a prober asks ``/healthz`` every 50 ms and ``/readyz`` every 200 ms. After 2 s the database
is stopped (immediate: connections cut), started again after ``--outage`` seconds, and the run goes on until the
replica is ready again. Writes ``outage_<seconds>s.json`` (with the CPU) per outage.
``tests/service/test_store_outage.py`` runs the same scenario and asserts the goals.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from deploy.local import LocalPostgres, ServiceProcess
from sim.machine import cpu_model

PLAN = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "num_samples": 5}
ZONES = {"zones": [{"shape": "circle", "center": [900, 900], "radius": 40}]}


def _probe(url: str, stop: threading.Event, out: list[tuple[float, float, int]], every: float) -> None:
    with httpx.Client(timeout=10) as c:
        while not stop.is_set():
            t0 = time.monotonic()
            try:
                status = c.get(url).status_code
            except httpx.TransportError:
                status = 0
            out.append((t0, time.monotonic() - t0, status))
            time.sleep(every)


def _load(base: str, stop: threading.Event, out: list[tuple[float, float, int, str]]) -> None:
    with httpx.Client(base_url=base, timeout=30) as c:
        k = 0
        while not stop.is_set():
            for method, path, body in (("POST", "/v1/plan", {**PLAN, "seed": k}),
                                       ("PUT", "/v1/costmaps/prisoner_escape-default/zones", ZONES)):
                t0 = time.monotonic()
                try:
                    r = c.request(method, path, json=body)
                    status, retry = r.status_code, r.headers.get("retry-after", "")
                except httpx.TransportError:
                    status, retry = 0, ""
                out.append((t0, time.monotonic() - t0, status, retry))
            k += 1


def outage(outage_s: float, data_dir: Path) -> dict[str, Any]:
    """Run the scenario; every probe and write with its time, and the summary figures."""
    pg = LocalPostgres().start()
    try:
        server = ServiceProcess(data_dir, 1, DRP_STORE_URL=pg.url)
        try:
            server.wait_ready()
            stop = threading.Event()
            health: list[tuple[float, float, int]] = []
            ready: list[tuple[float, float, int]] = []
            writes: list[tuple[float, float, int, str]] = []
            threads = [threading.Thread(target=_probe, args=(server.url + "/healthz", stop, health, 0.05)),
                       threading.Thread(target=_probe, args=(server.url + "/readyz", stop, ready, 0.2)),
                       threading.Thread(target=_load, args=(server.url, stop, writes))]
            for t in threads:
                t.start()
            time.sleep(2)
            down = time.monotonic()
            pg.halt()
            time.sleep(outage_s)
            pg.resume()
            back = time.monotonic()
            deadline = back + 60
            while time.monotonic() < deadline and not any(t > back and s == 200 for t, _, s in ready):
                time.sleep(0.1)
            time.sleep(1)
            stop.set()
            for t in threads:
                t.join()
        finally:
            server.stop()
    finally:
        pg.stop()
    during = [(lat, s) for t, lat, s in health if down <= t <= back]
    refused = [(lat, s, retry) for t, lat, s, retry in writes if down + 1 <= t <= back - 1 and s != 200]
    first_ready = min((t for t, _, s in ready if t > back and s == 200), default=float("inf"))
    return {
        "outage_s": outage_s, "down": down, "back": back, "health": health, "ready": ready, "writes": writes,
        "summary": {
            "healthz_probes_during": len(during),
            "healthz_all_200": all(s == 200 for _, s in during),
            "healthz_p99_ms": round(float(np.percentile([lat for lat, _ in during], 99)) * 1e3, 1) if during else None,
            "healthz_max_ms": round(max((lat for lat, _ in during), default=0.0) * 1e3, 1),
            "readyz_max_ms": round(max((lat for _, lat, _ in ready), default=0.0) * 1e3, 1),
            "readyz_503_during": sum(s == 503 for t, _, s in ready if down + 1 <= t <= back),
            "ready_after_return_s": round(first_ready - back, 2),
            "writes_refused_during": len(refused),
            "refused_all_503_with_retry_after": all(s == 503 and retry for _, s, retry in refused),
            "refused_max_ms": round(max((lat for lat, _, _ in refused), default=0.0) * 1e3, 1),
            "writes_ok_after": sum(s == 200 for t, _, s, _ in writes if t > first_ready),
        }}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--outage", type=float, action="append", help="seconds (repeatable; default 10 and 120)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/store_outage"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for seconds in args.outage or [10.0, 120.0]:
        with tempfile.TemporaryDirectory() as tmp:
            run = outage(seconds, Path(tmp))
        result = {"cpu": cpu_model(), "command": f"python benchmarks/store_outage.py --outage {seconds:g}",
                  **run["summary"]}
        (args.out / f"outage_{seconds:g}s.json").write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps(result))


if __name__ == "__main__":
    main()
