"""3,000 hostile slow sockets against a two-worker server: does ``/healthz`` still answer fast, do plans succeed?

    python benchmarks/slow_sockets.py [--sockets 3000] [--addresses 30] [--seconds 60] [--defaults new|old]
                                      [--out benchmarks/results/slow_sockets]

A separate process opens ``--sockets`` connections from ``--addresses`` loopback source addresses (127.0.1.x: what
several attacking hosts look like to the server), each sending an unfinished request's headers one byte every 4 s,
and reopening at once whenever the server closes it. Meanwhile this process asks ``/healthz`` every 50 ms on a new
connection each time (as an orchestrator's probe does) and plans once a second from 127.0.0.1. ``--defaults old``
runs the server with the limits before the per-client cap (1,024 connections a worker, no per-client cap).
Writes ``<defaults>_<addresses>.json`` with the CPU, the probe latencies and the plans' outcomes.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import resource
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from deploy.local import ServiceProcess
from sim.machine import cpu_model

PLAN = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "num_samples": 10}
OLD_DEFAULTS = {"DRP_MAX_CONNECTIONS": "1024", "DRP_MAX_CONNECTIONS_PER_CLIENT": "0"}
TRICKLE = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 4000


def _more_files(n: int) -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < n:
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(n, hard), hard))


async def _hostile_socket(port: int, source: str, stop: float, counts: dict[str, int]) -> None:
    while time.monotonic() < stop:
        try:
            reader, writer = await asyncio.open_connection("127.0.0.1", port, local_addr=(source, 0))
        except OSError:
            counts["connect_failed"] += 1
            await asyncio.sleep(0.1)
            continue
        counts["open"] += 1
        counts["opened"] += 1
        try:
            for byte in TRICKLE:
                writer.write(bytes([byte]))
                await writer.drain()
                try:  # the server's answer (a 408, a 429) or its close ends this connection
                    if await asyncio.wait_for(reader.read(4096), 4.0) == b"":
                        break
                    counts["answered"] += 1
                    break
                except TimeoutError:
                    if time.monotonic() > stop:
                        break
        except (ConnectionError, OSError):
            pass
        finally:
            counts["open"] -= 1
            writer.close()


def hostile(port: int, sockets: int, addresses: int, seconds: float, report: Any) -> None:
    """The attacker's process: ``sockets`` slow connections spread over ``addresses`` source addresses."""
    _more_files(sockets + 512)
    counts = {"open": 0, "opened": 0, "answered": 0, "connect_failed": 0}
    peak = {"open": 0}

    async def main() -> None:
        stop = time.monotonic() + seconds
        tasks = []
        for k in range(sockets):
            source = f"127.0.1.{1 + k % addresses}"
            tasks.append(asyncio.create_task(_hostile_socket(port, source, stop, counts)))
            if k % 100 == 99:
                await asyncio.sleep(0.05)  # a ramp, so the listen backlog is not the limit
        while time.monotonic() < stop:
            peak["open"] = max(peak["open"], counts["open"])
            await asyncio.sleep(0.5)
        await asyncio.gather(*tasks, return_exceptions=True)

    asyncio.run(main())
    report.put({**counts, "peak_open": peak["open"]})


def probe_once(port: int) -> tuple[float, int]:
    t0 = time.perf_counter()
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            data = b""
            while True:
                chunk = s.recv(4096)
                if not chunk:
                    break
                data += chunk
        status = int(data.split(b" ", 2)[1]) if data.startswith(b"HTTP/1.1 ") else 0
    except OSError:
        status = 0
    return time.perf_counter() - t0, status


def planner(base: str, stop: threading.Event, out: list[tuple[float, int]]) -> None:
    with httpx.Client(base_url=base, timeout=30) as c:
        k = 0
        while not stop.is_set():
            t0 = time.perf_counter()
            try:
                status = c.post("/v1/plan", json={**PLAN, "seed": k}).status_code
            except httpx.TransportError:
                status = 0
            out.append((time.perf_counter() - t0, status))
            k += 1
            stop.wait(1.0)


def run(sockets: int, addresses: int, seconds: float, defaults: str) -> dict[str, Any]:
    _more_files(4096)
    env = OLD_DEFAULTS if defaults == "old" else {}
    with tempfile.TemporaryDirectory() as tmp:
        server = ServiceProcess(Path(tmp), workers=2, **env)
        try:
            server.wait_ready()
            baseline = [probe_once(server.port) for _ in range(40)]
            report: Any = multiprocessing.get_context("spawn").Queue()
            attacker = multiprocessing.get_context("spawn").Process(
                target=hostile, args=(server.port, sockets, addresses, seconds + 10, report))
            attacker.start()
            time.sleep(10)  # the ramp: every hostile socket open before the measurement starts
            stop = threading.Event()
            plans: list[tuple[float, int]] = []
            thread = threading.Thread(target=planner, args=(server.url, stop, plans))
            thread.start()
            probes = []
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                probes.append(probe_once(server.port))
                time.sleep(0.05)
            stop.set()
            thread.join()
            attacker.join(60)
            attack = report.get(timeout=30)
        finally:
            server.stop()
    lat = np.array([p[0] for p in probes]) * 1000
    base = np.array([p[0] for p in baseline]) * 1000
    return {
        "cpu": cpu_model(), "defaults": defaults, "sockets": sockets, "addresses": addresses, "seconds": seconds,
        "attack": attack,
        "healthz": {"probes": len(probes), "ok": sum(p[1] == 200 for p in probes),
                    "statuses": sorted({p[1] for p in probes}), "p50_ms": float(np.percentile(lat, 50)),
                    "p99_ms": float(np.percentile(lat, 99)), "max_ms": float(lat.max())},
        "healthz_quiet": {"p50_ms": float(np.percentile(base, 50)), "p99_ms": float(np.percentile(base, 99))},
        "plans": {"sent": len(plans), "ok": sum(p[1] == 200 for p in plans),
                  "statuses": sorted({p[1] for p in plans}),
                  "p50_ms": float(np.percentile([p[0] * 1000 for p in plans], 50)) if plans else None},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sockets", type=int, default=3000)
    p.add_argument("--addresses", type=int, default=30)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--defaults", choices=["new", "old"], default="new")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/slow_sockets"))
    a = p.parse_args()
    result = run(a.sockets, a.addresses, a.seconds, a.defaults)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / f"{a.defaults}_{a.addresses}.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
