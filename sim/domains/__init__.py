"""Domain registry: configs by name."""

from __future__ import annotations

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
from .narco_interdiction import NARCO_INTERDICTION
from .prisoner_escape import PRISONER_ESCAPE

DOMAINS: dict[str, DomainConfig] = {
    PRISONER_ESCAPE.name: PRISONER_ESCAPE,
    NARCO_INTERDICTION.name: NARCO_INTERDICTION,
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
    "DOMAINS", "Camera", "CircleObstacle", "DomainConfig", "HeuristicConfig", "PursuerType", "RewardConfig",
    "SeededCameras", "TerrainConfig", "get_domain",
]
