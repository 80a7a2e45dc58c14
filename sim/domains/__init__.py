"""Domain registry: configs by name, compiled from world files.

Every world under ``worlds/`` is registered at import (the two paper domains and their variants among them); a
world file's path or a fitted bundle's folder (one holding ``world.toml``) resolves too, and is registered under its
name on first use, so the name works from then on.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .cameras import format_cameras, load_cameras, parse_cameras
from .config import (
    Camera,
    CircleObstacle,
    DomainConfig,
    HeuristicConfig,
    ObstacleLayer,
    PursuerType,
    RewardConfig,
    SeededCameras,
    TerrainConfig,
)
from .world_file import WorldFileError, load_world_file, shipped_worlds_dir

BUNDLE_WORLD = "world.toml"  # a fitted bundle's copy of its world file

DOMAINS: dict[str, DomainConfig] = {
    path.stem: load_world_file(path) for path in sorted(shipped_worlds_dir().glob("*.toml"))
}
for _name, _cfg in DOMAINS.items():
    if _cfg.name != _name:
        raise WorldFileError(shipped_worlds_dir() / f"{_name}.toml", [("name", None, "must equal the file's stem")])

PRISONER_ESCAPE = DOMAINS["prisoner_escape"]
PRISONER_ESCAPE_NEW_CAMERAS = DOMAINS["prisoner_escape_new_cameras"]
NARCO_INTERDICTION = DOMAINS["narco_interdiction"]
NARCO_INTERDICTION_NEW_SENSORS = DOMAINS["narco_interdiction_new_sensors"]
NARCO_INTERDICTION_RENDEZVOUS = DOMAINS["narco_interdiction_rendezvous"]


# Worlds loaded from files in this process, by the resolved file: the stamp of its files when read, and the config.
_LOADED: dict[Path, tuple[tuple[int, ...], DomainConfig]] = {}


def _stamp(file: Path, cfg: DomainConfig | None = None) -> tuple[int, ...]:
    """Modification times of a world file and of the rasters its config reads (what a change would show in)."""
    files = [file] + ([Path(f) for f in (cfg.terrain.raster, cfg.obstacles.mask) if f] if cfg else [])
    return tuple(f.stat().st_mtime_ns if f.exists() else -1 for f in files)


def load_world(path: str | Path) -> DomainConfig:
    """A world file, or a bundle folder (its ``world.toml``, with the folder as the home of its checkpoints),
    read afresh, compiled and registered under its name."""
    path = Path(path)
    cfg = load_world_file(path / BUNDLE_WORLD, bundle_dir=str(path.resolve())) if path.is_dir() \
        else load_world_file(path)
    file = (path / BUNDLE_WORLD if path.is_dir() else path).resolve()
    _LOADED[file] = (_stamp(file, cfg), cfg)
    return register_domain(cfg)


def register_domain(cfg: DomainConfig) -> DomainConfig:
    """Make ``cfg`` the domain of its name (a refitted bundle replaces the earlier one)."""
    DOMAINS[cfg.name] = cfg
    return cfg


def is_world_path(name: str) -> bool:
    return name.endswith(".toml") or "/" in name or Path(name, BUNDLE_WORLD).is_file()


def get_domain(name: str | DomainConfig) -> DomainConfig:
    """A domain config by name, world-file path or bundle folder (or the config itself)."""
    if isinstance(name, DomainConfig):
        return name
    if name in DOMAINS:
        return DOMAINS[name]
    if is_world_path(name):
        # the trainers and loaders resolve their --domain many times (every checkpoint names it): read it once
        path = Path(name)
        file = (path / BUNDLE_WORLD if path.is_dir() else path).resolve()
        seen = _LOADED.get(file)
        if seen is not None and _stamp(file, seen[1]) == seen[0]:
            return register_domain(seen[1])
        return load_world(name)
    raise ValueError(f"unknown domain {name!r}; known: {sorted(DOMAINS)} (or give a world file or a bundle folder)")


def domain_arg(value: str) -> str:
    """argparse type of ``--domain``: a registered name, a world file or a bundle folder (checked now)."""
    try:
        get_domain(value)
    except (ValueError, OSError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


__all__ = [
    "BUNDLE_WORLD", "DOMAINS", "NARCO_INTERDICTION", "NARCO_INTERDICTION_NEW_SENSORS",
    "NARCO_INTERDICTION_RENDEZVOUS", "PRISONER_ESCAPE", "PRISONER_ESCAPE_NEW_CAMERAS", "Camera", "CircleObstacle",
    "DomainConfig", "HeuristicConfig", "ObstacleLayer", "PursuerType", "RewardConfig", "SeededCameras",
    "TerrainConfig", "WorldFileError", "domain_arg", "format_cameras", "get_domain", "is_world_path", "load_cameras",
    "load_world", "parse_cameras", "register_domain",
]
