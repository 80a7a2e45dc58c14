"""Several worker processes on one port, each with its own listening socket (``SO_REUSEPORT``).

Why not uvicorn's own workers: they share one listening socket, and the worker whose event loop wakes first
accepts every connection that is waiting. Clients that keep their connections open (wrk, the project's client, a
fleet of simulators) then often all land on one worker while the other idles: wrk's 32 connections went 32 : 0 in
2 of 4 starts (plans/s at one worker's rate; ``benchmarks/worker_spread.py``). With a socket per worker, the kernel
spreads the connections over the workers by a hash of their addresses, connection by connection.

A worker listens once its app has started, so the first worker to load would get every connection made before the
others are up. The first workers therefore wait for each other after start-up (a barrier) and begin listening
together: once the port answers, every worker answers. The supervisor restarts a worker that dies while the
service runs (as uvicorn's does; the new one waits for nobody, and the others stop waiting for the dead one), stops
the service with an error when workers keep dying (more than 5 restarts in a minute), and on SIGTERM or SIGINT
stops them all and waits for them. Where the platform has no ``SO_REUSEPORT`` the caller falls
back to uvicorn's shared socket.
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing
import signal
import socket
import sys
import threading
import time
from multiprocessing.process import BaseProcess
from typing import Any

import uvicorn

APP = "service.app:create_worker_app"
START_TIMEOUT_S = 600.0  # a worker that is not up by then is waited for no longer
MAX_RESTARTS, RESTART_WINDOW_S = 5, 60.0  # more restarts than this within the window: the service stops

_together: threading.Barrier | None = None  # in a worker: the barrier of the first start, if it is one of those


def available() -> bool:
    return hasattr(socket, "SO_REUSEPORT")


def _listening_socket(host: str, port: int) -> socket.socket:
    family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    sock.bind(address)
    sock.set_inheritable(True)
    return sock


async def started_together() -> None:
    """In a worker's start-up, after its app has started: wait until every first worker has too."""
    if _together is not None:
        # one failed or timed out: listen anyway (the supervisor restarts a worker that died)
        with contextlib.suppress(threading.BrokenBarrierError):
            await asyncio.to_thread(_together.wait, START_TIMEOUT_S)


def _worker(host: str, port: int, options: dict[str, Any], together: threading.Barrier | None) -> None:
    global _together
    _together = together
    config = uvicorn.Config(APP, factory=True, host=host, port=port, **options)
    uvicorn.Server(config).run(sockets=[_listening_socket(host, port)])


def serve(host: str, port: int, workers: int, **options: Any) -> None:
    """Run ``workers`` processes of the worker app on ``host:port`` until SIGTERM or SIGINT."""
    # Bound here first, not listening: a port in use fails now with one message, and the workers' binds join it
    reserved = _listening_socket(host, port)
    context = multiprocessing.get_context("spawn")  # a fresh interpreter each: no torch or numba state inherited
    stopping = False
    together = context.Barrier(workers)

    def start(first: bool = False) -> BaseProcess:
        args = (host, port, options, together if first else None)
        process = context.Process(target=_worker, args=args, name="drp-worker")
        process.start()
        return process

    def stop(signum: int, _frame: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    processes = [start(first=True) for _ in range(workers)]
    restarts: list[float] = []
    try:
        while not stopping:
            for k, process in enumerate(processes):
                if process.is_alive() or stopping:
                    continue
                # the others stop waiting for it (a worker that died before the barrier would hold them for
                # START_TIMEOUT_S); once they all passed it, this changes nothing
                together.abort()
                now = time.monotonic()
                restarts = [t for t in restarts if now - t < RESTART_WINDOW_S] + [now]
                if len(restarts) > MAX_RESTARTS:  # a worker that cannot run: say so and stop, not a crash loop
                    print(f"workers exited {len(restarts)} times within {RESTART_WINDOW_S:g} s (the last with code "
                          f"{process.exitcode}); stopping", file=sys.stderr, flush=True)
                    raise SystemExit(1)
                print(f"worker {process.pid} exited with code {process.exitcode}; starting another",
                      file=sys.stderr, flush=True)
                processes[k] = start()
            time.sleep(0.2)
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()  # SIGTERM: uvicorn finishes the requests in flight
        for process in processes:
            process.join(30)
            if process.is_alive():
                process.kill()
        reserved.close()
