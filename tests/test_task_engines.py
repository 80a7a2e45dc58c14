"""A fit's parallel tasks on local processes and on a real Ray cluster (``ray start --head`` on 127.0.0.1): the same
dataset bytes on either, and a Ray worker killed mid-task costs only its task (retried, written once)."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.local import LocalRayCluster, processes_with
from models import dataset
from models.task_engines import LocalEngine, RayEngine, portable_world, task_engine, world_here

from .tiny_world import write_world


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[str]:
    pytest.importorskip("ray")
    cluster = LocalRayCluster(cpus=2)
    try:
        yield cluster.address
    finally:
        cluster.stop()
        os.environ.pop("RAY_AUTH_TOKEN_PATH", None)


def test_the_engine_is_chosen_by_name_and_a_wrong_name_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    assert isinstance(task_engine(2, "local"), LocalEngine)
    monkeypatch.setenv("DRP_FIT_ENGINE", "spark")
    with pytest.raises(ValueError, match="DRP_FIT_ENGINE='spark'"):
        task_engine(2)


def test_a_bundles_world_travels_with_its_tasks(tmp_path: Path) -> None:
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    write_world(bundle)
    files = portable_world(str(bundle))
    assert files is not None and set(files) == {"world.toml"}
    elsewhere = world_here(str(tmp_path / "not_on_this_machine"), files)
    assert Path(elsewhere, "world.toml").read_bytes() == (bundle / "world.toml").read_bytes()
    assert portable_world("prisoner_escape") is None  # a shipped world is read by name everywhere


def test_ray_builds_the_same_dataset_bytes_as_local_processes_and_a_killed_worker_costs_its_task(
        tmp_path: Path, ray_cluster: str) -> None:
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    write_world(bundle)
    local = dataset.build(str(bundle), 48, 12, tmp_path / "local", workers=2, shard=10, engine=LocalEngine(2))
    engine = RayEngine(ray_cluster)
    assert engine.workers == 2
    on_ray = dataset.build(str(bundle), 48, 12, tmp_path / "ray", workers=2, shard=10, engine=engine)
    assert on_ray.read_bytes() == local.read_bytes()
    # again, killing the first Ray worker seen running a task: Ray retries it, the shard is written once
    killed: list[int] = []

    def kill_one() -> None:
        deadline = time.monotonic() + 60
        while not killed and time.monotonic() < deadline:
            busy = processes_with("ray::_ray_task")
            if busy:
                os.kill(busy[0], signal.SIGKILL)
                killed.append(busy[0])
            time.sleep(0.01)

    killer = threading.Thread(target=kill_one)
    killer.start()
    retried = dataset.build(str(bundle), 48, 12, tmp_path / "ray_killed", workers=2, shard=10, engine=engine)
    killer.join()
    assert killed, "a worker was killed in the middle of a task"
    assert retried.read_bytes() == local.read_bytes()
    assert sorted(p.name for p in (tmp_path / "ray_killed" / "tiny_yard_shards").iterdir()) == \
        sorted(p.name for p in (tmp_path / "local" / "tiny_yard_shards").iterdir())  # no shard twice, none torn
