"""Real server processes for the tests that need them: several workers, kill -9, slow sockets. They are
``deploy.local.ServiceProcess``es, the processes the replica tests and the benchmarks start too."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from deploy.local import ServiceProcess

MAKE_SERVE = ["make", "--no-print-directory", "serve"]


@contextlib.contextmanager
def running(data_dir: Path, workers: int = 1, make_serve: bool = False, **env: str) -> Iterator[ServiceProcess]:
    """A ready server, stopped on exit. ``make_serve``: started as the README says, ``make serve``, on the port
    given in DRP_PORT."""
    server = ServiceProcess(data_dir, workers, command=MAKE_SERVE if make_serve else None, **env)
    try:
        server.wait_ready()
        yield server
    finally:
        server.stop()
