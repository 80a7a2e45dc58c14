"""Every command starts: the ``--help`` of every module with a command line (found by its ``__main__`` guard) and of
every benchmark script, in the default run, so a command that fails on an import (as ``python -m
models.train_diffusion`` once did, unnoticed) fails here; and, marked slow (``make test-all``), a seconds-long run
of each builder and trainer."""

from __future__ import annotations

import json
import runpy
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

PACKAGES = ("sim", "models", "service", "deploy")


def _command_modules() -> list[str]:
    """Every ``python -m`` target of the packages: a ``__main__.py``, or a module with a ``__main__`` guard."""
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            if path.name == "__main__.py":
                found.append(name.removesuffix(".__main__"))
            elif 'if __name__ == "__main__":' in path.read_text():
                found.append(name)
    return found


MODULES = _command_modules()
# every benchmark script but the one that is a plugin (--plugin auto_planner_methods), not a command
SCRIPTS = sorted(p.stem for p in (ROOT / "benchmarks").glob("*.py") if "argparse" in p.read_text())


def test_the_commands_found_include_the_documented_ones() -> None:
    assert {"sim", "sim.bench", "models.fit", "models.rebuild", "models.costmap", "service", "service.warm",
            "deploy.local"} <= set(MODULES)
    assert {"sim_speed", "cold_start", "slow_sockets", "store_outage", "table1"} <= set(SCRIPTS)


def _help(run, target: str, monkeypatch, capsys) -> str:
    """``target --help`` as ``python -m`` / ``python script`` would run it (runpy, in this process: the imports are
    already loaded, so this costs milliseconds instead of seconds per command)."""
    monkeypatch.setattr(sys, "argv", [target, "--help"])
    with warnings.catch_warnings(), pytest.raises(SystemExit) as stop:
        warnings.simplefilter("ignore", RuntimeWarning)  # runpy: "found in sys.modules" for an imported module
        run(target, run_name="__main__")
    assert stop.value.code in (0, None)
    return capsys.readouterr().out


@pytest.mark.parametrize("module", MODULES)
def test_module_help(module: str, monkeypatch, capsys) -> None:
    out = _help(runpy.run_module, module, monkeypatch, capsys)
    assert out.startswith("usage:") and "--help" in out


@pytest.mark.parametrize("script", SCRIPTS)
def test_benchmark_script_help(script: str, monkeypatch, capsys) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    out = _help(runpy.run_path, str(ROOT / "benchmarks" / f"{script}.py"), monkeypatch, capsys)
    assert out.startswith("usage:")


