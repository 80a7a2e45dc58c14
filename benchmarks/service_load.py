"""Load on loopback: plans with 1, 8 and 32 concurrent clients and served steps over 32 episodes, batching on/off.

    python benchmarks/service_load.py [--seconds 8]

Starts the service (``python -m service``) in a subprocess on a free port for each setting, drives it with asyncio
httpx clients for a fixed time per row, and prints throughput, p50 and p99. The load generator shares the 2 cores
with the server, as a co-located client would.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

import sim

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from deploy.local import ServiceProcess

PLAN = {"domain": "prisoner_escape", "hideouts": [[323, 1623], [376, 1190], [909, 510]], "num_samples": 50}


def start_server(batching: bool) -> ServiceProcess:
    server = ServiceProcess(Path(tempfile.mkdtemp(prefix="drp-load-")), DRP_BATCHING=str(batching).lower())
    server.wait_ready()
    return server


async def plan_load(url: str, clients: int, seconds: float) -> list[float]:
    latencies: list[float] = []
    stop = time.perf_counter() + seconds

    async def worker(k: int) -> None:
        async with httpx.AsyncClient(base_url=url, timeout=30) as c:
            i = 0
            while time.perf_counter() < stop:
                body = {**PLAN, "start": [2300 - k, 2200 - (i % 50)], "seed": k * 100_000 + i}
                t0 = time.perf_counter()
                r = await c.post("/v1/plan", json=body)
                r.raise_for_status()
                latencies.append(time.perf_counter() - t0)
                i += 1

    await asyncio.gather(*[worker(k) for k in range(clients)])
    return latencies


async def step_load(url: str, episodes: int, seconds: float) -> list[float]:
    env = sim.make("prisoner_escape")
    obs, info = env.reset(seed=1)
    start = info["evader_position"]
    path = np.stack([np.linspace(start[0], 323, 10), np.linspace(start[1], 1623, 10)], axis=1).round().tolist()
    latencies: list[float] = []
    stop = time.perf_counter() + seconds

    async def worker() -> None:
        async with httpx.AsyncClient(base_url=url, timeout=30) as c:
            r = await c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path})
            eid = r.json()["episode_id"]
            body = {"observation": obs.tolist()}
            while time.perf_counter() < stop:
                t0 = time.perf_counter()
                (await c.post(f"/v1/episodes/{eid}/step", json=body)).raise_for_status()
                latencies.append(time.perf_counter() - t0)

    await asyncio.gather(*[worker() for _ in range(episodes)])
    return latencies


def row(name: str, lat: list[float], seconds: float) -> str:
    ms = np.array(lat) * 1e3
    return f"| {name} | {len(lat) / seconds:,.0f} | {np.percentile(ms, 50):.1f} | {np.percentile(ms, 99):.1f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()
    print("| load | per second | p50 ms | p99 ms |")
    print("|---|---|---|---|")
    for batching in (True, False):
        server = start_server(batching)
        url = server.url
        try:
            tag = "batching on" if batching else "batching off"
            asyncio.run(plan_load(url, 4, 2.0))  # warm-up
            for clients in (1, 8, 32):
                lat = asyncio.run(plan_load(url, clients, args.seconds))
                print(row(f"plans (50 candidates), {clients} client(s), {tag}", lat, args.seconds), flush=True)
            lat = asyncio.run(step_load(url, 32, args.seconds))
            print(row(f"steps, 32 concurrent episodes, {tag}", lat, args.seconds), flush=True)
        finally:
            server.stop()


if __name__ == "__main__":
    main()
