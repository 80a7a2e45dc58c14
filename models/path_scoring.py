"""Scoring candidate paths on a costmap: the one scoring code of the service, the benchmark and the costmap study.

Method.md §6: a path's 100 dense points, truncated to cells, read pixel (col = x // res, row = rows - 1 - y // res,
clipped into the grid); cost = the sum of those pixel values times the dense path's length; the lowest cost wins
among valid candidates, equal costs go to the shorter path. The grid is ``models.costmap``'s convention:
``grid[row, col]`` with row 0 the top of the map and ``resolution`` cells per pixel.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .diffusion.geometry import dense_weights


def path_pixels(paths: np.ndarray, shape: tuple[int, int], resolution: float) -> tuple[np.ndarray, ...]:
    """(rows, cols, lengths) of each path's dense points: (N, 100), (N, 100), (N,)."""
    paths = np.ascontiguousarray(paths, dtype=np.float64)
    idx, frac = dense_weights(paths.shape[1])
    return _dense_pixels(paths, idx, frac, shape[0], shape[1], float(resolution))


@njit(cache=True, nogil=True)
def _floor_divide(a: float, b: float) -> float:
    """numpy's float ``a // b`` (npy_divmod), step for step, so pixels agree with numpy's to the bit (b > 0)."""
    mod = np.fmod(a, b)
    div = (a - mod) / b
    if mod and (b < 0) != (mod < 0):
        div -= 1.0
    if div:
        floordiv = np.floor(div)
        if div - floordiv > 0.5:
            floordiv += 1.0
        return floordiv
    return np.copysign(0.0, a / b)


@njit(cache=True, nogil=True)
def _dense_pixels(paths, idx, frac, rows, cols, resolution):
    """The dense points of every path, truncated to cells, as pixels, and the dense path's length: what
    ``trunc(densify(paths))``, ``// resolution`` and ``hypot(diff).sum()`` give (the sum in order, as numpy
    summed that array, whose layout made it sequential), without the (N, 100, 2) temporaries."""
    n, m = paths.shape[0], idx.shape[0]
    row = np.empty((n, m), np.int64)
    col = np.empty((n, m), np.int64)
    length = np.zeros(n)
    # Cells are whole numbers; over a whole-number resolution the quotient cannot round across an integer, so a
    # plain floor is numpy's answer (and a third of the time). Other resolutions take numpy's steps.
    whole = resolution == np.floor(resolution)
    for b in range(n):
        px = py = 0.0
        for j in range(m):
            i, f = idx[j], frac[j]
            x = np.trunc(paths[b, i, 0] * (1 - f) + paths[b, i + 1, 0] * f)
            y = np.trunc(paths[b, i, 1] * (1 - f) + paths[b, i + 1, 1] * f)
            qx = np.floor(x / resolution) if whole else _floor_divide(x, resolution)
            qy = np.floor(y / resolution) if whole else _floor_divide(y, resolution)
            col[b, j] = min(max(int(qx), 0), cols - 1)
            row[b, j] = min(max(rows - 1 - int(qy), 0), rows - 1)
            if j:
                length[b] += np.hypot(x - px, y - py)
            px, py = x, y
    return row, col, length


def path_costs(paths: np.ndarray, grid: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """What each path costs on a costmap: the ranking measure of every plan.

    Args:
        paths: (N, W, 2) waypoints in cells (x east, y north).
        grid: the costmap (rows, cols), row 0 the north edge.
        resolution: cells per pixel.

    Returns:
        (cost, length), each (N,): cost is the sum of the grid's values at the path's 100 dense points
        (``path_pixels``: interpolated between its waypoints) times its length in cells, and length the
        polyline's length in cells.
    """
    row, col, length = path_pixels(paths, grid.shape, resolution)
    return _pixel_sums(np.ascontiguousarray(grid, dtype=np.float64), row, col) * length, length


@njit(cache=True, nogil=True)
def _pixel_sums(grid, row, col):
    """Per path, the sum of its dense points' pixel values, point after point (the order numpy's sum took)."""
    out = np.zeros(row.shape[0])
    for b in range(row.shape[0]):
        for j in range(row.shape[1]):
            out[b] += grid[row[b, j], col[b, j]]
    return out


def rank(cost: np.ndarray, length: np.ndarray, ok: np.ndarray) -> list[int]:
    """Candidate indices best first: valid ones by cost, then length, then index; invalid ones last (by length)."""
    ok = np.asarray(ok, dtype=bool)
    return np.lexsort((np.asarray(length), np.where(ok, cost, np.inf), ~ok)).tolist()  # stable, as sorted() was


def select(paths: np.ndarray, ok: np.ndarray, grid: np.ndarray, resolution: float,
           clearance: np.ndarray | None = None) -> int:
    """The chosen candidate. With no valid one, the largest minimum clearance (method.md §2's fallback)."""
    if not ok.any():
        return int(np.argmax(clearance)) if clearance is not None else 0
    cost, length = path_costs(paths, grid, resolution)
    return rank(cost, length, ok)[0]
