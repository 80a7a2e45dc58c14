"""The classical planner: the cheapest route on a costmap's pixel grid.

The service answers with it where the diffusion planner was not trained (``models.training_support``) or where its
best sample is much worse, and the benchmark measures every answer against it (``benchmarks/fallback_planner.py``).

The objective is the line integral of ``cost + LENGTH_WEIGHT`` along the path, in cells: the costmap's risk, plus a
small price per cell travelled. A* runs on the pixel grid with 16 neighbours (the 8 adjacent pixels and the 8
knight moves, so a straight line is at most 2.7 % longer than the grid's path, against 8 % with 8 neighbours). The
pixel path is then pulled straight wherever a direct segment is clear and no dearer, and spread over the planner's
waypoint count, with the waypoints as evenly spaced as the corners allow, so that the paper's scoring (100 points
equally spaced over the waypoints, ``models.path_scoring``) reads it as it reads a diffusion path.

Pixels follow ``models.costmap``: ``grid[row, col]``, row 0 at the north edge, ``resolution`` cells per pixel; a
point (x, y) in cells lies in pixel (rows - 1 - y // resolution, x // resolution).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numba import njit

from .diffusion.geometry import PathGeometry

# [O] A price of 1 per cell travelled, chosen by how the low level fares on the routes (validation seeds 2,000,001+,
# 100 episodes per domain, global view; benchmarks/RESULTS.md, "Who answers a plan"). A learned costmap is a heat map
# of the risk events its rollouts met: 0 where they never went, which is no evidence of safety. The near-pure-risk
# optimum (0.001 per cell) runs there and is detected 30.4 times per Prisoner episode (success 0.86) against
# Diffusion-RL-Map's 17.3. Of the prices 0.001 to 1, 1 gave the best summed score over the two paper domains
# (22.2 in Prisoner, -97.2 in Narco; 0.3 gave 22.4 and -102.7): the route keeps to the short way round, and the
# costmap's risk (at most 1 per cell) still bends it around the hot spots and the users' zones.
LENGTH_WEIGHT = 1.0

# The 16 moves: (d_row, d_col), and for each the two pixels whose costs, with its ends', price it (the mean of the
# four): a straight move its own two ends again, a diagonal the two pixels beside it, a knight move the two it passes
# between. Every move and its reverse read the same four pixels, so a search from a hideout finds the same costs as
# one towards it; the pixels beside a diagonal or a knight move must be free too (no cutting a blocked corner).
_MOVES = np.array([(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1),
                   (-1, -2), (-1, 2), (1, -2), (1, 2), (-2, -1), (-2, 1), (2, -1), (2, 1)], dtype=np.int64)


def _between(dr: int, dc: int) -> tuple[tuple[int, int], tuple[int, int]]:
    if abs(dr) + abs(dc) == 1:
        return (0, 0), (dr, dc)
    if abs(dr) == abs(dc):
        return (dr, 0), (0, dc)
    if abs(dc) == 2:
        return (0, dc // 2), (dr, dc // 2)
    return (dr // 2, 0), (dr // 2, dc)


_VIA = np.array([[*a, *b] for a, b in (_between(int(r), int(c)) for r, c in _MOVES)], dtype=np.int64)


@dataclass(frozen=True)
class GridRoute:
    """One route per target: ``paths`` (k, W, 2) cells (NaN rows where a target cannot be reached), ``reached`` (k,),
    ``objective`` (k,) the line integral of cost + LENGTH_WEIGHT of the returned waypoints, and the search's own
    optimum on the pixel graph (``grid_objective``, k), which the pulled path may beat by cutting the grid's corners."""

    paths: np.ndarray
    reached: np.ndarray
    objective: np.ndarray
    grid_objective: np.ndarray


