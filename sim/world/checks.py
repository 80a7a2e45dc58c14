"""Checks a world must pass before anything is trained on it, on its built layers.

A world file can be valid TOML with every value in range and still be unplayable: a hideout inside a polygon, a
spawn box under a building, a harbour basin no channel reaches. These checks find that in about a second, so a fit
does not discover it an hour later as an RRT* that never finds a path.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..domains.config import DomainConfig
from ..domains.world_file import WorldFileError, key_line, load_world_file
from . import World, build_world
from .terrain import RasterError

# RRT* (models.dataset, the scripted baselines) keeps this far from obstacles; a route must exist at that clearance.
PLANNER_CLEARANCE = 20.0


def checked_world(path: str | Path) -> tuple[DomainConfig, World]:
    """A world file read, built and checked, or a ``WorldFileError`` that names every problem's key and its line in
    this file: its values, its rasters (unreadable, of the wrong shape or range), and what ``world_problems`` finds.
    Nothing is written anywhere, so a caller can check before it creates a thing."""
    cfg = load_world_file(Path(path))
    try:
        world = build_world(cfg)
    except RasterError as exc:
        raise WorldFileError(path, [(exc.field, key_line(path, exc.field), exc.message)]) from None
    problems = world_problems(cfg, world)
    if problems:
        raise WorldFileError(path, [(k, key_line(path, k), m) for k, m in problems])
    return cfg, world


def world_problems(cfg: DomainConfig, world: World | None = None) -> list[tuple[str, str]]:
    """(world-file key, message) for every problem of a built world; empty when it is playable."""
    world = world or build_world(cfg)
    land = world.land
    problems: list[tuple[str, str]] = []
    candidates = [("hideouts.known", i, h) for i, h in enumerate(cfg.hideouts_known)] + \
                 [("hideouts.unknown", i, h) for i, h in enumerate(cfg.hideouts_unknown)]
    if land is not None and cfg.evader_avoids_land:
        for key, i, (x, y) in candidates:
            if land[int(x), int(y)]:
                problems.append((f"{key}[{i}]", f"{cfg.where(x, y)} is inside an obstacle"))
    x0, x1, y0, y1 = cfg.spawn_box
    cut = cfg.spawn_polygon or (land is not None and land[x0:x1 + 1, y0:y1 + 1].any())
    if cut and len(world.spawn_cells) == 0:
        what = "polygon" if cfg.spawn_polygon else "rect"
        problems.append((f"spawn.{what}", "holds no free cell (empty, or entirely inside obstacles)"))
        return problems
    if problems or land is None or world.land_distance is None or not cfg.evader_avoids_land:
        return problems
    problems += _unreachable(cfg, world, candidates)
    return problems


def _unreachable(cfg: DomainConfig, world: World, candidates: list) -> list[tuple[str, str]]:
    """Hideouts that no route from the spawn region reaches, keeping the planner's clearance from obstacles."""
    assert world.land_distance is not None
    open_cells = (world.land_distance > PLANNER_CLEARANCE).astype(np.uint8)
    _, labels = cv2.connectedComponents(np.ascontiguousarray(open_cells.T), connectivity=8)  # (row = y, col = x)
    labels = labels.T
    if len(world.spawn_cells):
        at_start = labels[world.spawn_cells[:, 0], world.spawn_cells[:, 1]]
    else:
        x0, x1, y0, y1 = cfg.spawn_box
        at_start = labels[x0:x1 + 1, y0:y1 + 1]
    reachable = set(np.unique(at_start).tolist()) - {0}
    if not reachable:
        return [("spawn", f"every start cell is within {cfg.length(PLANNER_CLEARANCE)} of an obstacle; no route can "
                          "leave it at the planner's clearance")]
    out = []
    r = int(np.ceil(cfg.reach_radius))
    for key, i, (x, y) in candidates:
        xa, xb = max(0, int(x) - r), min(cfg.width, int(x) + r + 1)
        ya, yb = max(0, int(y) - r), min(cfg.height, int(y) + r + 1)
        gx, gy = np.meshgrid(np.arange(xa, xb), np.arange(ya, yb), indexing="ij")
        disc = (gx - x) ** 2 + (gy - y) ** 2 <= cfg.reach_radius ** 2
        near = set(np.unique(labels[xa:xb, ya:yb][disc]).tolist())
        if not near & reachable:
            out.append((f"{key}[{i}]", f"{cfg.where(x, y)} cannot be reached from the spawn region (no route "
                                       f"keeps {cfg.length(PLANNER_CLEARANCE)} from the obstacles)"))
    return out
