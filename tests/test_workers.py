"""``python -m service --workers 2``: a listening socket per worker (``service.workers``). Connections opened as
soon as the port answers spread over both workers, and a worker that dies is replaced."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx

from .servers import running


def _workers(supervisor: int) -> list[int]:
    """The supervisor's child processes (the workers; spawn's resource tracker too, which holds no sockets)."""
    children = []
    for task in Path(f"/proc/{supervisor}/task").iterdir():
        children += [int(c) for c in (task / "children").read_text().split()]
    return children


def _established(pid: int, port: int) -> int:
    """How many established TCP connections on local ``port`` process ``pid`` holds open."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    count = 0
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "01" and int(f[1].rsplit(":", 1)[1], 16) == port and f[9] in inodes:  # 01: ESTABLISHED
                count += 1
    return count


def test_connections_opened_when_the_port_answers_reach_both_workers(tmp_path: Path) -> None:
    """The first worker up used to get every connection opened before the second was (32 : 0 in two of three
    starts, wrk's 32 keep-alive connections): the workers now start listening together, each on its own socket."""
    with running(tmp_path, workers=2) as server:
        clients = [httpx.Client(base_url=server.url, timeout=30) for _ in range(24)]
        try:
            for c in clients:
                assert c.get("/healthz").status_code == 200  # each keeps its connection open
            held = {pid: _established(pid, server.port) for pid in _workers(server.proc.pid)}
        finally:
            for c in clients:
                c.close()
    busy = sorted(n for n in held.values() if n)
    assert sum(busy) == 24 and len(busy) == 2, held  # all 24 on one worker: a chance of 2 in 16 million


def test_a_killed_worker_is_replaced_and_the_port_keeps_answering(tmp_path: Path) -> None:
    with running(tmp_path, workers=2) as server:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert c.get("/healthz").status_code == 200
            victim = next(pid for pid in _workers(server.proc.pid) if _is_worker(pid))
            os.kill(victim, signal.SIGKILL)
            deadline = time.monotonic() + 240
            while time.monotonic() < deadline:
                now = {pid for pid in _workers(server.proc.pid) if _is_worker(pid)}
                if len(now) == 2 and victim not in now:
                    break
                time.sleep(0.5)
            assert victim not in now and len(now) == 2
        for _ in range(20):  # fresh connections: each lands on either worker, the new one included
            assert httpx.get(f"{server.url}/readyz", timeout=60).status_code == 200


def _is_worker(pid: int) -> bool:
    """A worker, not spawn's resource tracker: its command line runs multiprocessing.spawn's main."""
    cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    return any(b"spawn_main" in part for part in cmdline)
