"""The replicated service on one machine without Docker: a throwaway PostgreSQL, N API replicas, HAProxy in front.

    python -m deploy.local [--replicas 2] [--port 8080]

It serves until Ctrl-C, then stops everything and deletes the database. The same parts run the replica tests
(tests/service/test_replicas.py) and the scale-out benchmark (benchmarks/scale_out.py); ``docker-compose.yml``'s
``replicas`` profile is the same layout in containers. Needs Debian's ``postgresql`` and ``haproxy`` packages.

PostgreSQL refuses to run as root: as root, the cluster's folder belongs to the ``postgres`` user (which Debian's
package creates) and its commands run as that user.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def answers(url: str) -> bool:
    """Whether ``url`` answers 200 now (a health check)."""
    with contextlib.suppress(httpx.HTTPError):
        return httpx.get(url, timeout=2).status_code == 200
    return False


def _wait(what: str, ready: Callable[[], bool], proc: subprocess.Popen | None, log: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        if ready():
            return
        time.sleep(0.2)
    raise TimeoutError(f"{what} not ready after {timeout:g} s:\n{log.read_text()[-3000:]}")


# ------------------------------------------------------------------------------------------------ PostgreSQL
def postgres_bin(name: str) -> str:
    """A PostgreSQL server program: on the PATH, else Debian's /usr/lib/postgresql/<version>/bin."""
    found = shutil.which(name) or next(iter(sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"), reverse=True)),
                                       None)
    if found is None:
        raise RuntimeError(f"PostgreSQL's {name} is not installed (Debian: apt-get install postgresql)")
    return found


class LocalPostgres:
    """A PostgreSQL cluster in a temporary folder, on a loopback port, trusting local connections: for tests and
    benchmarks only (no password; gone when stopped)."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.dir = Path(tempfile.mkdtemp(prefix="drp-pg-"))
        self.data = self.dir / "data"
        self.log = self.dir / "postgres.log"
        self._as_user: list[str] = []
        if os.geteuid() == 0:
            self._as_user = ["runuser", "-u", "postgres", "--"]
            shutil.chown(self.dir, "postgres")
        self.url = f"postgresql://postgres@127.0.0.1:{self.port}/postgres"

    def _run(self, *command: str) -> None:
        done = subprocess.run([*self._as_user, *command], capture_output=True, text=True, cwd=self.dir)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} failed:\n{done.stdout}{done.stderr}")

    def start(self) -> LocalPostgres:
        self._run(postgres_bin("initdb"), "-D", str(self.data), "-U", "postgres", "--auth=trust", "-E", "UTF8",
                  "--locale=C.UTF-8", "--no-sync")
        return self.resume()

    def resume(self) -> LocalPostgres:
        """Start the server (again, after ``halt``) on the same data and port."""
        # fsync stays on (the default): a commit is on disk before the service acknowledges the write
        self._run(postgres_bin("pg_ctl"), "-D", str(self.data), "-l", str(self.log), "-w", "-t", "60", "-o",
                  f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.dir} -c max_connections=200 "
                  "-c shared_buffers=128MB", "start")
        return self

    def halt(self) -> None:
        """Stop the server as a crash would (immediate: connections cut, no checkpoint), keeping its data: an
        outage for the fault tests, ended by ``resume``."""
        self._run(postgres_bin("pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w", "stop")

    def stop(self) -> None:
        with contextlib.suppress(RuntimeError):
            self._run(postgres_bin("pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.dir, ignore_errors=True)


# ------------------------------------------------------------------------------------------------ the API
def processes_with(marker: str) -> list[int]:
    """The ids of the processes whose command line holds ``marker`` (Linux's /proc)."""
    out = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        with contextlib.suppress(OSError):
            if marker.encode() in cmdline.read_bytes():
                out.append(int(cmdline.parent.name))
    return out


class LocalRayCluster:
    """A Ray cluster on this machine (``ray start --head`` on 127.0.0.1) of ``cpus`` CPUs, for the fit's Ray engine
    (``DRP_FIT_ENGINE=ray``) in tests and benchmarks. Ray asks for an authentication token: one is made, and
    ``RAY_AUTH_TOKEN_PATH`` set in this process for its drivers. ``stop`` ends this cluster's own processes (found
    by its temporary folder), not ``ray stop``'s every cluster on the machine."""

    _token: Path | None = None  # one per process: Ray's driver reads its token once

    def __init__(self, cpus: int = 2) -> None:
        import secrets

        self.home = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's socket paths fit 107 bytes
        if LocalRayCluster._token is None:
            token = Path(tempfile.mkdtemp(prefix="raytoken")) / "token"
            token.write_text(secrets.token_hex(32))
            LocalRayCluster._token = token
        os.environ["RAY_AUTH_TOKEN_PATH"] = str(LocalRayCluster._token)
        self.address = f"127.0.0.1:{free_port()}"
        ray = Path(sys.executable).with_name("ray")
        subprocess.run([str(ray), "start", "--head", "--node-ip-address=127.0.0.1",
                        f"--port={self.address.rsplit(':', 1)[1]}", f"--num-cpus={cpus}", f"--temp-dir={self.home}",
                        "--include-dashboard=false", "--disable-usage-stats"],
                       check=True, capture_output=True, timeout=120)

    def processes(self) -> list[int]:
        """This cluster's processes."""
        return processes_with(str(self.home))

    def stop(self) -> None:
        with contextlib.suppress(ImportError):
            import ray

            ray.shutdown()
        for sig in (signal.SIGTERM, signal.SIGKILL):
            for pid in self.processes():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
            time.sleep(1.0)
        shutil.rmtree(self.home, ignore_errors=True)


class ServiceProcess:
    """``python -m service`` in its own process group (kill -9 reaches every worker, as a crash would)."""

    def __init__(self, data_dir: Path, workers: int = 1, port: int | None = None, command: list[str] | None = None,
                 root: Path = ROOT, **env: str) -> None:
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        data_dir.mkdir(parents=True, exist_ok=True)
        self.log = data_dir / f"server-{self.port}.log"
        full_env = {**os.environ, "DRP_DATA_DIR": str(data_dir), "DRP_WORKERS": str(workers),
                    "DRP_PORT": str(self.port), **env}
        with self.log.open("wb") as log:
            self.proc = subprocess.Popen(command or [sys.executable, "-m", "service", "--port", str(self.port)],
                                         env=full_env, cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                         start_new_session=True)

    def wait_ready(self, timeout: float = 180.0) -> None:
        _wait("server", lambda: answers(self.url + "/readyz"), self.proc, self.log, timeout)

    def kill9(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(30)

    def workers(self) -> list[int]:
        """The worker processes' ids (Linux's /proc): the children that run multiprocessing's spawn main, under
        ``service.workers``' supervisor; the process itself when it is the only one."""
        children = []
        for task in Path(f"/proc/{self.proc.pid}/task").iterdir():
            children += [int(c) for c in (task / "children").read_text().split()]
        spawned = [pid for pid in children if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()]
        return spawned or [self.proc.pid]

    def connections(self) -> dict[int, int]:
        """Established TCP connections on the server's port, per worker process."""
        return {pid: _established(pid, self.port) for pid in self.workers()}

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.kill9()


def _established(pid: int, port: int) -> int:
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):  # closed meanwhile
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    count = 0
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()  # local address, remote address, state (01: established), ..., inode
            if f[3] == "01" and int(f[1].rsplit(":", 1)[1], 16) == port and f[9] in inodes:
                count += 1
    return count


# ------------------------------------------------------------------------------------------------ the proxy
HAPROXY_CONFIG = Path(__file__).with_name("haproxy.cfg")


def haproxy_config(port: int, backends: list[str]) -> str:
    """deploy/haproxy.cfg (what the compose profile runs) on a loopback port, with these replicas."""
    servers = [f"    server replica{k + 1} {b.removeprefix('http://')} check" for k, b in enumerate(backends)]
    out: list[str] = []
    for line in HAPROXY_CONFIG.read_text().splitlines():
        if line.strip().startswith("server "):  # each backend's servers, replaced where its first one stood
            if not out or out[-1] != servers[-1]:
                out.extend(servers)
        elif line.strip().startswith("errorfile "):  # the config is written elsewhere: the files where they are
            code, rel = line.split()[1:3]
            out.append(f"    errorfile {code} {HAPROXY_CONFIG.parent / rel}")
        else:
            out.append(f"    bind 127.0.0.1:{port}" if line.strip().startswith("bind ") else line)
    return "\n".join(out) + "\n"


class Haproxy:
    """HAProxy on a loopback port in front of the replicas, health-checking each on /readyz."""

    def __init__(self, backends: list[str], port: int | None = None) -> None:
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.dir = Path(tempfile.mkdtemp(prefix="drp-haproxy-"))
        self.config = self.dir / "haproxy.cfg"
        self.config.write_text(haproxy_config(self.port, backends))
        self.log = self.dir / "haproxy.log"
        binary = shutil.which("haproxy") or "/usr/sbin/haproxy"
        if not Path(binary).exists():
            raise RuntimeError("haproxy is not installed (Debian: apt-get install haproxy)")
        with self.log.open("wb") as log:
            self.proc = subprocess.Popen([binary, "-db", "-f", str(self.config)], stdout=log,
                                         stderr=subprocess.STDOUT)

    def wait_ready(self, timeout: float = 30.0) -> None:
        _wait("haproxy", lambda: answers(self.url + "/healthz"), self.proc, self.log, timeout)

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.dir, ignore_errors=True)


@contextlib.contextmanager
def replicated(replicas: int = 2, port: int | None = None, workers: int = 1,
               **env: str) -> Iterator[tuple[LocalPostgres, list[ServiceProcess], Haproxy]]:
    """PostgreSQL, ``replicas`` API processes on it, HAProxy in front; everything stopped on exit."""
    pg = LocalPostgres().start()
    servers: list[ServiceProcess] = []
    proxy = None
    data = Path(tempfile.mkdtemp(prefix="drp-replicas-"))
    try:
        # behind the proxy: the client is the address it forwards, and it caps connections per client itself
        behind = {"DRP_TRUST_FORWARDED_FOR": "true", "DRP_MAX_CONNECTIONS_PER_CLIENT": "0", **env}
        servers = [ServiceProcess(data / f"replica{k + 1}", workers, DRP_STORE_URL=pg.url, **behind)
                   for k in range(replicas)]
        for s in servers:
            s.wait_ready()
        proxy = Haproxy([s.url for s in servers], port)
        proxy.wait_ready()
        yield pg, servers, proxy
    finally:
        if proxy is not None:
            proxy.stop()
        for s in servers:
            s.stop()
        pg.stop()
        shutil.rmtree(data, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m deploy.local", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--replicas", type=int, default=2)
    parser.add_argument("--port", type=int, default=8080, help="the proxy's port")
    args = parser.parse_args()
    with replicated(args.replicas, args.port) as (pg, servers, proxy):
        print(f"PostgreSQL {pg.url}\n" + "".join(f"replica {s.url} (log {s.log})\n" for s in servers)
              + f"serving on {proxy.url} (HAProxy); Ctrl-C stops", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            signal.pause()


if __name__ == "__main__":
    main()
