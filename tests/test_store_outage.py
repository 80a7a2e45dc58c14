"""A PostgreSQL outage under load, as a fault test: the database is stopped (immediate: connections cut) while
clients plan and write zones, then started again.

- ``/healthz`` never touches the store, and the event loop never waits on it: every probe answers fast, throughout.
- ``/readyz`` answers within its deadline (0.8 s) whatever the store does: 503 during the outage, 200 after.
- A write during the outage is a 503 ``store_unavailable`` with ``Retry-After`` within the acquire time-out (1 s),
  not after the pool's 30 s.
- The service is ready again within 5 s of the database's return, however long the outage was.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from deploy.local import LocalPostgres

from .servers import running
from .service.common import DEFAULT, PLAN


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
    zone = {"zones": [{"shape": "circle", "center": [900, 900], "radius": 40}]}
    with httpx.Client(base_url=base, timeout=30) as c:
        k = 0
        while not stop.is_set():
            for method, path, body in (("POST", "/v1/plan", {**PLAN, "num_samples": 5, "seed": k}),
                                       ("PUT", f"/v1/costmaps/{DEFAULT}/zones", zone)):
                t0 = time.monotonic()
                try:
                    r = c.request(method, path, json=body)
                    status, retry = r.status_code, r.headers.get("retry-after", "")
                except httpx.TransportError:
                    status, retry = 0, ""
                out.append((t0, time.monotonic() - t0, status, retry))
            k += 1


@pytest.mark.parametrize("outage_s", [pytest.param(10, id="10s"), pytest.param(120, id="120s",
                                                                                 marks=pytest.mark.slow)])
def test_a_database_outage_under_load_never_freezes_the_replica(tmp_path: Path, outage_s: float) -> None:
    pg = LocalPostgres().start()
    try:
        with running(tmp_path / "data", DRP_STORE_URL=pg.url) as server:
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
            deadline = back + 30
            while time.monotonic() < deadline and not any(t > back and s == 200 for t, _, s in ready):
                time.sleep(0.1)
            time.sleep(1)
            stop.set()
            for t in threads:
                t.join()
    finally:
        pg.stop()
    during = [(lat, s) for t, lat, s in health if down <= t <= back]
    assert during and all(s == 200 for _, s in during)
    assert np.percentile([lat for lat, _ in during], 99) <= 0.1, max(lat for lat, _ in during)  # the loop is free
    assert all(lat <= 1.0 for t, lat, _ in ready)  # every readiness probe within its deadline
    assert any(s == 503 for t, _, s in ready if down + 1 <= t <= back)  # the outage showed
    first_ready = min(t for t, _, s in ready if t > back and s == 200)
    assert first_ready - back <= 5.0  # ready again within 5 s of the database's return
    failed = [(lat, s, retry) for t, lat, s, retry in writes if down + 1 <= t <= back - 1 and s != 200]
    assert failed and all(s == 503 and retry for _, s, retry in failed)  # refused with Retry-After, none dropped
    assert max(lat for lat, _, _ in failed) <= 2.0  # within the acquire time-out, not the pool's 30 s
    assert any(s == 200 for t, _, s, _ in writes if t > first_ready)  # and writes succeed again
