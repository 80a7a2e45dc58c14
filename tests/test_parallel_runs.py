"""Parallel runs never crash on numba's thread count (issue 34): a benchmark whose engine kernels all come from
numba's cache, with a kernel that is not there yet, in 2 worker processes. Before the fix every worker raised
"Cannot set NUMBA_NUM_THREADS to a different value once the threads have been launched" (reproduced at d532db9)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow  # a cold numba cache: the engine's kernels compile once (1-3 minutes on 2 cores)
def test_two_workers_compile_a_new_kernel_beside_cached_ones(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "DRP_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_NUM_THREADS", None)

    def bench(method: str, workers: int) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "sim.bench", "--domain", "worlds/harbour.toml", "--view",
                               "global", "--methods", method, "--episodes", "40", "--batch", "40", "--workers",
                               str(workers), "--out", str(tmp_path / method)], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=900)

    warm = bench("straight", 1)  # the engine's kernels into the fresh cache, the parallel one run (40 envs)
    assert warm.returncode == 0, warm.stderr[-2000:]
    done = bench("a_star", 2)  # a fresh process per worker: cached kernels, and astar_nodes compiled anew
    assert done.returncode == 0, done.stderr[-2000:]
    assert "NUMBA_NUM_THREADS" not in done.stderr
