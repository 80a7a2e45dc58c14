"""The static world of a domain: terrain layers and the camera layout, built once and cached on disk."""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .._cache import cache_root
from ..domains.config import Camera, DomainConfig, SeededCameras
from . import terrain

TERRAIN_VERSION = "1"
# Every planner keeps this many cells from obstacles (RRT*'s land clearance, the diffusion paths' validity): the
# evader's start and the hideouts must keep it too (``spawn_cells``, ``checks``).
PLANNER_CLEARANCE = 20.0


def cache_dir() -> Path:
    """Where built terrains are kept: ``$DRP_CACHE_DIR`` or ``~/.cache/diffusion-rl-planner``."""
    return cache_root() / "terrain"


@dataclass(frozen=True)
class World:
    """Static layers, indexed [x, y].

    ``visibility`` is c_v in [0, 1]; ``blocked`` marks cells pursuers never pick as destinations (the mountain mask,
    or land); ``land`` marks impassable cells (all zero when the domain has none) and ``land_distance`` is the
    Euclidean distance to the nearest land cell (None without land).
    """

    config: DomainConfig
    visibility: np.ndarray
    blocked: np.ndarray
    land: np.ndarray | None
    land_distance: np.ndarray | None
    cameras: tuple[Camera, ...]
    # (n, 2) free cells the evader may start on, drawn uniformly; empty: anywhere in the spawn box (every cell of the
    # box is free), the paper domains' case, whose random streams this keeps as they were.
    spawn_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))

    @property
    def has_land(self) -> bool:
        return self.land is not None

    def wave_height(self) -> np.ndarray | None:
        """Wave height in metres on water (sea domains), NaN on land; inverts the c_v mapping."""
        if self.land is None:
            return None
        cfg = self.config.terrain
        lo, hi = cfg.wave_range
        if cfg.wave_divisor > 0.0:
            h = self.visibility.astype(np.float64) * cfg.wave_divisor
        else:
            a, b = cfg.cv_from_waves
            h = lo + (a - self.visibility.astype(np.float64)) / b * (hi - lo)
        h[self.land == 1] = np.nan
        return h

    @cached_property
    def signed_land_distance(self) -> np.ndarray | None:
        """Distance to land on water, minus the distance to water on land (so its gradient points out of land
        everywhere); None without land."""
        if self.land is None or self.land_distance is None:
            return None
        return self.land_distance - terrain.distance_to(1 - self.land)

    @cached_property
    def blocked_distance(self) -> np.ndarray:
        """Distance from every cell to the nearest blocked cell (computed on first use)."""
        return terrain.distance_to(self.blocked)

    def checksum(self) -> str:
        """sha256 of the visibility bytes (and land, when present): pins the map in tests."""
        digest = hashlib.sha256(self.visibility.tobytes())
        if self.land is not None:
            digest.update(self.land.tobytes())
        return digest.hexdigest()


def _terrain_key(cfg: DomainConfig) -> str:
    parts = [TERRAIN_VERSION, repr(cfg.terrain), str(cfg.width), str(cfg.height)]  # a raster: its sha256 inside
    if cfg.terrain.kind == "sea":
        parts += [repr(cfg.spawn_box), repr(cfg.hideouts_known), repr(cfg.hideouts_unknown)]
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


def _mask_from_circles_rule(cfg: DomainConfig) -> np.ndarray:
    """The plus-shaped mountain mask of each circle obstacle (prisoner_escape.md §3), [x, y] uint8."""
    mask = np.zeros((cfg.width, cfg.height), dtype=np.uint8)
    for circle in cfg.circles:
        cx, cy = int(circle.center[0]), int(circle.center[1])
        mask[cx - 48:cx + 49, cy - 97:cy + 98] = 1
        mask[cx - 96:cx + 98, cy - 48:cy + 49] = 1
    return mask


def _build_layers(cfg: DomainConfig) -> dict[str, np.ndarray]:
    t = cfg.terrain
    if t.kind == "sea":
        hideouts = np.asarray(cfg.hideouts_known + cfg.hideouts_unknown, dtype=np.float64)
        land, cv = terrain.sea_layers(cfg.width, cfg.height, t, cfg.spawn_box, hideouts)
        return {"visibility": cv, "land": land, "land_distance": terrain.distance_to(land)}
    builders = {
        "value_noise": terrain.visibility_value_noise,
        "uniform": terrain.visibility_uniform,
        "fallback": terrain.visibility_fallback,
        "raster": terrain.visibility_raster,
    }
    return {"visibility": builders[t.kind](cfg.width, cfg.height, t)}


