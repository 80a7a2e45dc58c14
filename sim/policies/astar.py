"""A* on a coarse visibility grid (baselines.md §1), and the open-loop walk that turns a path into actions."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..world import World


@dataclass(frozen=True)
class AStarGrid:
    """Nodes are ``block`` × ``block`` cell blocks holding the minimum c_v of the block (-1 if any cell of it is
    blocked: mountain mask or land); node (i, j) stands for world cell (block·i + block/2, block·j + block/2)."""

    value: np.ndarray  # (ni, nj) float64
    block: int
    width: int
    height: int

    @classmethod
    def from_world(cls, world: World, block: int = 20) -> AStarGrid:
        cfg = world.config
        v = world.visibility.astype(np.float64)
        v = np.where(world.blocked != 0, -1.0, v)
        ni, nj = math.ceil(cfg.width / block), math.ceil(cfg.height / block)
        padded = np.full((ni * block, nj * block), np.inf)
        padded[: cfg.width, : cfg.height] = v
        value = padded.reshape(ni, block, nj, block).min(axis=(1, 3))  # the last block is only partly on the map
        return cls(np.ascontiguousarray(value), block, cfg.width, cfg.height)

    def with_clearance(self, centres: list[tuple[float, float]], radius: float) -> AStarGrid:
        """A copy whose nodes with a centre within ``radius`` of any of the points are blocked."""
        ii, jj = np.meshgrid(np.arange(self.value.shape[0]), np.arange(self.value.shape[1]), indexing="ij")
        cx = np.minimum(self.block * ii + self.block // 2, self.width - 1)
        cy = np.minimum(self.block * jj + self.block // 2, self.height - 1)
        value = self.value.copy()
        for x, y in centres:
            value[np.hypot(cx - x, cy - y) <= radius] = -1.0
        return AStarGrid(value, self.block, self.width, self.height)

    def node_of(self, p: np.ndarray) -> tuple[int, int]:
        i = min(max(int(p[0]) // self.block, 0), self.value.shape[0] - 1)
        j = min(max(int(p[1]) // self.block, 0), self.value.shape[1] - 1)
        return i, j

    def centre(self, i: int, j: int) -> tuple[float, float]:
        half = self.block // 2
        return (float(min(self.block * i + half, self.width - 1)), float(min(self.block * j + half, self.height - 1)))


@njit(cache=True)
def _heap_push(keys, vals, size, key, val):
    i = size
    keys[i] = key
    vals[i] = val
    while i > 0:
        parent = (i - 1) // 2
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        vals[parent], vals[i] = vals[i], vals[parent]
        i = parent
    return size + 1


@njit(cache=True)
def _heap_pop(keys, vals, size):
    val = vals[0]
    size -= 1
    keys[0] = keys[size]
    vals[0] = vals[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and keys[left + 1] < keys[left]:
            child = left + 1
        if keys[i] <= keys[child]:
            break
        keys[child], keys[i] = keys[i], keys[child]
        vals[child], vals[i] = vals[i], vals[child]
        i = child
    return val, size


@njit(cache=True)
def astar_nodes(value, si, sj, gi, gj, coef):
    """Node path (k, 2) from (si, sj) to (gi, gj); empty if unreachable. Step cost 1 or sqrt 2 plus coef × value of
    the node entered; heuristic the Euclidean node distance; nodes with value <= 0 are blocked."""
    ni, nj = value.shape
    n = ni * nj
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    keys = np.empty(8 * n + 1)
    vals = np.empty(8 * n + 1, dtype=np.int64)
    start = si * nj + sj
    goal = gi * nj + gj
    g[start] = 0.0
    size = _heap_push(keys, vals, 0, math.hypot(si - gi, sj - gj), start)
    found = False
    while size > 0:
        node, size = _heap_pop(keys, vals, size)
        if closed[node]:
            continue
        closed[node] = True
        if node == goal:
            found = True
            break
        i, j = node // nj, node % nj
        for di in range(-1, 2):
            for dj in range(-1, 2):
                if di == 0 and dj == 0:
                    continue
                a, b = i + di, j + dj
                if a < 0 or b < 0 or a >= ni or b >= nj or value[a, b] <= 0.0:
                    continue
                nb = a * nj + b
                if closed[nb]:
                    continue
                step = 1.4142135623730951 if di != 0 and dj != 0 else 1.0
                cand = g[node] + step + coef * value[a, b]
                if cand < g[nb]:
                    g[nb] = cand
                    parent[nb] = node
                    size = _heap_push(keys, vals, size, cand + math.hypot(a - gi, b - gj), nb)
    if not found:
        return np.empty((0, 2), dtype=np.int64)
    count = 0
    node = goal
    while node != -1:
        count += 1
        node = parent[node]
    out = np.empty((count, 2), dtype=np.int64)
    node = goal
    for k in range(count - 1, -1, -1):
        out[k, 0] = node // nj
        out[k, 1] = node % nj
        node = parent[node]
    return out


def plan_astar(grid: AStarGrid, start: np.ndarray, goal: np.ndarray, cost_coef: float = 1000.0) -> np.ndarray:
    """World path (k, 2): the exact start, node centres, the exact goal (baselines.md §1)."""
    si, sj = grid.node_of(start)
    if grid.value[si, sj] <= 0:  # a blocked start moves to the nearest free node within ±3
        free = [(abs(a) + abs(b), si + a, sj + b) for a in range(-3, 4) for b in range(-3, 4)
                if 0 <= si + a < grid.value.shape[0] and 0 <= sj + b < grid.value.shape[1]
                and grid.value[si + a, sj + b] > 0]
        if not free:
            raise ValueError(f"start {tuple(start)} is blocked and no free node lies within 3 nodes")
        _, si, sj = min(free)
    gi, gj = grid.node_of(goal)
    if grid.value[gi, gj] <= 0:
        raise ValueError(f"goal {tuple(goal)} lies in a blocked node")
    nodes = astar_nodes(grid.value, si, sj, gi, gj, cost_coef)
    if len(nodes) == 0:
        raise ValueError(f"no A* path from {tuple(start)} to {tuple(goal)}")
    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    if len(nodes) <= 2:
        return np.stack([start, goal])
    centres = np.array([grid.centre(int(i), int(j)) for i, j in nodes[1:-1]], dtype=np.float64)
    return np.concatenate([start[None], centres, goal[None]])


def resample_by_arc_length(path: np.ndarray, count: int) -> np.ndarray:
    """``count`` points equally spaced in arc length along a polyline, endpoints kept."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] == 0:
        return np.repeat(path[:1], count, axis=0)
    s = np.linspace(0.0, cum[-1], count)
    return np.stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])], axis=1)


def walk_actions(path: np.ndarray, start: np.ndarray, max_speed: float,
                 limit: int = 100_000) -> list[tuple[float, float]]:
    """Simulate walking a path (heading to the current waypoint, speed min(remaining, v_max), integer rounding, no
    obstacle deflection) and return the (speed, heading) actions (baselines.md §1, 'Execution')."""
    p = np.rint(np.asarray(start, dtype=np.float64))
    actions: list[tuple[float, float]] = []
    for w in np.rint(np.asarray(path, dtype=np.float64)):
        while len(actions) < limit:
            d = w - p
            dist = math.hypot(d[0], d[1])
            if dist < 0.5:
                break
            speed = min(dist, max_speed)
            heading = math.atan2(d[1], d[0])
            p = np.rint(p + speed * np.array([math.cos(heading), math.sin(heading)]))
            actions.append((speed, heading))
    return actions