def pixel_of(point: np.ndarray, rows: int, cols: int, resolution: float) -> tuple[int, int]:
    """(row, col) of the pixel a point in cells lies in, clipped into the grid."""
    return (min(max(rows - 1 - int(point[1] // resolution), 0), rows - 1),
            min(max(int(point[0] // resolution), 0), cols - 1))


def blocked_pixels(geometry: PathGeometry, shape: tuple[int, int], resolution: float,
                   extra: np.ndarray | None = None) -> np.ndarray:
    """Pixels a route may not enter: those whose centre lies within the validity clearance of an obstacle disc or of
    land (``PathGeometry.clearance``'s rules), widened by three quarters of a pixel so that a segment between free
    pixel centres stays clear, and by 1.5 cells more: validity measures to the land cells' squares and to a world
    file's exact shapes, the distance field here to the cells' centres (``models.path_validity``). Plus ``extra``
    (the impassable zones' pixels)."""
    rows, cols = shape
    xs = (np.arange(cols) + 0.5) * resolution
    ys = (rows - 1 - np.arange(rows) + 0.5) * resolution
    margin = 0.75 * resolution + 1.5
    blocked = np.zeros(shape, dtype=bool)
    for cx, cy in geometry.circles:
        blocked |= np.hypot(xs[None, :] - cx, ys[:, None] - cy) <= geometry.obstacle_clearance + margin
    if geometry.land_distance is not None:
        nx, ny = geometry.land_distance.shape
        xi = np.clip(np.rint(xs).astype(np.int64), 0, nx - 1)
        yi = np.clip(np.rint(ys).astype(np.int64), 0, ny - 1)
        blocked |= geometry.land_distance[xi[None, :], yi[:, None]] <= geometry.land_clearance + margin
    if extra is not None:
        blocked |= extra
    return blocked


@njit(cache=True, nogil=True)
def _nearest(r, c, target_r, target_c):
    """Straight distance in pixels from (r, c) to the nearest target pixel."""
    best = np.inf
    for k in range(target_r.shape[0]):
        best = min(best, math.hypot(r - target_r[k], c - target_c[k]))
    return best


@njit(cache=True, nogil=True)
def _push(key, node, size, k, v):
    """Add (k, v) to the binary min-heap held in key[:size], node[:size]; returns the new size."""
    i = size
    while i > 0:
        p = (i - 1) // 2
        if key[p] <= k:
            break
        key[i] = key[p]
        node[i] = node[p]
        i = p
    key[i] = k
    node[i] = v
    return size + 1


@njit(cache=True, nogil=True)
def _pop(key, node, size):
    """Remove the root of the heap (read it first); returns the new size."""
    size -= 1
    if size > 0:  # sift the last entry down from the root
        k_last, n_last = key[size], node[size]
        i = 0
        while True:
            child = 2 * i + 1
            if child >= size:
                break
            if child + 1 < size and key[child + 1] < key[child]:
                child += 1
            if key[child] >= k_last:
                break
            key[i] = key[child]
            node[i] = node[child]
            i = child
        key[i] = k_last
        node[i] = n_last
    return size


@njit(cache=True, nogil=True)
def _search(cost, blocked, start_r, start_c, target_r, target_c, moves, via, weight, resolution, field):
    """A* from one pixel until every target pixel is settled; returns (distance, parent) over the grid. The
    heuristic, ``weight`` times the straight distance to the nearest target, never overestimates (an edge costs at
    least ``weight`` per cell of its length), so a settled target's distance is its optimum. A blocked pixel is never
    entered, except a target itself; the start may lie on one.

    ``field``: Dijkstra over the whole grid instead (no targets, no heuristic), where any blocked pixel may be
    entered but not left: run from a hideout, it holds the route to it from every start, a blocked one included
    (the edges are symmetric, so each pixel's parent is its next step towards the hideout)."""
    rows, cols = cost.shape
    n = rows * cols
    dist = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    done = np.zeros(n, np.bool_)
    is_target = np.zeros(n, np.bool_)
    for k in range(target_r.shape[0]):
        is_target[target_r[k] * cols + target_c[k]] = True
    left = 0
    for k in range(n):
        if is_target[k]:
            left += 1
    cap = 16 * n + 16
    heap_key = np.empty(cap)
    heap_node = np.empty(cap, np.int64)
    s = start_r * cols + start_c
    dist[s] = 0.0
    size = _push(heap_key, heap_node, 0, 0.0 if field else _nearest(start_r, start_c, target_r, target_c)
                 * resolution * weight, s)
    lengths = np.empty(moves.shape[0])
    for m in range(moves.shape[0]):
        lengths[m] = math.hypot(moves[m, 0], moves[m, 1]) * resolution
    while size > 0 and (left > 0 or field):
        u = heap_node[0]
        size = _pop(heap_key, heap_node, size)
        if done[u]:
            continue
        done[u] = True
        if is_target[u]:
            left -= 1
        ur, uc = u // cols, u % cols
        if blocked[ur, uc] and u != s:
            continue  # a target inside the blocked margin: reached, but no route goes on through it
        for m in range(moves.shape[0]):
            vr, vc = ur + moves[m, 0], uc + moves[m, 1]
            if vr < 0 or vr >= rows or vc < 0 or vc >= cols:
                continue
            v = vr * cols + vc
            if done[v] or (blocked[vr, vc] and not is_target[v] and not field):
                continue
            ar, ac, br, bc = ur + via[m, 0], uc + via[m, 1], ur + via[m, 2], uc + via[m, 3]
            a, b = ar * cols + ac, br * cols + bc
            if (blocked[ar, ac] and not is_target[a] and a != v and a != u) or (
                    blocked[br, bc] and not is_target[b] and b != v and b != u):
                continue
            w = lengths[m] * (0.25 * (cost[ur, uc] + cost[ar, ac] + cost[br, bc] + cost[vr, vc]) + weight)
            nd = dist[u] + w
            if nd < dist[v]:
                dist[v] = nd
                parent[v] = u
                if not field:
                    nd += _nearest(vr, vc, target_r, target_c) * resolution * weight  # the heap orders by f = g + h
                size = _push(heap_key, heap_node, size, nd, v)
    return dist, parent


@njit(cache=True, nogil=True)
def _floor_div(y, resolution, inverse):
    """``y // resolution`` (the floor of the exact quotient), a few times faster: a float division's floor is
    Python's slow rule (an fmod) in numba, so the product with ``inverse`` (1 / resolution) answers wherever it is
    clearly away from an integer, its relative error being a few units of 1e-16, and the exact rule the rest."""
    v = y * inverse
    q = math.floor(v)
    tol = abs(v) * 1e-14 + 1e-300
    if v - q > tol and (q + 1.0) - v > tol:
        return q
    # At an integer (a pixel's edge, where block centres and axis-aligned segments sit): with a whole-number
    # resolution, n * resolution is exact, so comparing y with it is the exact rule too
    n = math.floor(v + 0.5)
    if resolution == math.floor(resolution) and abs(n) < 2.0**40:
        return n if y >= n * resolution else n - 1.0
    return y // resolution


@njit(cache=True, nogil=True)
def _segment_from(cost, blocked, x0, y0, x1, y1, weight, resolution, check, bound, first, so_far):
    """``_segment`` from its sample ``first`` on, ``so_far`` being the sum of the samples before it: returns (the
    value, the next sample to add, the sum so far), the next sample -1 where a blocked pixel stopped it. A segment
    stopped by one bound resumes under a larger one where it stopped, adding the same samples in the same order."""
    rows, cols = cost.shape
    length = math.hypot(x1 - x0, y1 - y0)
    if length == 0.0:
        return 0.0, 0, 0.0
    steps = max(1, int(math.ceil(length / (0.5 * resolution))))
    r0 = min(max(rows - 1 - int(y0 // resolution), 0), rows - 1)
    c0 = min(max(int(x0 // resolution), 0), cols - 1)
    r1 = min(max(rows - 1 - int(y1 // resolution), 0), rows - 1)
    c1 = min(max(int(x1 // resolution), 0), cols - 1)
    total = so_far
    inverse = 1.0 / resolution
    limit = bound * steps / length * (1.0 + 1e-9)
    for k in range(first, steps):
        t = (k + 0.5) / steps
        x = x0 + (x1 - x0) * t
        y = y0 + (y1 - y0) * t
        r = min(max(rows - 1 - int(_floor_div(y, resolution, inverse)), 0), rows - 1)
        c = min(max(int(_floor_div(x, resolution, inverse)), 0), cols - 1)
        if check and blocked[r, c] and not (r == r0 and c == c0) and not (r == r1 and c == c1):
            return np.inf, -1, total
        total += cost[r, c] + weight
        if total > limit:
            return np.inf, k + 1, total
    return total * length / steps, steps, total


@njit(cache=True, nogil=True)
def _segment(cost, blocked, x0, y0, x1, y1, weight, resolution, check, bound=np.inf):
    """Line integral of cost + weight along one segment, sampled every half pixel at the midpoints of its pieces;
    inf if ``check`` and a sample falls on a blocked pixel (the segment's own end pixels excepted), and inf as soon as
    the sum is sure to exceed ``bound``: costs are never negative, so the partial sums only grow (the margin of
    1e-9 covers the rounding of the final scaling, so a segment within the bound always runs to the end)."""
    return _segment_from(cost, blocked, x0, y0, x1, y1, weight, resolution, check, bound, 0, 0.0)[0]


@njit(cache=True, nogil=True)
def _integrals(paths, cost, weight, resolution):
    out = np.zeros(paths.shape[0])
    dummy = np.zeros((1, 1), np.bool_)
    for b in range(paths.shape[0]):
        for i in range(paths.shape[1] - 1):
            out[b] += _segment(cost, dummy, paths[b, i, 0], paths[b, i, 1], paths[b, i + 1, 0], paths[b, i + 1, 1],
                               weight, resolution, False)
    return out


def line_integral(paths: np.ndarray, grid: np.ndarray, resolution: float,
                  weight: float = LENGTH_WEIGHT) -> np.ndarray:
    """Per path (N, W, 2): the line integral of ``grid + weight`` along its segments, in cells, sampled every half
    pixel: the measure the benchmark holds every planner's answer to, the classical planner's own included."""
    return _integrals(np.ascontiguousarray(paths, dtype=np.float64), np.ascontiguousarray(grid, dtype=np.float64),
                      float(weight), float(resolution))


@njit(cache=True, nogil=True)
def _chain(parent, first, last):
    """The nodes from ``first`` along ``parent`` links to ``last`` (a search's tree: the links reach it)."""
    n, node = 1, first
    while node != last:
        node = parent[node]
        n += 1
    out = np.empty(n, np.int64)
    out[0] = node = first
    for i in range(1, n):
        node = parent[node]
        out[i] = node
    return out


@njit(cache=True, nogil=True)
def _straighten(points, nodes, cost, blocked, weight, resolution, slacks, count, jumps):
    """String pulling up a ladder of slacks: from each kept point, jump to the farthest later point whose direct
    segment is clear and costs at most (1 + slack) times the stretch of path it replaces. The first slack that keeps
    at most ``count`` points wins (else the last). Returns the kept indices.

    Three things make it cheap without changing its answer. A jump can only go as far or farther at a larger slack
    (the bound grows, clearance is the same), so a later rung scans only beyond the earlier rung's jump from the
    same point. The start's segments, the longest to test, are summed once for every rung: one a bound stopped
    resumes where it stopped. And ``jumps`` (slacks x
    search nodes, 0 where not yet known; empty: none kept) remembers each jump by the node it leaves: past the
    start, the points are the centres of ``nodes`` along a stored search's parent links to one fixed target, so the
    path from a node on, and with it the jump, is the same for every request that passes through it."""
    n = points.shape[0]
    along = np.zeros(n)  # objective from point 0 along the pixel path
    for i in range(1, n):
        along[i] = along[i - 1] + _segment(cost, blocked, points[i - 1, 0], points[i - 1, 1], points[i, 0],
                                           points[i, 1], weight, resolution, False)
    start_next = np.zeros(n, np.int64)  # the start's direct segments: the next sample of each (-1: blocked)
    start_sum = np.zeros(n)  # and the sum of its samples so far
    reach = np.zeros(n, np.int64)  # the last rung's jump from each point (0: not taken)
    keep = jumps.shape[1] > 0
    kept = np.zeros(n, np.int64)
    size = 1
    for rung in range(slacks.shape[0]):
        slack = slacks[rung]
        size = 1
        i = 0
        while i < n - 1:
            if keep and i > 0 and jumps[rung, nodes[i]] > 0:
                best = i + jumps[rung, nodes[i]]
            else:
                best = max(i + 1, reach[i])
                for j in range(n - 1, best, -1):
                    allowed = (along[j] - along[i]) * (1.0 + slack) + 1e-12
                    if i == 0:  # resumed where an earlier rung's bound stopped it
                        if start_next[j] < 0:
                            direct = np.inf
                        else:
                            direct, start_next[j], start_sum[j] = _segment_from(
                                cost, blocked, points[0, 0], points[0, 1], points[j, 0], points[j, 1], weight,
                                resolution, True, allowed, start_next[j], start_sum[j])
                    else:
                        direct = _segment(cost, blocked, points[i, 0], points[i, 1], points[j, 0], points[j, 1],
                                          weight, resolution, True, allowed)
                    if direct <= allowed:
                        best = j
                        break
                if keep and i > 0:
                    jumps[rung, nodes[i]] = best - i
            reach[i] = best
            kept[size] = best
            size += 1
            i = best
        if size <= count:
            break
    return kept[:size].copy()


@njit(cache=True, nogil=True)
def _sum_as_numpy(a):
    """``a.sum()`` of a 1-D float64 array of at most 128 entries in numpy's order (its pairwise sum: eight running
    sums from 8 entries on), so that the spread below gives numpy's bits."""
    n = a.shape[0]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r = a[:8].copy()
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += a[i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _spread(polyline, count):
    pts = polyline.copy()
    while pts.shape[0] > count:  # drop the corner whose removal shortens the path least
        m = pts.shape[0] - 2
        gain = np.empty(m)
        for i in range(m):
            gain[i] = (np.hypot(pts[i + 1, 0] - pts[i, 0], pts[i + 1, 1] - pts[i, 1])
                       + np.hypot(pts[i + 2, 0] - pts[i + 1, 0], pts[i + 2, 1] - pts[i + 1, 1])
                       - np.hypot(pts[i + 2, 0] - pts[i, 0], pts[i + 2, 1] - pts[i, 1]))
        drop = 1 + int(np.argmin(gain))
        pts = np.concatenate((pts[:drop], pts[drop + 1:]))
    e = pts.shape[0] - 1
    edges = np.empty(e)
    for i in range(e):
        edges[i] = np.hypot(pts[i + 1, 0] - pts[i, 0], pts[i + 1, 1] - pts[i, 1])
    segments = count - 1
    share = np.ones(e, np.int64)
    extra = segments - e
    if extra > 0:
        total = max(_sum_as_numpy(edges), 1e-9)
        want = edges / total * segments - 1.0
        base = np.floor(np.maximum(want, 0.0)).astype(np.int64)
        while base.sum() > extra:
            base[int(np.argmax(base))] -= 1
        share += base
        rest = extra - int(base.sum())
        if rest:  # the largest remainders first; round again while some are left (a path of zero length, when the
            # start is a hideout, has no remainders to go by: all its waypoints fall on one point)
            order = np.argsort(-(want - base), kind="mergesort")
            for k in range(rest):
                share[order[k % e]] += 1
    out = np.empty((int(share.sum()) + 1, 2))
    out[0] = pts[0]
    w = 1
    for i in range(e):
        k = share[i]
        for s in range(1, k + 1):
            out[w, 0] = pts[i, 0] + (pts[i + 1, 0] - pts[i, 0]) * s / k
            out[w, 1] = pts[i, 1] + (pts[i + 1, 1] - pts[i, 1]) * s / k
            w += 1
    return out


def spread(polyline: np.ndarray, count: int) -> np.ndarray:
    """``count`` waypoints on a polyline that keep its corners: each edge gets a share of the ``count - 1`` segments
    in proportion to its length (largest remainder, at least one each), split evenly. A polyline with more corners
    than ``count`` is cut down to its ``count`` most turning ones first (the caller checks the result). One numba
    call (a route's three spreads were a tenth of its time as numpy calls)."""
    return _spread(np.ascontiguousarray(polyline, dtype=np.float64).reshape(-1, 2), int(count))


# [O] The search runs on pixels pooled so that it sees about 20,000 of them (Prisoner's 243 x 243 in 2 x 2 blocks,
# Narco's 354 x 789 in 4 x 4, the harbour's 120 x 160 as they are). The straightening that follows reads the full
# grid, so the route's corners and its cost are the full grid's: over 40 Prisoner requests the mean objective moved
# by 0.1 % from the full-grid search, which took 22 ms against 8 (benchmarks/fallback_planner.py).
SEARCH_PIXELS = 20_000
# A route with more corners than the planner has waypoints is straightened again, trading up to this much more
# objective per shortcut, before corners are dropped outright (which can cross an obstacle; the caller checks).
_LOOSER = (0.05, 0.1, 0.25, 0.5, 1.0, np.inf)
_NO_JUMPS = np.zeros((1 + len(_LOOSER), 0), np.int32)  # a search not kept: no jumps to remember


def search_factor(shape: tuple[int, int]) -> int:
    """How many pixels on a side the search pools into one (1: the costmap's own)."""
    return max(1, round(math.sqrt(shape[0] * shape[1] / SEARCH_PIXELS)))


def pooled(grid: np.ndarray, blocked: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """``factor`` x ``factor`` blocks: the mean cost of each, blocked where any of its pixels is (so a segment
    between free block centres crosses only free pixels). Edge blocks are padded with their edge pixels."""
    if factor == 1:
        return grid, blocked
    rows, cols = grid.shape
    pr, pc = -rows % factor, -cols % factor
    g = np.pad(grid, ((0, pr), (0, pc)), mode="edge").reshape(-1, factor, (cols + pc) // factor, factor)
    b = np.pad(blocked, ((0, pr), (0, pc)), mode="edge").reshape(g.shape)
    return np.ascontiguousarray(g.mean(axis=(1, 3))), np.ascontiguousarray(b.any(axis=(1, 3)))


class SearchCache(Protocol):
    """What ``plan_on_grid`` keeps for reuse on one (grid, blocked) pair: the pooled grid and the whole-grid
    searches from each target, by key, with their sizes (``service.byte_cache.ByteBoundedCache`` is one)."""

    def get(self, key: str) -> Any: ...

    def put(self, key: str, value: Any, nbytes: int) -> None: ...


def plan_on_grid(grid: np.ndarray, blocked: np.ndarray, resolution: float, start: np.ndarray, targets: np.ndarray,
                 num_waypoints: int, weight: float = LENGTH_WEIGHT, slack: float = 0.02,
                 factor: int | None = None, cache: SearchCache | None = None) -> GridRoute:
    """The cheapest route from ``start`` to each of ``targets`` on ``grid`` around ``blocked`` pixels, as
    ``num_waypoints`` waypoints with exact endpoints.

    Args:
        grid: the costmap (rows, cols), values in [0, 1], row 0 the north edge.
        blocked: (rows, cols) bool, the pixels no route may enter (land, impassable zones, grown by a margin).
        resolution: cells per pixel.
        start: (2,) cells; targets: (k, 2) cells, each routed to separately.
        num_waypoints: points per returned path.
        weight: the price of a cell of length against a cell of cost (``LENGTH_WEIGHT``).
        slack: how far from the optimum the straightening may go (a share of the objective).
        factor: the search's block of pixels a side (default ``search_factor``; 1: the costmap's own pixels);
            the straightening and the objective always use the full grid.
        cache: what the caller keeps per (grid, blocked) pair: the pooled grid, the whole-grid searches from
            each target, and the straightening's jumps along them, so that a request to a hideout seen before costs
            a walk down its search and a few tested segments, not a search and a whole straightening.

    Returns:
        A ``GridRoute``: the paths (NaN rows for a target that cannot be reached), which were reached, and their
        objectives on the full grid and on the search's graph.
    """
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    factor = search_factor(grid.shape) if factor is None else int(factor)
    hit = cache.get(f"pooled/{factor}") if cache is not None else None
    if hit is None:
        hit = pooled(grid, blocked, factor)
        if cache is not None:
            cache.put(f"pooled/{factor}", hit, hit[0].nbytes + hit[1].nbytes)
    coarse, coarse_blocked = hit
    rows, cols = coarse.shape
    step = resolution * factor
    # Pooled rows count from the north edge of a grid padded at the south: a block's centre in cells is
    # ((col + 0.5) * step, height_padded - (row + 0.5) * step), with height_padded = rows * step.
    top = grid.shape[0] * resolution

    def block_of(p: np.ndarray) -> tuple[int, int]:
        return (min(max(int((top - p[1]) // step), 0), rows - 1), min(max(int(p[0] // step), 0), cols - 1))

    targets = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    sr, sc = block_of(start)
    s = sr * cols + sc
    tp = np.array([block_of(t) for t in targets], dtype=np.int64).reshape(-1, 2)
    chains: list[tuple[np.ndarray, float, np.ndarray] | None] = []
    if cache is None:
        dist, parent = _search(coarse, coarse_blocked, sr, sc, tp[:, 0].copy(), tp[:, 1].copy(), _MOVES, _VIA,
                               float(weight), float(step), False)
        for tr, tc in tp:
            node = int(tr) * cols + int(tc)
            if not np.isfinite(dist[node]):
                chains.append(None)
                continue
            chains.append((_chain(parent, node, s)[::-1], float(dist[node]), _NO_JUMPS))
    else:
        none = np.zeros(0, np.int64)
        for (tr, tc), target in zip(tp, targets, strict=True):
            key = f"search/{factor}/{int(tr)},{int(tc)}/{float(weight)!r}"
            field = cache.get(key)
            if field is None:
                field = _search(coarse, coarse_blocked, int(tr), int(tc), none, none, _MOVES, _VIA, float(weight),
                                float(step), True)
                cache.put(key, field, field[0].nbytes + field[1].nbytes)
            dist, parent = field
            if not np.isfinite(dist[s]):
                chains.append(None)
                continue
            # The jumps of the straightening, by the node they leave: they hold for this search, this exact target
            # and the ladder of slacks (``_pull``)
            jkey = f"jumps/{key}/{target.tolist()!r}/{float(slack)!r}"
            jumps = cache.get(jkey)
            if jumps is None:
                # a jump is shorter than the chain, which has fewer points than the search has nodes
                jumps = np.zeros((1 + len(_LOOSER), rows * cols), np.uint16 if rows * cols < 2**16 else np.int32)
                cache.put(jkey, jumps, jumps.nbytes)
            chains.append((_chain(parent, s, int(tr) * cols + int(tc)), float(dist[s]), jumps))
    k = len(targets)
    paths = np.full((k, num_waypoints, 2), np.nan)
    reached = np.zeros(k, dtype=bool)
    grid_obj = np.full(k, np.inf)
    for t, found in enumerate(chains):
        if found is None:
            continue
        rr, cc = np.divmod(found[0], cols)
        pts = np.stack([(cc + 0.5) * step, top - (rr + 0.5) * step], axis=1)
        pts[0], pts[-1] = start, targets[t]
        nodes, jumps = found[0], found[2]
        if len(pts) == 1:
            pts, nodes = np.stack([start, targets[t]]), np.repeat(nodes, 2)
        # fewer corners than waypoints, each segment still clear
        kept = _straighten(pts, nodes, grid, blocked, float(weight), float(resolution),
                           np.array((slack, *_LOOSER), dtype=np.float64), num_waypoints, jumps)
        paths[t] = spread(pts[kept], num_waypoints)
        reached[t] = True
        grid_obj[t] = found[1]
    objective = np.full(k, np.inf)
    if reached.any():
        objective[reached] = line_integral(paths[reached], grid, resolution, weight)
    return GridRoute(paths, reached, objective, grid_obj)


# [O] The bounds past which a sampled path counts as much worse than the classical route: an objective 10 % above the
# cheapest route's (the goal for the median), or a path 1.5 times as long as the route to the same hideout
# (the absurd paths of the issue were 1.56 times the straight distance; the training paths' 99th-percentile detour is
# 1.47 in Prisoner), or a route that is no longer (within 10 %) yet at least 10 % cheaper on the costmap alone. The
# objective's price per cell outweighs most risk (the game chose it so), so the third rule is what catches a sampled
# path across a costly zone that a route of the same length goes around.
COST_RATIO = 1.10
LENGTH_RATIO = 1.5


def polyline_length(paths: np.ndarray) -> np.ndarray:
    """(N, W, 2) -> (N,) summed segment lengths."""
    return np.hypot(*np.diff(np.asarray(paths, dtype=np.float64), axis=1).transpose(2, 0, 1)).sum(axis=1)


def shortfall(path: np.ndarray, hideout: int, route: GridRoute, usable: np.ndarray, grid: np.ndarray,
              resolution: float) -> str | None:
    """Why a sampled ``path`` (W, 2) to ``hideout`` is much worse than the classical routes (those where ``usable``),
    or None when it is not."""
    if not usable.any():
        return None
    objective = float(line_integral(path[None], grid, resolution)[0])
    cheapest = int(np.flatnonzero(usable)[np.argmin(route.objective[usable])])
    best = float(route.objective[cheapest])
    if objective > COST_RATIO * best:
        return (f"the best sampled path's objective is {objective / best:.2f} times the classical route's "
                f"(bound {COST_RATIO:g})")
    length = float(polyline_length(path[None])[0])
    if usable[hideout]:
        ref = float(polyline_length(route.paths[hideout:hideout + 1])[0])
        if length > LENGTH_RATIO * ref:
            return (f"the best sampled path is {length / ref:.2f} times as long as the classical route to the same "
                    f"hideout (bound {LENGTH_RATIO:g})")
    risk = float(line_integral(path[None], grid, resolution, 0.0)[0])
    ref_risk = float(line_integral(route.paths[cheapest:cheapest + 1], grid, resolution, 0.0)[0])
    ref_length = float(polyline_length(route.paths[cheapest:cheapest + 1])[0])
    if risk > COST_RATIO * ref_risk and ref_length <= COST_RATIO * length:
        return (f"the classical route is no longer and the best sampled path's cost is "
                f"{risk / max(ref_risk, 1e-12):.2f} times its (bound {COST_RATIO:g})")
    return None
