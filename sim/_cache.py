"""Where the simulator keeps what it builds: terrains, and compiled kernels when their own folder is read-only."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_root() -> Path:
    """``$DRP_CACHE_DIR``, else ``~/.cache/diffusion-rl-planner``, else (no writable home, as for a service user)
    a folder under the system's temporary directory."""
    if os.environ.get("DRP_CACHE_DIR"):
        return Path(os.environ["DRP_CACHE_DIR"])
    home = Path(os.path.expanduser("~"))
    if home.is_dir() and os.access(home, os.W_OK):
        return home / ".cache" / "diffusion-rl-planner"
    return Path(tempfile.gettempdir()) / f"diffusion-rl-planner-{os.getuid() if hasattr(os, 'getuid') else 0}"


def use_writable_numba_cache() -> None:
    """numba caches compiled kernels beside their source (``sim/engine/__pycache__``). When this user cannot write
    there (an install owned by root, a read-only image), numba refuses at import with "cannot cache function
    'rng_next'"; point it at our cache folder instead. An explicit ``NUMBA_CACHE_DIR`` is left alone."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    engine = Path(__file__).parent / "engine"
    pycache = engine / "__pycache__"
    if os.access(pycache if pycache.exists() else engine, os.W_OK):
        return
    target = cache_root() / "numba"
    target.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    import numba.core.config

    numba.core.config.reload_config()  # numba may have been imported (and read its settings) already


def single_threaded_numba() -> None:
    """For a worker process of a pool (processes, not threads, share the cores): numba's parallel kernels on one
    thread. numba reads ``NUMBA_NUM_THREADS`` at import and again before each compile; a worker whose kernels all
    came from the cache compiles nothing before its thread pool starts, so setting the variable alone left the pool
    at the old count and the worker's first compile (of a kernel not in the cache) raised "Cannot set
    NUMBA_NUM_THREADS to a different value once the threads have been launched". Reloading the settings now,
    before any kernel runs, keeps the two in step. Call it first in a pool's initializer, never in a process whose
    numba threads already run."""
    os.environ["NUMBA_NUM_THREADS"] = "1"
    import numba.core.config

    numba.core.config.reload_config()
