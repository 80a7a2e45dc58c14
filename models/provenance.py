"""What an artifact was made from, recorded by construction.

Every checkpoint read through ``models.checkpoint.load_weights`` is noted here with its sha256, so a manifest written
afterwards in the same process lists exactly the checkpoints that went into it (a costmap's rollouts, a fine-tune's
start), whatever code path loaded them. Beside them: the world's fingerprint, the code's commit and whether the work
tree had changes, and the versions of the libraries that shape the numbers.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
from dataclasses import fields, replace
from importlib import metadata
from pathlib import Path
from typing import Any

from sim.domains import DomainConfig, get_domain
from sim.machine import cpu_signature
from sim.world import get_world

_ROOT = Path(__file__).resolve().parent.parent
# The libraries whose versions can change an artifact's bytes (floating-point kernels, zlib, the planner).
LIBRARIES = ("numpy", "scipy", "torch", "numba", "safetensors", "ompl")
# What counts as code for "built from this commit": sources, world files, the package's own settings.
CODE_FILES = ("*.py", "*.toml", "*.sql", "Makefile")
_read: dict[str, str] = {}


def note_read(path: str | Path, sha256: str) -> None:
    """Called by the checkpoint loader for every weights file it verified."""
    _read[Path(path).name] = sha256


def checkpoints_read() -> dict[str, str]:
    """{file name: sha256} of every checkpoint this process has loaded so far."""
    return dict(sorted(_read.items()))


UNWRITTEN = ("units", "step_s")
ADDED_LATER = ("visibility_regions",)


def domain_fingerprint(domain: str | DomainConfig) -> dict[str, str] | None:
    """The world an artifact was built on: its config (every rule, sensor and pursuer) and its terrain bytes; None
    for a name no world is registered under."""
    try:
        cfg = get_domain(domain)
    except ValueError:
        return None
    # Where a bundle or a raster sits on disk is not part of the world; the rasters' own sha256 are.
    located = replace(cfg, bundle_dir="", terrain=replace(cfg.terrain, raster=""),
                      obstacles=replace(cfg.obstacles, mask=""))
    # The dataclass's own repr, less what only says how its file was written (its units and step, already turned
    # into cells and steps) and less the fields added since artifacts were first shipped while they are unused, so
    # those artifacts still name their world
    shown = [f for f in fields(located) if f.name not in UNWRITTEN
             and not (f.name in ADDED_LATER and getattr(located, f.name) == f.default)]
    config = f"{type(located).__name__}(" + ", ".join(f"{f.name}={getattr(located, f.name)!r}" for f in shown) + ")"
    return {"name": cfg.name, "config_sha256": hashlib.sha256(config.encode()).hexdigest(),
            "terrain_sha256": get_world(cfg).checksum()}


def code_state() -> dict[str, Any]:
    """The commit of the checkout this runs from, and its code and world files that differ from that commit
    (artifacts written into the checkout, such as the shipped checkpoints, are not code); None outside git."""
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", *args], capture_output=True, text=True, check=True, cwd=_ROOT, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout

    commit = git("rev-parse", "HEAD")
    changed = git("diff", "--name-only", "HEAD", "--", *CODE_FILES) if commit else None
    return {"commit": commit.strip() if commit else None,
            "changed_code": None if changed is None else sorted(changed.split())}


def library_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def provenance(domain: str | DomainConfig) -> dict[str, Any]:
    """The ``provenance`` block of a manifest: checkpoints read, world, code and libraries."""
    return {"checkpoints_read": checkpoints_read(), "world": domain_fingerprint(domain), **code_state(),
            "libraries": library_versions(), "cpu": cpu_signature()}
