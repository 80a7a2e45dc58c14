"""``POST /v1/paths/score``: any path on a served domain, scored as plans are (``models.path_scoring``), with its
first violation, the cost of each segment and the zones it crosses."""

from __future__ import annotations

import numpy as np

from models.diffusion.geometry import dense_weights
from models.path_scoring import path_pixels
from models.path_validity import OFF, Obstacles, disc_inside_length, polygon_inside_length
from models.planners import DENSE_POINTS

from .costmaps import Costmaps, blocked_by, default_costmap_id, zone_obstacles
from .errors import invalid
from .schemas.costmap import Zone
from .schemas.path import PathScore, PathScoreRequest, Violation, ZoneCrossing
from .served_models import ServedModels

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
        measure = dom.measure(cm.source)
        cost, length = measure.objective(path, grid, cm.resolution)
        row, col, _ = path_pixels(path, grid.shape, cm.resolution)
        # each dense point's share of the objective: its value read by the measure, plus its share of the price
        values = (measure.scale * np.ascontiguousarray(grid, dtype=np.float64)[row[0], col[0]] + measure.price)
        seg_of_point = dense_weights(path.shape[1])[0]  # each dense point's segment
        segment_costs = [float(values[seg_of_point == s].sum() / DENSE_POINTS * length[0])
                         for s in range(path.shape[1] - 1)]
        w, h = dom.config.width, dom.config.height
        zones = [ZoneCrossing(zone=z.id, impassable=z.impassable, length=inside_length(path[0], z))
                 for z in live if blocked_by(path, w, h, [z])[0]]  # touching counts
        violation = first_violation(dom.planner.geometry.obstacles, zone_obstacles(w, h, [z for z in live
                                                                                       if z.impassable]), path[0])
        expected = dom.expected(cm.source, live, float(cost[0] - measure.price * length[0])) if (
            measure.name == "hazard" and violation is None) else None
        return PathScore(valid=violation is None, violation=violation, length=float(length[0]), cost=float(cost[0]),
                         measure=measure.describe(), expected_detections=expected[0] if expected else None,
                         expected_detections_interval=expected[1] if expected else None,
                         segment_costs=segment_costs, zones=zones, costmap_id=cm.id, costmap_version=cm.version)


def inside_length(path: np.ndarray, zone: Zone) -> float:
    """Cells of the path inside a zone, exactly."""
    a, b = path[:-1], path[1:]
    if zone.shape == "circle":
        return float(sum(disc_inside_length(p, q, zone.center, zone.radius) for p, q in zip(a, b, strict=True)))
    verts = np.asarray(zone.points, dtype=np.float64)
    return float(sum(polygon_inside_length(p, q, verts) for p, q in zip(a, b, strict=True)))


def first_violation(obstacles: Obstacles, zones: Obstacles, path: np.ndarray) -> Violation | None:
    """The first violation along the path (None: valid), by the plans' own exact rule (``models.path_validity``):
    off the map, within an obstacle's keep-out (the domain's obstacle clearance, land), or touching an impassable
    zone. ``at`` is the first point of the offending segment, to a quarter of a cell, where the rule breaks."""
    points = path[None]
    if len(path) == 1:
        points = np.repeat(points, 2, axis=1)
    world, world_kind, _ = obstacles.segment_margins(points)
    zone, zone_kind, zone_which = zones.segment_margins(points)
    for seg in range(world.shape[1]):
        a, b = points[0, seg], points[0, seg + 1]
        if world_kind[0, seg] == OFF:
            inside = (a >= 0).all() and a[0] <= obstacles.width - 1 and a[1] <= obstacles.height - 1
            at = b if inside else a
            return Violation(kind="off_map", segment=seg, at=(float(at[0]), float(at[1])))
        for shapes, margin, what in ((obstacles, world, "obstacle"), (zones, zone, "impassable_zone")):
            if margin[0, seg] > 0:
                continue
            n = int(np.clip(np.ceil(np.hypot(*(b - a)) / 0.25), 2, 4096))
            probe = np.linspace(a, b, n)
            m = shapes.segment_margins(np.repeat(probe[:, None], 2, axis=1))[0][:, 0]
            hit = np.flatnonzero(m <= 0)
            at = probe[hit[0] if hit.size else int(np.argmin(m))]
            name = zones.label(int(zone_kind[0, seg]), int(zone_which[0, seg])) if what == "impassable_zone" else None
            return Violation(kind=what, segment=seg, at=(float(at[0]), float(at[1])), zone=name)
    return None
