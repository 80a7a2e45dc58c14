"""Shared helpers: engines on cheap test terrains and a way to stage a situation."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim.domains import NARCO_INTERDICTION, PRISONER_ESCAPE, DomainConfig, TerrainConfig
from sim.engine import BatchedEngine, kernels


def system_tool(name: str, package: str) -> str:
    """The path of a program a test runs, or a failure that names the Debian package to install (make test installs
    the packages it lists, deploy/system_packages.sh; a test never hangs waiting for a tool that is not there)."""
    found = shutil.which(name) or next((str(p) for p in (Path("/usr/bin") / name, Path("/usr/sbin") / name)
                                        if p.is_file()), None)
    if found is None:
        pytest.fail(f"{name} is not installed: this test needs the Debian package {package!r} "
                    f"(apt-get install -y {package}; make test installs it when run as root)", pytrace=False)
    return found


def uniform_prisoner(**changes: object) -> DomainConfig:
    """Prisoner Escape on the all-1.0 test map (prisoner_escape.md §4), optionally changed."""
    return PRISONER_ESCAPE.with_options(terrain=TerrainConfig(kind="uniform", value=1.0), **changes)


def frozen_pursuers(cfg: DomainConfig) -> DomainConfig:
    """Pursuers that cannot move (max speed 0) but still detect: isolates detection and termination rules."""
    return cfg.with_options(pursuers=tuple(replace(p, max_speed=0.0) for p in cfg.pursuers))


def stage(engine: BatchedEngine, evader: tuple[float, float], pursuers: list[tuple[float, float]] | None = None,
          hideouts: list[tuple[float, float]] | None = None, b: int = 0, clear_detection: bool = True) -> None:
    """Place units of episode b after a reset; forget the reset's detection so nothing is pending."""
    s = engine.state
    s.evader_pos[b] = evader
    s.start_camera[b] = evader
    if pursuers is not None:
        s.pursuer_pos[b] = np.asarray(pursuers, dtype=np.float64)
    if hideouts is not None:
        s.hideouts[b] = np.asarray(hideouts, dtype=np.float64)
    if clear_detection:
        s.pobs_has[b] = False
    kernels.refresh_obs(engine.W, engine.P, engine.state, np.array([b]))


def polar(speed: float, heading: float, batch: int = 1) -> np.ndarray:
    return np.tile([speed, heading], (batch, 1)).astype(np.float64)


@pytest.fixture(scope="session")
def prisoner() -> DomainConfig:
    return PRISONER_ESCAPE


@pytest.fixture(scope="session")
def narco() -> DomainConfig:
    return NARCO_INTERDICTION