def load_layers(cfg: DomainConfig, use_cache: bool = True) -> dict[str, np.ndarray]:
    """Build (or read from the on-disk cache) the terrain layers of a domain."""
    if cfg.terrain.kind in ("uniform", "fallback", "raster"):
        return _build_layers(cfg)  # cheaper to build than to read
    path = cache_dir() / f"{cfg.terrain.kind}_{_terrain_key(cfg)}.npz"
    if use_cache and path.exists():
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError):
            pass  # a torn or foreign file: rebuild it
    layers = _build_layers(cfg)
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **layers)
        os.replace(tmp, path)
    return layers


def seeded_cameras(cfg: DomainConfig, spec: SeededCameras, blocked: np.ndarray,
                   land_distance: np.ndarray | None) -> tuple[Camera, ...]:
    """Draw a seeded camera layout on free cells (narco_interdiction.md §3.2, prisoner_escape.md §8)."""
    rng = np.random.default_rng(spec.seed)
    avoid = [c.center for c in cfg.circles] + list(cfg.hideouts_known + cfg.hideouts_unknown)
    chosen: list[tuple[float, float]] = []
    for _ in range(1_000_000):
        if len(chosen) >= spec.count:
            break
        x = int(rng.integers(0, cfg.width))
        y = int(rng.integers(0, cfg.height))
        if blocked[x, y]:
            continue
        if len(chosen) < spec.near_coast and (land_distance is None or land_distance[x, y] > spec.coast_distance):
            continue
        if spec.clearance > 0 and any(math.hypot(x - ax, y - ay) < spec.clearance for ax, ay in avoid):
            continue
        if any(math.hypot(x - cx, y - cy) < spec.min_spacing for cx, cy in chosen):
            continue
        chosen.append((float(x), float(y)))
    if len(chosen) < spec.count:
        raise terrain.RasterError("cameras.seeded", f"could not place {spec.count} seeded cameras with the given "
                                  f"spacing (placed {len(chosen)})")
    return tuple(Camera(x, y, known=False) for x, y in chosen)


def spawn_cells(cfg: DomainConfig, land: np.ndarray | None, land_distance: np.ndarray | None = None) -> np.ndarray:
    """The cells the evader may start on: the free cells of a polygon spawn region, or of a box that obstacles cut
    into, that keep the planners' clearance (``PLANNER_CLEARANCE``) from every obstacle: every path the planners
    draw keeps it, its first point included, so a start closer would have none. (0, 2) when the whole box is
    clear (then the engine draws x and y from the box itself)."""
    x0, x1, y0, y1 = cfg.spawn_box
    near = land_distance is not None and bool((land_distance[x0:x1 + 1, y0:y1 + 1] <= PLANNER_CLEARANCE).any())
    if cfg.spawn_polygon:
        region = terrain.polygon_cells(cfg.width, cfg.height, cfg.spawn_polygon)
    elif near or (land is not None and land[x0:x1 + 1, y0:y1 + 1].any()):
        region = np.zeros((cfg.width, cfg.height), dtype=np.uint8)
        region[x0:x1 + 1, y0:y1 + 1] = 1
    else:
        return np.zeros((0, 2), dtype=np.int64)
    if land is not None:
        region &= 1 - land
    if land_distance is not None:
        region &= (land_distance > PLANNER_CLEARANCE).astype(np.uint8)
    return np.argwhere(region != 0).astype(np.int64)


def build_world(cfg: DomainConfig, use_cache: bool = True) -> World:
    layers = load_layers(cfg, use_cache)
    land = layers.get("land")
    land_distance = layers.get("land_distance")
    if cfg.obstacles:
        obstacles = terrain.obstacle_mask(cfg.width, cfg.height, cfg.obstacles)
        land = obstacles if land is None else np.maximum(land, obstacles)
        land_distance = terrain.distance_to(land)
    blocked = land.copy() if land is not None else _mask_from_circles_rule(cfg)
    if land is not None and cfg.circles:
        blocked |= _mask_from_circles_rule(cfg)
    cameras = cfg.cameras
    if cfg.seeded_cameras is not None:
        cameras = cameras + seeded_cameras(cfg, cfg.seeded_cameras, blocked, land_distance)
    visibility = terrain.paint_regions(layers["visibility"], cfg.visibility_regions)
    return World(cfg, visibility, blocked, land, land_distance, cameras, spawn_cells(cfg, land, land_distance))


_WORLDS: dict[DomainConfig, World] = {}


def get_world(cfg: DomainConfig) -> World:
    """The world of a domain, built once per process."""
    world = _WORLDS.get(cfg)
    if world is None:
        world = _WORLDS[cfg] = build_world(cfg)
    return world
