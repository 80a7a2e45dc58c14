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
from . import PLANNER_CLEARANCE, World, build_world
from .terrain import RasterError


def checked_world(path: str | Path, use_cache: bool = True) -> tuple[DomainConfig, World]:
    """A world file read, built and checked, or a ``WorldFileError`` that names every problem's key and its line in
    this file: its values, its rasters (unreadable, of the wrong shape or range), and what ``world_problems`` finds.
    ``use_cache=False``: nothing is written anywhere (a generated terrain is not kept in the cache either), so a
    caller can check before it creates a thing."""
    cfg = load_world_file(Path(path))
    try:
        world = build_world(cfg, use_cache)
    except RasterError as exc:
        raise WorldFileError(path, [(exc.field, key_line(path, exc.field), exc.message)]) from None
    except (ValueError, ArithmeticError, MemoryError, cv2.error) as exc:  # a recipe no layer can be built from
        key = "visibility.recipe" if cfg.terrain.kind in ("value_noise", "sea") else "visibility"
        raise WorldFileError(path, [(key, key_line(path, key), f"the layers cannot be built: "
                                     f"{type(exc).__name__}: {str(exc)[:200]}")]) from None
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
    near = world.land_distance is not None and (world.land_distance[x0:x1 + 1, y0:y1 + 1] <= PLANNER_CLEARANCE).any()
    cut = cfg.spawn_polygon or near
    if cut and len(world.spawn_cells) == 0:
        what = "polygon" if cfg.spawn_polygon else "rect"
        problems.append((f"spawn.{what}", f"holds no free cell {cfg.length(PLANNER_CLEARANCE)} clear of the "
                                          "obstacles (the planners' clearance: the evader starts only there)"))
        return problems
    if problems or land is None or world.land_distance is None or not cfg.evader_avoids_land:
        return problems
    problems += _unreachable(cfg, world, candidates)
    return problems


def _unreachable(cfg: DomainConfig, world: World, candidates: list) -> list[tuple[str, str]]:
    """Hideouts that no path of the planners can end on: closer to an obstacle than their clearance (every point
    of a path keeps it, its last included), or in no region of clear cells that the spawn region's reach."""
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
    out = []
    for key, i, (x, y) in candidates:
        cell = labels[min(int(x), cfg.width - 1), min(int(y), cfg.height - 1)]
        if cell == 0:
            gap = float(world.land_distance[min(int(x), cfg.width - 1), min(int(y), cfg.height - 1)])
            out.append((f"{key}[{i}]", f"{cfg.where(x, y)} is {cfg.length(gap)} from an obstacle; the planners' "
                                       f"paths keep {cfg.length(PLANNER_CLEARANCE)} from every obstacle, their ends "
                                       "included: move it farther away"))
        elif cell not in reachable:
            out.append((f"{key}[{i}]", f"{cfg.where(x, y)} cannot be reached from the spawn region: every route "
                                       f"passes a gap narrower than twice the planners' clearance of "
                                       f"{cfg.length(PLANNER_CLEARANCE)} (or none leads there)"))
    return out


def describe_world(cfg: DomainConfig, world: World) -> str:
    """What a world file was understood to mean, in the engine's units and in the user's."""
    cell, step = cfg.cell_size_m, cfg.step_s

    def kmh(cells_per_step: float) -> str:
        return f"{cells_per_step:.4g} cells/step ({cells_per_step * cell / step * 3.6:.4g} km/h)"

    x0, x1, y0, y1 = cfg.spawn_box
    lines = [
        f"{cfg.name}: {cfg.width} x {cfg.height} cells of {cell:g} m ({cfg.width * cell / 1000:.3g} x "
        f"{cfg.height * cell / 1000:.3g} km), {step:g} s per step, horizon {cfg.horizon} steps "
        f"({cfg.horizon * step / 3600:.3g} h)",
        f"evader: {kmh(cfg.evader_speed)}; starts in "
        + (f"a polygon of {len(cfg.spawn_polygon)} corners" if cfg.spawn_polygon else f"rect [{x0}, {y0}, {x1}, {y1}]")
        + (f" ({len(world.spawn_cells)} of its cells {cfg.length(PLANNER_CLEARANCE)} clear of obstacles)"
           if len(world.spawn_cells) else "")
        + f"; a hideout is reached within {cfg.reach_radius:.4g} cells ({cfg.reach_radius * cell:.4g} m)",
        f"hideouts: {len(cfg.hideouts_known)} known ({cfg.n_known_drawn} drawn), {len(cfg.hideouts_unknown)} "
        f"unknown ({cfg.n_unknown_drawn} drawn)",
        f"cameras: {len(world.cameras)}, {sum(c.known for c in world.cameras)} of them known to the evader "
        f"(beta {cfg.camera_beta:g}), "
        + ("and one at the evader's start" if cfg.start_camera else "none at the evader's start"),
        f"obstacles: {int(world.blocked.sum())} blocked cells ({world.blocked.mean():.1%})",
        f"visibility: {cfg.terrain.kind}, {len(cfg.visibility_regions)} regions over it; c_v from "
        f"{float(world.visibility.min()):.2f} to {float(world.visibility.max()):.2f}, mean "
        f"{float(world.visibility.mean()):.2f}",
        "pursuers:",
    ]
    for p in cfg.pursuers:
        battery = f", {p.battery} steps on / {p.recharge} off" if p.battery else ""
        lines.append(f"  {p.name}: {kmh(p.max_speed)}, beta {p.beta:g}, evader_beta {p.evader_beta:g}, "
                     f"{'crosses' if not p.avoids_land else 'keeps off'} obstacles{battery}")
    return "\n".join(lines)