def test_table1_script_reads_the_shipped_results() -> None:
    done = subprocess.run([sys.executable, "benchmarks/table1.py", "benchmarks/results"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "diffusion_rl_map" in done.stdout or "Diffusion-RL-Map" in done.stdout


def _run(*args: str, cwd: Path = ROOT) -> str:
    done = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{' '.join(args)}\n{done.stderr[-3000:]}"
    return done.stdout


def test_dataset_hash_is_of_the_content_and_reads_old_files(tmp_path) -> None:
    """The manifest's data hash must be reproducible: two files with the same arrays and settings but another
    build time and command hash the same; any change to an array or a setting changes it; a file written before
    the hash existed (meta without it) still loads and hashes."""
    from models.dataset import content_sha256, load_dataset

    arrays = {"waypoints": np.arange(40, dtype=np.int32).reshape(2, 10, 2), "split": np.array(["train", "val"])}
    meta = {"domain": "prisoner_escape", "train": 1, "val": 1, "build_seconds": 1.5, "command": "a"}
    for k, m in enumerate((meta, {**meta, "build_seconds": 99.0, "command": "b --workers 2"})):
        np.savez_compressed(tmp_path / f"{k}.npz", meta=np.array(json.dumps(m)), **arrays)
    first, second = (content_sha256(*load_dataset(tmp_path / f"{k}.npz")) for k in range(2))
    assert first == second and len(first) == 64
    assert (tmp_path / "0.npz").read_bytes() != (tmp_path / "1.npz").read_bytes()  # the files do differ
    changed = {**arrays, "waypoints": arrays["waypoints"] + np.eye(1, 40, 7, dtype=np.int32).reshape(2, 10, 2)}
    assert content_sha256(changed, meta) != first
    assert content_sha256(arrays, {**meta, "train": 2}) != first
    assert content_sha256(arrays, meta) != content_sha256({**arrays, "waypoints": arrays["waypoints"].astype(np.int64)},
                                                          meta)


@pytest.mark.slow
def test_dataset_and_diffusion_training_run_end_to_end(tmp_path) -> None:
    """``models.dataset`` on 6 seeds, then ``models.train_diffusion`` for 2 epochs on it: a checkpoint whose
    manifest names the data by its content hash, the same for a rebuild of the same seeds."""
    from models.dataset import content_sha256, load_dataset

    data = tmp_path / "data"
    _run("-m", "models.dataset", "--train", "4", "--val", "2", "--workers", "1", "--shard", "3", "--out", str(data))
    npz = data / "prisoner_escape_paths.npz"
    _run("-m", "models.train_diffusion", "--data", str(npz), "--out", str(tmp_path), "--epochs", "2",
         "--val-every", "1", "--hidden", "16", "--blocks", "1", "--threads", "1")
    manifest = json.loads((tmp_path / "prisoner_escape_diffusion.json").read_text())
    assert manifest["kind"] == "diffusion" and manifest["metrics"]["epochs_run"] == 2
    assert manifest["data"]["content_sha256"] == content_sha256(*load_dataset(npz))
    again = tmp_path / "again"
    _run("-m", "models.dataset", "--train", "4", "--val", "2", "--workers", "2", "--shard", "2", "--out", str(again))
    assert content_sha256(*load_dataset(again / npz.name)) == manifest["data"]["content_sha256"]


@pytest.mark.slow
def test_sac_trainer_and_costmap_builder_run(tmp_path) -> None:
    _run("-m", "models.train_sac", "--total-steps", "128", "--num-envs", "4", "--learning-starts", "32",
         "--batch-size", "16", "--buffer-size", "500", "--hidden", "16", "--checkpoint-every", "64", "--out",
         str(tmp_path), "--threads", "1")
    assert json.loads((tmp_path / "prisoner_escape_sac_global.json").read_text())["metrics"]["env_steps"] == 128
    _run("-m", "models.costmap", "--episodes", "4", "--batch", "4", "--out", str(tmp_path), "--threads", "1")
    assert json.loads((tmp_path / "prisoner_escape_costmap.json").read_text())["metrics"]["episodes"] == 4


@pytest.mark.slow
def test_simulator_commands_run(tmp_path) -> None:
    _run("-m", "sim", "run", "--policy", "straight", "--episodes", "1")
    _run("-m", "sim.bench", "--methods", "straight", "--episodes", "2", "--workers", "1", "--out", str(tmp_path))
    assert len(json.loads((tmp_path / "episodes.json").read_text())["episodes"]["straight"]) == 2


@pytest.mark.slow
def test_the_sac_trainer_stops_at_its_deadline_with_what_it_has(tmp_path) -> None:
    """``--max-minutes``: far more steps asked for than a few seconds allow; the run saves and stops at the
    deadline with the steps it has, and says so in its manifest."""
    t0 = time.perf_counter()
    _run("-m", "models.train_sac", "--total-steps", "100000000", "--num-envs", "4", "--learning-starts", "32",
         "--batch-size", "16", "--buffer-size", "500", "--hidden", "16", "--out", str(tmp_path), "--threads", "1",
         "--max-minutes", "0.1", "--cd-end", "0.2")
    assert time.perf_counter() - t0 < 120  # the start (imports, the planner) plus 6 s of training, not 1e8 steps
    manifest = json.loads((tmp_path / "prisoner_escape_sac_global.json").read_text())
    assert manifest["metrics"]["stopped_at_deadline"] is True
    assert 0 < manifest["metrics"]["env_steps"] < 100_000_000
