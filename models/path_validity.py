"""Path validity, exactly: one rule for every path the service returns or scores.

A path is a polyline of waypoints (x, y) in cells. It is **valid** when every waypoint lies on the map
([0, width - 1] x [0, height - 1], so every segment does) and every point of every segment keeps *more than* its
keep-out distance from every obstacle:

- a disc ``(x, y, r)``: the exact distance from the segment to the centre, minus r (a circle obstacle of the paper's
  Prisoner domain is a disc of radius 0 with the keep-out 140);
- a polygon (a closed region, its boundary included): 0 when the segment touches or enters it, else the smallest
  distance between the segment and an edge;
- land of a raster: each land cell (i, j) is the closed unit square centred on (i, j), as the simulator reads it
  (``round``); the exact distance from the segment to the nearest such square.

**Touching is crossing**: a distance equal to the keep-out is a violation (so a path along a zone's edge, keep-out 0,
crosses it). The arithmetic is float64; "equal" means within ``TOUCHING`` (1e-9 cells), which every margin has
taken off already, so that a tangent constructed in floating point counts as the touch it is meant to be.

The raster's distance field only bounds the work (a conservative prefilter: a stretch of segment whose lower bound
clears the keep-out by a margin is not examined further); near land the distance is computed exactly against the
boundary cells. The diffusion planner's sampling, the classical planner's routes, every candidate, alternative,
best path, ``/v1/paths/score``, ``remaining_valid`` and the start and hideout checks all go through
``Obstacles.segment_margins``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

# Margins are exact below this many cells; above it a margin is only known to be at least this (land: the
# prefilter's reach is the keep-out plus this).
EXACT_BELOW = 4.0
_BUCKET = 16  # cells a side of the land's boundary-cell buckets
_PIECE = 8.0  # cells: the longest stretch of segment examined exactly against the buckets at once
TOUCHING = 1e-9  # cells: a distance within this of the keep-out is a touch, and so a violation

# What a segment's worst margin was against (``segment_margins``' second array)
CLEAR, OFF, DISC, POLYGON, LAND = 0, 1, 2, 3, 4


@njit(cache=True, nogil=True)
def _point_segment(px, py, ax, ay, bx, by):
    ex, ey = bx - ax, by - ay
    seg = ex * ex + ey * ey
    t = 0.0 if seg == 0.0 else min(max(((px - ax) * ex + (py - ay) * ey) / seg, 0.0), 1.0)
    return math.hypot(px - ax - t * ex, py - ay - t * ey)


@njit(cache=True, nogil=True)
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True, nogil=True)
def _segments_meet(ax, ay, bx, by, cx, cy, dx, dy):
    """Do the closed segments ab and cd share a point (a crossing, a touch, or a collinear overlap)?"""
    o1, o2 = _orient(ax, ay, bx, by, cx, cy), _orient(ax, ay, bx, by, dx, dy)
    o3, o4 = _orient(cx, cy, dx, dy, ax, ay), _orient(cx, cy, dx, dy, bx, by)
    if ((o1 > 0 and o2 < 0) or (o1 < 0 and o2 > 0)) and ((o3 > 0 and o4 < 0) or (o3 < 0 and o4 > 0)):
        return True
    # a touch or a collinear overlap: one end lies on the other segment (its distance to it is 0)
    return (_point_segment(cx, cy, ax, ay, bx, by) == 0.0 or _point_segment(dx, dy, ax, ay, bx, by) == 0.0
            or _point_segment(ax, ay, cx, cy, dx, dy) == 0.0 or _point_segment(bx, by, cx, cy, dx, dy) == 0.0)


@njit(cache=True, nogil=True)
def _segment_segment(ax, ay, bx, by, cx, cy, dx, dy):
    """The distance between the closed segments ab and cd."""
    if _segments_meet(ax, ay, bx, by, cx, cy, dx, dy):
        return 0.0
    return min(_point_segment(ax, ay, cx, cy, dx, dy), _point_segment(bx, by, cx, cy, dx, dy),
               _point_segment(cx, cy, ax, ay, bx, by), _point_segment(dx, dy, ax, ay, bx, by))


@njit(cache=True, nogil=True)
def _point_box(px, py, x0, y0, x1, y1):
    return math.hypot(max(x0 - px, 0.0, px - x1), max(y0 - py, 0.0, py - y1))


@njit(cache=True, nogil=True)
def _segment_enters_box(ax, ay, bx, by, x0, y0, x1, y1):
    """Does the closed segment ab share a point with the closed box (Liang-Barsky clipping)?"""
    t0, t1 = 0.0, 1.0
    ex, ey = bx - ax, by - ay
    for p, q in ((-ex, ax - x0), (ex, x1 - ax), (-ey, ay - y0), (ey, y1 - ay)):
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            r = q / p
            if p < 0.0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
            if t0 > t1:
                return False
    return True


@njit(cache=True, nogil=True)
def _segment_box(ax, ay, bx, by, x0, y0, x1, y1):
    """The distance between the closed segment ab and the closed box [x0, x1] x [y0, y1]."""
    if _segment_enters_box(ax, ay, bx, by, x0, y0, x1, y1):
        return 0.0
    # apart: the nearest pair has an end of the segment or a corner of the box in it
    return min(_point_box(ax, ay, x0, y0, x1, y1), _point_box(bx, by, x0, y0, x1, y1),
               _point_segment(x0, y0, ax, ay, bx, by), _point_segment(x1, y0, ax, ay, bx, by),
               _point_segment(x0, y1, ax, ay, bx, by), _point_segment(x1, y1, ax, ay, bx, by))


@njit(cache=True, nogil=True)
def _inside_ring(px, py, verts, s, e):
    """Even-odd rule: is the point inside the ring verts[s:e] (its boundary is left to the edges' distance)."""
    inside = False
    j = e - 1
    for i in range(s, e):
        xi, yi, xj, yj = verts[i, 0], verts[i, 1], verts[j, 0], verts[j, 1]
        if (yi > py) != (yj > py) and px < (xj - xi) * (py - yi) / (yj - yi) + xi:
            inside = not inside
        j = i
    return inside


@njit(cache=True, nogil=True)
def _segment_polygon(ax, ay, bx, by, verts, s, e):
    """The distance between the closed segment ab and the closed polygon verts[s:e] (0 when it touches or enters)."""
    if _inside_ring(ax, ay, verts, s, e):
        return 0.0
    d = np.inf
    j = e - 1
    for i in range(s, e):
        d = min(d, _segment_segment(ax, ay, bx, by, verts[j, 0], verts[j, 1], verts[i, 0], verts[i, 1]))
        if d == 0.0:
            return 0.0
        j = i
    return d


@njit(cache=True, nogil=True)
def _cell_of(v, n):
    return min(max(int(round(v)), 0), n - 1)


@njit(cache=True, nogil=True)
def _land_distance(ax, ay, bx, by, land, distance, starts, cells, reach):
    """The distance from segment ab to the nearest land square, exact when below ``reach``, else ``reach``.

    ``distance``: from each cell centre to the nearest land cell centre. Walks along the segment: where the lower
    bound it gives at a point clears ``reach`` by δ, every point
    within δ is clear too and the walk jumps ahead by δ; elsewhere a stretch of at most ``_PIECE`` cells is measured
    exactly against the boundary cells of the buckets around it (the nearest land square to a point off land is
    always a boundary cell, one with a water neighbour; a stretch on land starts in a land cell)."""
    nx, ny = land.shape
    bx_n, by_n = (nx + _BUCKET - 1) // _BUCKET, (ny + _BUCKET - 1) // _BUCKET
    length = math.hypot(bx - ax, by - ay)
    ux, uy = ((bx - ax) / length, (by - ay) / length) if length > 0.0 else (0.0, 0.0)
    best = reach
    t = 0.0
    while t <= length:
        px, py = ax + ux * t, ay + uy * t
        # from a point of cell c to the nearest land square: at least distance[c] - 1.42 (p is within 0.71 of c's
        # centre, a land square's points within 0.71 of its centre); 1.5 and a relative 1e-4 absorb float32 rounding
        d = distance[_cell_of(px, nx), _cell_of(py, ny)]
        slack = d - 1.5 - 1e-4 * d - reach
        if slack > 0.5:  # every point within ``slack`` of p is at least ``reach`` from land
            t += slack
            continue
        t_end = min(t + _PIECE, length)  # measure [t, t_end] exactly
        sx, sy, ex, ey = px, py, ax + ux * t_end, ay + uy * t_end
        if t_end == length:
            ex, ey = bx, by
        if land[_cell_of(sx, nx), _cell_of(sy, ny)] != 0:
            return 0.0
        lo_x = min(max(int((min(sx, ex) - reach - 0.5) // _BUCKET), 0), bx_n - 1)
        hi_x = min(max(int((max(sx, ex) + reach + 0.5) // _BUCKET), 0), bx_n - 1)
        lo_y = min(max(int((min(sy, ey) - reach - 0.5) // _BUCKET), 0), by_n - 1)
        hi_y = min(max(int((max(sy, ey) + reach + 0.5) // _BUCKET), 0), by_n - 1)
        for u in range(lo_x, hi_x + 1):
            for v in range(lo_y, hi_y + 1):
                k = u * by_n + v
                for c in range(starts[k], starts[k + 1]):
                    cx, cy = cells[c, 0], cells[c, 1]
                    # the gap between the square and the stretch's box bounds the distance from below
                    gx = max(cx - 0.5 - max(sx, ex), 0.0, min(sx, ex) - cx - 0.5)
                    gy = max(cy - 0.5 - max(sy, ey), 0.0, min(sy, ey) - cy - 0.5)
                    if gx >= best or gy >= best or gx * gx + gy * gy >= best * best:
                        continue
                    d = _segment_box(sx, sy, ex, ey, cx - 0.5, cy - 0.5, cx + 0.5, cy + 0.5)
                    if d < best:
                        best = d
                        if d == 0.0:
                            return 0.0
        if t_end >= length:
            break
        t = t_end
    return best


@njit(cache=True, nogil=True)
def _margins(paths, width, height, discs, verts, rings, ring_keep, ring_box, land, distance, starts, cells, land_keep,
             use_land, margin, kind, which):
    """Per path and segment: the margin (distance minus keep-out minus ``TOUCHING``; at most ``EXACT_BELOW``), what
    it is against (``kind``) and which shape (``which``: the disc, the polygon, or -1 for land or the map's edge)."""
    n, w = paths.shape[0], paths.shape[1]
    for b in range(n):
        for i in range(w - 1):
            ax, ay, bx, by = paths[b, i, 0], paths[b, i, 1], paths[b, i + 1, 0], paths[b, i + 1, 1]
            if not (0.0 <= ax <= width - 1 and 0.0 <= ay <= height - 1 and 0.0 <= bx <= width - 1
                    and 0.0 <= by <= height - 1):  # NaN fails too
                margin[b, i], kind[b, i], which[b, i] = -np.inf, OFF, -1
                continue
            m, k, s = EXACT_BELOW, CLEAR, -1
            for d in range(discs.shape[0]):
                got = _point_segment(discs[d, 0], discs[d, 1], ax, ay, bx, by) - discs[d, 2] - discs[d, 3] - TOUCHING
                if got < m:
                    m, k, s = got, DISC, d
            for p in range(ring_keep.shape[0]):
                # the boxes' gap bounds the distance from below: a polygon farther than the margin so far is skipped
                gap = math.hypot(max(ring_box[p, 0] - max(ax, bx), 0.0, min(ax, bx) - ring_box[p, 2]),
                                 max(ring_box[p, 1] - max(ay, by), 0.0, min(ay, by) - ring_box[p, 3]))
                if gap - ring_keep[p] >= m:
                    continue
                got = _segment_polygon(ax, ay, bx, by, verts, rings[p], rings[p + 1]) - ring_keep[p] - TOUCHING
                if got < m:
                    m, k, s = got, POLYGON, p
            if use_land:
                reach = land_keep + EXACT_BELOW
                got = _land_distance(ax, ay, bx, by, land, distance, starts, cells, reach) - land_keep - TOUCHING
                if got < m:
                    m, k, s = got, LAND, -1
            margin[b, i], kind[b, i], which[b, i] = m, k, s


@dataclass(frozen=True)
class LandCells:
    """A land raster ([x, y], non-zero = land) prepared for exact distances: its distance field (a lower bound, the
    prefilter) and its boundary cells bucketed ``_BUCKET`` cells a side."""

    land: np.ndarray
    keep: float  # the keep-out from land, cells
    distance: np.ndarray = field(repr=False)  # float32: from each cell centre to the nearest land cell centre
    starts: np.ndarray = field(repr=False)  # CSR over the buckets (x-major)
    cells: np.ndarray = field(repr=False)  # (k, 2) float64 boundary cells, bucket by bucket

    @classmethod
    def of(cls, land: np.ndarray, distance: np.ndarray, keep: float) -> LandCells:
        """``distance``: the Euclidean distance from each cell centre to the nearest land cell centre (float32, as
        ``sim.world.terrain.distance_to`` gives it)."""
        if land.dtype != np.uint8 or not land.flags.c_contiguous:  # a world's land is 0/1 uint8 already: no copy
            land = np.ascontiguousarray(land != 0, dtype=np.uint8)
        nx, ny = land.shape
        # the nearest land to a point on the map never lies past the map's edge: only water neighbours count
        water_next = np.zeros(land.shape, dtype=bool)
        water_next[1:, :] |= land[:-1, :] == 0
        water_next[:-1, :] |= land[1:, :] == 0
        water_next[:, 1:] |= land[:, :-1] == 0
        water_next[:, :-1] |= land[:, 1:] == 0
        boundary = (land != 0) & water_next
        xs, ys = np.nonzero(boundary)
        by_n = (ny + _BUCKET - 1) // _BUCKET
        bucket = (xs // _BUCKET) * by_n + ys // _BUCKET
        order = np.argsort(bucket, kind="stable")
        n_buckets = ((nx + _BUCKET - 1) // _BUCKET) * by_n
        starts = np.zeros(n_buckets + 1, dtype=np.int64)
        np.cumsum(np.bincount(bucket, minlength=n_buckets), out=starts[1:])
        cells = np.stack([xs[order], ys[order]], axis=1).astype(np.float64)
        return cls(land, float(keep), np.ascontiguousarray(distance, dtype=np.float32), starts, cells)


def _ring_boxes(verts: np.ndarray, rings: np.ndarray) -> np.ndarray:
    return np.array([[*verts[s:e].min(axis=0), *verts[s:e].max(axis=0)] for s, e in itertools.pairwise(rings)],
                    dtype=np.float64).reshape(-1, 4)


@dataclass(frozen=True)
class Obstacles:
    """Everything a path must keep clear of on one map: discs and polygons (each with its keep-out and a label that
    violations name) and optionally a land raster."""

    width: float
    height: float
    discs: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (n, 4): x, y, radius, keep-out
    verts: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # every polygon's vertices, one after another
    rings: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))  # p: verts[rings[p]:rings[p + 1]]
    ring_keep: np.ndarray = field(default_factory=lambda: np.zeros(0))
    land: LandCells | None = None
    disc_labels: tuple[str, ...] = ()
    polygon_labels: tuple[str, ...] = ()

    @classmethod
    def of(cls, width: float, height: float, discs: Sequence[tuple[float, float, float, float]] = (),
           polygons: Sequence[tuple[Sequence[Sequence[float]], float]] = (), land: LandCells | None = None,
           disc_labels: Sequence[str] = (), polygon_labels: Sequence[str] = ()) -> Obstacles:
        """``discs``: (x, y, radius, keep-out); ``polygons``: (vertices, keep-out)."""
        verts = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p, _ in polygons]
        rings = np.zeros(len(verts) + 1, dtype=np.int64)
        np.cumsum([len(v) for v in verts], out=rings[1:])
        return cls(float(width), float(height), np.asarray(discs, dtype=np.float64).reshape(-1, 4),
                   np.concatenate(verts) if verts else np.zeros((0, 2)), rings,
                   np.array([k for _, k in polygons], dtype=np.float64), land,
                   tuple(disc_labels) or tuple(f"disc {i}" for i in range(len(discs))),
                   tuple(polygon_labels) or tuple(f"polygon {i}" for i in range(len(polygons))))

    @cached_property
    def _ring_box(self) -> np.ndarray:
        return _ring_boxes(self.verts, self.rings)

    def segment_margins(self, paths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, W, 2) paths -> per segment (N, W - 1): the margin in cells (> 0: clear; exact below ``EXACT_BELOW``,
        else that bound), what the worst margin is against (``CLEAR``, ``OFF``, ``DISC``, ``POLYGON``, ``LAND``)
        and which disc or polygon (-1 otherwise)."""
        paths = np.ascontiguousarray(paths, dtype=np.float64)
        n, w = paths.shape[:2]
        margin = np.empty((n, max(w - 1, 0)))
        kind = np.empty((n, max(w - 1, 0)), dtype=np.int8)
        which = np.empty((n, max(w - 1, 0)), dtype=np.int64)
        land = self.land
        _margins(paths, self.width, self.height, self.discs, self.verts, self.rings, self.ring_keep, self._ring_box,
                 land.land if land else _NO_LAND, land.distance if land else _NO_DISTANCE,
                 land.starts if land else _NO_STARTS, land.cells if land else _NO_CELLS,
                 land.keep if land else 0.0, land is not None, margin, kind, which)
        return margin, kind, which

    def clearance(self, paths: np.ndarray) -> np.ndarray:
        """(N, W, 2) -> (N,): each path's smallest margin (> 0: valid; -inf: off the map)."""
        paths = np.asarray(paths, dtype=np.float64)
        if paths.shape[1] == 1:  # a single point: its zero-length segment
            paths = np.repeat(paths, 2, axis=1)
        margin = self.segment_margins(paths)[0]
        return margin.min(axis=1) if margin.shape[1] else np.full(len(paths), EXACT_BELOW)

    def point_margin(self, point: Sequence[float]) -> tuple[float, int, int]:
        """A point's margin, what it is against and which shape (as ``segment_margins``)."""
        p = np.asarray(point, dtype=np.float64).reshape(1, 1, 2)
        m, k, s = self.segment_margins(np.repeat(p, 2, axis=1))
        return float(m[0, 0]), int(k[0, 0]), int(s[0, 0])

    def keep_out(self, kind: int, which: int) -> float:
        """A shape's keep-out distance, cells."""
        if kind == DISC:
            return float(self.discs[which, 3])
        if kind == POLYGON:
            return float(self.ring_keep[which])
        return self.land.keep if kind == LAND and self.land is not None else 0.0

    def label(self, kind: int, which: int) -> str:
        """A violation's shape in words."""
        if kind == DISC:
            return self.disc_labels[which]
        if kind == POLYGON:
            return self.polygon_labels[which]
        return "land" if kind == LAND else "the map's edge" if kind == OFF else "nothing"


_NO_LAND = np.zeros((1, 1), dtype=np.uint8)
_NO_DISTANCE = np.zeros((1, 1), dtype=np.float32)
_NO_STARTS = np.zeros(2, dtype=np.int64)
_NO_CELLS = np.zeros((0, 2))


def disc_inside_length(a: np.ndarray, b: np.ndarray, centre: Sequence[float], radius: float) -> float:
    """The length of segment ab inside the closed disc."""
    d = b - a
    f = a - np.asarray(centre, dtype=np.float64)
    qa, qb, qc = float(d @ d), 2.0 * float(f @ d), float(f @ f) - radius * radius
    if qa == 0.0:
        return 0.0
    disc = qb * qb - 4 * qa * qc
    if disc <= 0.0:
        return 0.0
    r = math.sqrt(disc)
    t0, t1 = max((-qb - r) / (2 * qa), 0.0), min((-qb + r) / (2 * qa), 1.0)
    return max(t1 - t0, 0.0) * math.sqrt(qa)


def polygon_inside_length(a: np.ndarray, b: np.ndarray, verts: np.ndarray) -> float:
    """The length of segment ab inside the closed polygon (its boundary included, as touching is crossing): split
    where it meets an edge, keep the pieces whose middle is inside or on the boundary."""
    d = b - a
    ts = [0.0, 1.0]
    for p, q in zip(verts, np.roll(verts, -1, axis=0), strict=True):
        e = q - p
        den = d[0] * e[1] - d[1] * e[0]
        if den == 0.0:
            continue
        w = p - a
        t = (w[0] * e[1] - w[1] * e[0]) / den
        u = (w[0] * d[1] - w[1] * d[0]) / den
        if 0.0 < t < 1.0 and 0.0 <= u <= 1.0:
            ts.append(float(t))
    ts.sort()
    total = 0.0
    for t0, t1 in itertools.pairwise(ts):
        mid = a + d * (t0 + t1) / 2
        if (_inside_ring(float(mid[0]), float(mid[1]), verts, 0, len(verts))
                or _segment_polygon(mid[0], mid[1], mid[0], mid[1], verts, 0, len(verts)) <= TOUCHING):
            total += (t1 - t0) * float(np.hypot(*d))
    return total
