"""Where compiled kernels and terrains are cached when the installed package cannot be written."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path


def test_kernels_cache_in_the_users_folder_when_the_package_is_read_only(tmp_path: Path) -> None:
    # Root can write anywhere, so the read-only install is stood in for by os.access answering "no" for the
    # package's own folders; what is checked for real is that numba then caches the kernels in our folder.
    script = textwrap.dedent("""
        import os
        from pathlib import Path
        real_access = os.access
        os.access = lambda p, mode: False if "sim" in Path(p).parts else real_access(p, mode)
        import numpy as np
        import sim.engine.kernels as k
        k.rng_next(np.zeros(1, np.uint64), 0)
        print(os.environ["NUMBA_CACHE_DIR"])
    """)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["DRP_CACHE_DIR"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(tmp_path / "numba")
    assert any(p.name.startswith("kernels.rng_next") for p in (tmp_path / "numba").rglob("*.nbi"))


def test_an_explicit_numba_cache_dir_is_left_alone(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "mine"), "DRP_CACHE_DIR": str(tmp_path / "ours")}
    out = subprocess.run([sys.executable, "-c", "import os, sim; print(os.environ['NUMBA_CACHE_DIR'])"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(tmp_path / "mine")
