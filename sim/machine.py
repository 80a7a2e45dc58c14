"""The machine a number was measured on, or an artifact built on (the CPU changes from session to session)."""

from __future__ import annotations

import platform
import re
from pathlib import Path

# The instruction sets that change which kernels numpy, torch and numba pick, and so the last bits of a result.
ISA_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_tile")


def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def cpu_model() -> str:
    """The CPU's model name (lent machines differ from day to day: an AVX2-only EPYC, an AMX Xeon)."""
    found = re.search(r"^model name\s*:\s*(.+)$", _cpuinfo(), re.M)
    return found.group(1).strip() if found else platform.processor() or platform.machine()


def cpu_signature() -> dict[str, object]:
    """The CPU's model, architecture and the instruction sets of ``ISA_FLAGS`` it has."""
    found = re.search(r"^flags\s*:\s*(.+)$", _cpuinfo(), re.M)
    flags = set(found.group(1).split()) if found else set()
    return {"model": cpu_model(), "arch": platform.machine(), "isa": [f for f in ISA_FLAGS if f in flags]}
