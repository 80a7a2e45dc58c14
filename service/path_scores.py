"""``POST /v1/paths/score``: any path on a served domain, scored as plans are (``models.path_scoring``), with its
first violation, the cost of each segment and the zones it crosses."""

from __future__ import annotations

import math

import numpy as np

from models.diffusion.geometry import dense_weights, densify
from models.path_scoring import path_costs, path_pixels

from .costmaps import Costmaps, default_costmap_id, zone_mask
from .errors import invalid
from .schemas.path import PathScore, PathScoreRequest, Violation, ZoneCrossing
from .served_models import ServedDomain, ServedModels

FAR_OFF_MAPS = 100  # [O] how far off the map a scored waypoint may lie, in map lengths

class PathScores:
    def __init__(self, served: ServedModels, costmaps: Costmaps) -> None:
        self.served = served
        self.costmaps = costmaps

    def score(self, req: PathScoreRequest) -> PathScore:
        dom = self.served.domain(req.domain)
        cm = self.costmaps.get(req.costmap_id or default_costmap_id(req.domain))
        if cm.domain != req.domain:
            raise invalid("costmap_domain", f"costmap {cm.id!r} belongs to {cm.domain!r}, not {req.domain!r}",
                          "costmap_id")
        grid, live = self.costmaps.effective(cm)
        path = np.asarray(req.waypoints, dtype=np.float64)[None]
        # Off the map is a violation to report, but from ~1e308 the length overflows to infinity (answered as null)
        reach = FAR_OFF_MAPS * max(dom.config.width, dom.config.height)
        far = np.flatnonzero(np.abs(path[0]).max(axis=1) > reach)
        if far.size:
            raise invalid("off_map", f"waypoints.{far[0]} lies more than {reach:,.0f} cells ({FAR_OFF_MAPS} map "
                          "lengths) off the map: too far to score", f"waypoints.{far[0]}")
        cost, length = path_costs(path, grid, cm.resolution)
        row, col, _ = path_pixels(path, grid.shape, cm.resolution)
        values = np.ascontiguousarray(grid, dtype=np.float64)[row[0], col[0]]
        seg_of_point = dense_weights(path.shape[1])[0]  # each dense point's segment
        segment_costs = [float(values[seg_of_point == s].sum() * length[0]) for s in range(path.shape[1] - 1)]
        dense = densify(path)[0]
        masks = {z.id: zone_mask(z, *grid.shape, cm.resolution)[row[0], col[0]] for z in live}
        step = np.hypot(*np.diff(dense, axis=0).T)  # the length between dense point j and j + 1
        zones = [ZoneCrossing(zone=z.id, impassable=z.impassable,
                              length=float((step * (masks[z.id][1:] | masks[z.id][:-1])).sum()))
                 for z in live if masks[z.id].any()]
        violation = first_violation(dom, dense, seg_of_point, live, masks)
        return PathScore(valid=violation is None, violation=violation, length=float(length[0]), cost=float(cost[0]),
                         expected_detections=dom.expected(cm.source, live, float(cost[0])),
                         segment_costs=segment_costs, zones=zones, costmap_id=cm.id, costmap_version=cm.version)


def first_violation(dom: ServedDomain, dense: np.ndarray, seg_of_point: np.ndarray, live: list,
                    masks: dict) -> Violation | None:
    """The first violation along the dense points (None: valid): off the map, in an obstacle, in an impassable
    zone (the plans' rules: the domain's obstacle clearance and land, and the live impassable zones)."""
    cfg, world, g = dom.config, dom.world, dom.planner.geometry
    hard = [z for z in live if z.impassable]
    for j, (x, y) in enumerate(dense):
        at, seg = (float(x), float(y)), int(seg_of_point[j])
        if not (0 <= x <= cfg.width - 1 and 0 <= y <= cfg.height - 1):
            return Violation(kind="off_map", segment=seg, at=at)
        near_circle = any(math.hypot(x - cx, y - cy) <= g.obstacle_clearance for cx, cy in g.circles)
        if near_circle or (world.land is not None and world.land[int(x), int(y)]):
            return Violation(kind="obstacle", segment=seg, at=at)
        for z in hard:
            if masks[z.id][j]:
                return Violation(kind="impassable_zone", segment=seg, at=at, zone=z.id)
    return None
