"""Simple polygons: a ring of vertices whose edges meet only where consecutive edges share a vertex.

The test is exact: orientations are computed on the coordinates as fractions (floats convert to them without
rounding), so a vertex that lies on another edge, or two edges that overlap, is found however thin the polygon is.
Floats filter first (two edges whose boxes are apart cannot meet), so the fractions run only for the few pairs
that come close.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction

Point = tuple[float, float]


@dataclass(frozen=True)
class SelfCrossing:
    """Edge ``first`` (from vertex ``first`` to the next) meets edge ``second`` at or near ``at``."""

    first: int
    second: int
    at: Point

    def describe(self) -> str:
        return (f"the polygon crosses itself: its edge from vertex {self.first} meets the edge from vertex "
                f"{self.second} at ({self.at[0]:g}, {self.at[1]:g}); give the vertices in order around a boundary "
                "that does not cross itself")


def _orient(a: tuple[Fraction, Fraction], b: tuple[Fraction, Fraction], c: tuple[Fraction, Fraction]) -> int:
    v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    return (v > 0) - (v < 0)


def _within(a: tuple[Fraction, Fraction], b: tuple[Fraction, Fraction], c: tuple[Fraction, Fraction]) -> bool:
    """c, collinear with ab, lies on the closed segment ab."""
    return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])


def _meet(a, b, c, d) -> bool:
    """Do the closed segments ab and cd share a point?"""
    o1, o2, o3, o4 = _orient(a, b, c), _orient(a, b, d), _orient(c, d, a), _orient(c, d, b)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    return ((o1 == 0 and _within(a, b, c)) or (o2 == 0 and _within(a, b, d)) or (o3 == 0 and _within(c, d, a))
            or (o4 == 0 and _within(c, d, b)))


def _apart(p: Sequence[Point], i: int, j: int, n: int) -> bool:
    a, b, c, d = p[i], p[(i + 1) % n], p[j], p[(j + 1) % n]
    return (max(a[0], b[0]) < min(c[0], d[0]) or max(c[0], d[0]) < min(a[0], b[0])
            or max(a[1], b[1]) < min(c[1], d[1]) or max(c[1], d[1]) < min(a[1], b[1]))


def self_crossing(points: Sequence[Sequence[float]]) -> SelfCrossing | None:
    """The first pair of edges (in vertex order) of the ring ``points`` that meet where they should not, or None
    for a simple polygon. Repeated consecutive vertices (a ring closed by repeating its first vertex, say) are
    skipped, not counted as crossings; the indices answered are those of ``points``."""
    ring = [(float(x), float(y)) for x, y in points]
    keep = [k for k in range(len(ring)) if ring[k] != ring[k - 1]] if len(ring) > 1 else list(range(len(ring)))
    p = [ring[k] for k in keep]
    n = len(p)
    if n < 3:
        return None
    exact = [(Fraction(x), Fraction(y)) for x, y in p]
    for i in range(n):
        for j in range(i + 1, n):
            if _apart(p, i, j, n):
                continue
            a, b, c, d = exact[i], exact[(i + 1) % n], exact[j], exact[(j + 1) % n]
            if j == i + 1 or (i == 0 and j == n - 1):
                # neighbours share one vertex; they cross only by folding back along each other
                shared, u, v = (b, a, d) if j == i + 1 else (a, b, c)
                if _orient(u, shared, v) == 0 and (_within(shared, u, v) or _within(shared, v, u)):
                    return SelfCrossing(keep[i], keep[j], (float(shared[0]), float(shared[1])))
                continue
            if _meet(a, b, c, d):
                return SelfCrossing(keep[i], keep[j], _crossing_point(p[i], p[(i + 1) % n], p[j], p[(j + 1) % n]))
    return None


def _crossing_point(a: Point, b: Point, c: Point, d: Point) -> Point:
    """Where ab meets cd (for the message): their lines' intersection, or a shared end when they are parallel."""
    den = (b[0] - a[0]) * (d[1] - c[1]) - (b[1] - a[1]) * (d[0] - c[0])
    if den == 0:
        for q in (c, d, a, b):
            if min(a[0], b[0]) <= q[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= q[1] <= max(a[1], b[1]):
                return q
        return c
    t = ((c[0] - a[0]) * (d[1] - c[1]) - (c[1] - a[1]) * (d[0] - c[0])) / den
    return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
