"""``python -m service --workers 2``: a listening socket per worker (``service.workers``). Connections opened as
soon as the port answers spread over both workers, and a worker that dies is replaced."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from deploy.local import ROOT, free_port

from ..servers import running


def test_connections_opened_when_the_port_answers_reach_both_workers(tmp_path: Path) -> None:
    """The first worker up used to get every connection opened before the second was (under uvicorn's shared
    socket; `benchmarks/worker_spread.py`): the workers now start listening together, each on its own socket."""
    with running(tmp_path, workers=2) as server:
        clients = [httpx.Client(base_url=server.url, timeout=30) for _ in range(24)]
        try:
            for c in clients:
                assert c.get("/healthz").status_code == 200  # each keeps its connection open
            held = server.connections()
        finally:
            for c in clients:
                c.close()
    assert len(held) == 2 and sum(held.values()) == 24 and min(held.values()) > 0, held
    # (all 24 on one worker by the kernel's hash alone: a chance of 2 in 16 million)


def test_a_killed_worker_is_replaced_and_the_port_keeps_answering(tmp_path: Path) -> None:
    with running(tmp_path, workers=2) as server:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert c.get("/healthz").status_code == 200
            victim = server.workers()[0]
            os.kill(victim, signal.SIGKILL)
            deadline = time.monotonic() + 240
            while time.monotonic() < deadline:
                now = server.workers()
                if len(now) == 2 and victim not in now:
                    break
                time.sleep(0.5)
            assert victim not in now and len(now) == 2
        for _ in range(20):  # fresh connections: each lands on either worker, the new one included
            assert httpx.get(f"{server.url}/readyz", timeout=60).status_code == 200


def test_workers_that_cannot_start_stop_the_service_instead_of_restarting_forever(tmp_path: Path) -> None:
    """A setting that every worker fails on (a domain nobody serves; the supervisor itself does not load models):
    after more than five restarts within a minute the service exits with an error, naming why."""
    env = {**os.environ, "DRP_DATA_DIR": str(tmp_path), "DRP_DOMAINS": '["no_such_domain"]'}
    done = subprocess.run([sys.executable, "-m", "service", "--workers", "2", "--port", str(free_port())], env=env,
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    assert "unknown domain 'no_such_domain'" in done.stderr
    assert any(" within 60 s " in line and line.endswith("stopping") for line in done.stderr.splitlines())
