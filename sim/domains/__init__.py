"""Domain registry: configs by name."""

from __future__ import annotations

from .cameras import format_cameras, load_cameras, parse_cameras
from .config import (
    Camera,
    CircleObstacle,
    DomainConfig,
    HeuristicConfig,
    PursuerType,
    RewardConfig,
    SeededCameras,
    TerrainConfig,
)
from .narco_interdiction import NARCO_INTERDICTION, NARCO_INTERDICTION_NEW_SENSORS, NARCO_INTERDICTION_RENDEZVOUS
from .prisoner_escape import PRISONER_ESCAPE, PRISONER_ESCAPE_NEW_CAMERAS

DOMAINS: dict[str, DomainConfig] = {
    PRISONER_ESCAPE.name: PRISONER_ESCAPE,
    NARCO_INTERDICTION.name: NARCO_INTERDICTION,
    PRISONER_ESCAPE_NEW_CAMERAS.name: PRISONER_ESCAPE_NEW_CAMERAS,
    NARCO_INTERDICTION_NEW_SENSORS.name: NARCO_INTERDICTION_NEW_SENSORS,
    NARCO_INTERDICTION_RENDEZVOUS.name: NARCO_INTERDICTION_RENDEZVOUS,
}


def get_domain(name: str | DomainConfig) -> DomainConfig:
    """A domain config by name (or the config itself)."""
    if isinstance(name, DomainConfig):
        return name
    try:
        return DOMAINS[name]
    except KeyError:
        raise ValueError(f"unknown domain {name!r}; known: {sorted(DOMAINS)}") from None


__all__ = [
    "DOMAINS", "NARCO_INTERDICTION", "NARCO_INTERDICTION_NEW_SENSORS", "NARCO_INTERDICTION_RENDEZVOUS",
    "PRISONER_ESCAPE", "PRISONER_ESCAPE_NEW_CAMERAS", "Camera", "CircleObstacle",
    "DomainConfig", "HeuristicConfig", "PursuerType", "RewardConfig",
    "SeededCameras", "TerrainConfig", "format_cameras", "get_domain", "load_cameras", "parse_cameras",
]
