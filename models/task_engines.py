"""Where a fit's embarrassingly parallel tasks run: local processes (the default) or a Ray cluster.

    DRP_FIT_ENGINE=ray DRP_RAY_ADDRESS=10.0.0.5:6379 python -m models.fit worlds/valley.toml --out bundles/valley

A task is a module-level function and its arguments; it returns its result and writes nothing: the caller writes
what it returns (atomically, once), so a task run twice, by a retry after its worker was killed, costs its time
and nothing else. On Ray each task asks for one CPU and is retried up to ``RAY_RETRIES`` times when its worker dies
(``max_retries``: system failures only; an exception of the task itself is the task's answer, raised here). Ray is
imported only when asked for, so the local engine needs no Ray installed.

The worlds a task reads must be readable where it runs: a shipped world by name everywhere, a bundle folder on this
machine's disk by shipping its files with the task (``portable_world``).
"""

from __future__ import annotations

import hashlib
import importlib
import os
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol

from sim import single_threaded_numba

ENGINES = ("local", "ray")
RAY_RETRIES = 3

Call = tuple[Any, ...]


class TaskEngine(Protocol):
    name: str
    workers: int

    def run(self, fn: Callable[..., Any], calls: Sequence[Call], done: Callable[[int, Any], None],
            stop: Callable[[], bool] = lambda: False) -> None:
        """Run ``fn(*call)`` for every call, ``done(index, result)`` as each finishes (in any order); once ``stop()``
        is true, the calls not started are dropped and those running finish."""
        ...


class LocalEngine:
    """Spawned processes on this machine (``workers`` of them), or this process alone when ``workers`` is 1."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self.workers = max(1, workers)

    def run(self, fn: Callable[..., Any], calls: Sequence[Call], done: Callable[[int, Any], None],
            stop: Callable[[], bool] = lambda: False) -> None:
        if self.workers <= 1:
            for i, call in enumerate(calls):
                if i and stop():  # the first always runs: a stage of no task would have nothing to show
                    return
                done(i, fn(*call))
            return
        with ProcessPoolExecutor(self.workers, mp_context=get_context("spawn"), initializer=_worker_init) as pool:
            futures = {pool.submit(fn, *call): i for i, call in enumerate(calls)}
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
                if stop():
                    for other in futures:
                        other.cancel()


def _worker_init() -> None:
    # Processes, not threads, share the cores. Only in the pool's workers: set in a process whose numba threads
    # already run (a test, a workers=1 build), it makes numba's next compile raise.
    single_threaded_numba()


_RAY_WORKER_READY = False


def _ray_task(module: str, name: str, call: Call) -> Any:
    """What a Ray worker runs: the task's function by its module and name (so nothing but names is pickled)."""
    global _RAY_WORKER_READY
    if not _RAY_WORKER_READY:
        single_threaded_numba()
        _RAY_WORKER_READY = True
    return getattr(importlib.import_module(module), name)(*call)


class RayEngine:
    """Tasks on a Ray cluster (``address``: ``DRP_RAY_ADDRESS``, else Ray's own discovery, ``auto``)."""

    name = "ray"

    def __init__(self, address: str | None = None) -> None:
        import ray

        self.ray = ray
        if not ray.is_initialized():
            ray.init(address=address or os.environ.get("DRP_RAY_ADDRESS") or "auto", log_to_driver=False,
                     ignore_reinit_error=True)
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self.remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(_ray_task)

    def run(self, fn: Callable[..., Any], calls: Sequence[Call], done: Callable[[int, Any], None],
            stop: Callable[[], bool] = lambda: False) -> None:
        refs = {self.remote.remote(fn.__module__, fn.__name__, call): i for i, call in enumerate(calls)}
        waiting = list(refs)
        while waiting:
            finished, waiting = self.ray.wait(waiting, num_returns=1)
            for ref in finished:
                done(refs[ref], self.ray.get(ref))
            if stop():
                for ref in waiting:
                    self.ray.cancel(ref)
                return


def task_engine(workers: int, kind: str | None = None) -> TaskEngine:
    """The engine ``DRP_FIT_ENGINE`` names (``local`` by default), with ``workers`` processes when local."""
    kind = kind or os.environ.get("DRP_FIT_ENGINE", "local")
    if kind not in ENGINES:
        raise ValueError(f"DRP_FIT_ENGINE={kind!r}: must be one of {', '.join(ENGINES)}")
    return RayEngine() if kind == "ray" else LocalEngine(workers)


def portable_world(domain: str) -> dict[str, bytes] | None:
    """A bundle folder's world file and the rasters it names, to ship with tasks that run elsewhere; None for a
    shipped world's name (readable everywhere the package is installed)."""
    from sim.domains import BUNDLE_WORLD
    from sim.domains.world_file import asset_names, read_world_data

    folder = Path(domain)
    if not (folder / BUNDLE_WORLD).is_file():
        return None
    data, _ = read_world_data(folder / BUNDLE_WORLD)
    names = [BUNDLE_WORLD, *asset_names(data)]
    return {n: (folder / n).read_bytes() for n in names if (folder / n).is_file()}


def world_here(domain: str, files: dict[str, bytes] | None) -> str:
    """``domain`` where it is readable here; else the shipped world's files, written once per content under the
    temporary folder (a bundle fitted on another machine)."""
    if files is None or Path(domain).exists():
        return domain
    digest = hashlib.sha256(b"".join(n.encode() + b"\0" + files[n] for n in sorted(files))).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "drp-worlds" / digest
    if not (folder / "world.toml").is_file():
        folder.mkdir(parents=True, exist_ok=True)
        for name in sorted(files, key=lambda n: n == "world.toml"):  # the world file last: once it is there, all is
            part = folder / f"{name}.{os.getpid()}.part"
            part.write_bytes(files[name])
            os.replace(part, folder / name)
    return str(folder)
