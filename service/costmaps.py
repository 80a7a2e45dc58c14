"""Costmaps: grids of detection risk in [0, 1] (row 0 = top of the map), zones on top, and path scoring.

Effective map = max(base grid, rasterised active zones) (method.md §7). Scoring (method.md §6): a candidate's 100
dense points, truncated to cells, read pixel (col = x // res, row = rows - 1 - y // res, clipped); cost = sum of
the pixel values × the dense path's length; lowest wins among valid candidates. Impassable zones also invalidate
any candidate with a dense point inside.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from datetime import UTC, datetime

import cv2
import numpy as np

from models.checkpoint import CheckpointError
from models.costmap import RESOLUTION, costmap_path, load_costmap, obstacle_grid, path_pixels
from sim.domains import DomainConfig
from sim.world import World

from .schemas.costmap import Zone


@dataclass
class Costmap:
    id: str
    domain: str
    grid: np.ndarray  # float64 (rows, cols), row 0 = top
    resolution: float
    version: int = 1
    source: str = "uploaded"
    zones: list[Zone] = field(default_factory=list)
    updated_at: datetime = field(default_factory=lambda: datetime.now(UTC))

    @property
    def etag(self) -> str:
        return f'"{self.id}-v{self.version}"'


@dataclass(frozen=True)
class DefaultGrid:
    grid: np.ndarray
    resolution: float
    source: str
    manifest: dict | None  # the learned costmap's manifest; None for the obstacle-only stand-in
    problem: str | None = None  # why a shipped learned costmap is not served (a damaged file)


def default_grid(cfg: DomainConfig, world: World) -> DefaultGrid:
    """The domain's default costmap: the shipped learned costmap (models.costmap) if there is one, else the
    obstacle-only map (0 everywhere, 1 on the obstacle pixels). A shipped file that does not load is not a quiet
    downgrade: it is logged and reported (``problem``), and the stand-in is labelled as one."""
    path = costmap_path(cfg.name)
    try:
        grid, resolution, manifest = load_costmap(cfg.name)
    except CheckpointError as exc:
        problem = None
        if path.exists() or path.with_suffix(".json").exists():
            problem = f"learned costmap {path.name} not served: {exc}"
            logging.getLogger("service").error("%s; serving the obstacle-only stand-in", problem)
        return DefaultGrid(obstacle_grid(cfg, world), RESOLUTION,
                           "obstacle-only default (no learned costmap shipped)" if problem is None else
                           "obstacle-only stand-in (the shipped learned costmap is damaged)", None, problem)
    return DefaultGrid(grid, resolution,
                       f"learned from rollouts ({manifest['weights']}, sha256 {manifest['sha256'][:12]})", manifest)


def zone_mask(zone: Zone, rows: int, cols: int, resolution: float) -> np.ndarray:
    """Pixels whose centre lies inside the zone (world cells, y up)."""
    xs = (np.arange(cols) + 0.5) * resolution
    ys = (rows - 1 - np.arange(rows) + 0.5) * resolution
    if zone.shape == "circle":
        assert zone.center is not None and zone.radius is not None
        return np.hypot(xs[None, :] - zone.center[0], ys[:, None] - zone.center[1]) <= zone.radius
    assert zone.points is not None
    pts = np.array([(x / resolution, rows - y / resolution) for x, y in zone.points], dtype=np.float64)
    mask = np.zeros((rows, cols), dtype=np.uint8)
    cv2.fillPoly(mask, [np.rint(pts * 16).astype(np.int32).reshape(-1, 1, 2)], 1, shift=4)
    return mask.astype(bool)


def active_zones(zones: list[Zone], now: datetime | None = None) -> list[Zone]:
    now = now or datetime.now(UTC)
    return [z for z in zones if z.expires_at is None or _aware(z.expires_at) > now]


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def effective_grid(cm: Costmap, now: datetime | None = None) -> tuple[np.ndarray, list[Zone]]:
    grid = cm.grid.copy()
    live = active_zones(cm.zones, now)
    rows, cols = grid.shape
    for z in live:
        m = zone_mask(z, rows, cols, cm.resolution)
        grid[m] = np.maximum(grid[m], 1.0 if z.impassable else z.cost)
    return grid, live


def blocked_by(paths: np.ndarray, shape: tuple[int, int], resolution: float, hard: list[Zone]) -> np.ndarray:
    """Per path: does a dense point fall in an impassable zone. (The cost itself is ``models.costmap.path_costs``,
    the scoring the benchmark and the costmap study use too.)"""
    blocked = np.zeros(len(paths), dtype=bool)
    if hard:
        row, col, _ = path_pixels(paths, shape, resolution)
        for z in hard:
            blocked |= zone_mask(z, *shape, resolution)[row, col].any(axis=1)
    return blocked
