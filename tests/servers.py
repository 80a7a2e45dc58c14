"""Real server processes for the tests that need them: several workers, kill -9, slow sockets."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


ROOT = Path(__file__).resolve().parent.parent


class Server:
    def __init__(self, data_dir: Path, workers: int = 1, make_serve: bool = False, **env: str) -> None:
        """``make_serve``: started as the README says, ``make serve``, on the port given in DRP_PORT."""
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = data_dir / f"server-{self.port}.log"
        data_dir.mkdir(parents=True, exist_ok=True)
        full_env = {**os.environ, "DRP_DATA_DIR": str(data_dir), "DRP_WORKERS": str(workers), **env}
        command = [sys.executable, "-m", "service", "--port", str(self.port)]
        if make_serve:
            command, full_env["DRP_PORT"] = ["make", "--no-print-directory", "serve"], str(self.port)
        with self.log.open("wb") as log:
            # its own process group: kill -9 must reach every worker, as it would on a crash of the whole service
            self.proc = subprocess.Popen(command, env=full_env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                         start_new_session=True)

    def wait_ready(self, timeout: float = 180.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.log.read_text()[-3000:]}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return
            time.sleep(0.25)
        raise TimeoutError(f"server not ready after {timeout} s:\n{self.log.read_text()[-3000:]}")

    def kill9(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(30)

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.kill9()


@contextlib.contextmanager
def running(data_dir: Path, workers: int = 1, make_serve: bool = False, **env: str) -> Iterator[Server]:
    server = Server(data_dir, workers, make_serve, **env)
    try:
        server.wait_ready()
        yield server
    finally:
        server.stop()
