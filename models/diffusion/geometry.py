"""Path geometry of a domain for the diffusion planner: normalisation, inpainting, constraints and validity.

A path is W waypoints (x, y) in cells; the model works in [-1, 1] per axis (v / size * 2 - 1). Validity
(method.md §2, narco_interdiction.md §3.7) keeps every point of the path on the map, more than
``obstacle_clearance`` (140) from every circle obstacle and, with land or a world file's obstacles, more than
``land_clearance`` (20) from them; and the endpoints must be the start and the target. The method checks 100 dense
points; we check every point of every segment, exactly (``models.path_validity``, the rule every path the service
returns or scores passes), so that a thin obstacle between two dense points is never crossed.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numba import njit

from sim.domains import DomainConfig
from sim.world import World

from ..path_validity import LandCells, Obstacles

DENSE_POINTS = 100
_NO_LAND = np.zeros((1, 1), dtype=np.float32)


@functools.cache
def dense_weights(w: int) -> tuple[np.ndarray, np.ndarray]:
    """Dense point j lies at fraction ``frac[j]`` between waypoints ``idx[j]`` and ``idx[j] + 1`` (100 equally
    spaced parameters on [0, W-1]). Every densifying code uses these, so all agree to the bit."""
    s = np.linspace(0.0, w - 1.0, DENSE_POINTS)
    idx = np.minimum(np.floor(s).astype(np.int64), w - 2)
    return idx, s - idx


def densify(paths: np.ndarray) -> np.ndarray:
    """(N, W, 2) -> (N, 100, 2): linear interpolation at 100 equally spaced parameters on [0, W-1] (method.md §2)."""
    i, f = dense_weights(paths.shape[1])
    f = f[None, :, None]
    return paths[:, i] * (1 - f) + paths[:, i + 1] * f


@njit(cache=True, nogil=True)
def _accumulate(move, weight, i, f, mx, my):
    """A dense point at fraction f between waypoints i and i + 1 asks to move by (mx, my): share it out."""
    move[i, 0] += (1 - f) * mx
    move[i, 1] += (1 - f) * my
    move[i + 1, 0] += f * mx
    move[i + 1, 1] += f * my
    weight[i] += (1 - f) * (1 - f)
    weight[i + 1] += f * f


@njit(cache=True, nogil=True)
def _apply(x, b, move, weight, upper):
    """Move the interior waypoints of path b by their (damped, least-squares) share; endpoints stay fixed."""
    for k in range(1, x.shape[1] - 1):
        if weight[k] > 0:
            x[b, k, 0] = min(max(x[b, k, 0] + move[k, 0] / weight[k] * 0.5, -1.0), upper[0])
            x[b, k, 1] = min(max(x[b, k, 1] + move[k, 1] / weight[k] * 0.5, -1.0), upper[1])


@njit(cache=True, nogil=True)
def _near_segments(x, b, centres, radius, half_size, near):
    """near[i, c]: can segment i of path b come within ``radius`` cells of centre c (with a 1e-6-cell margin for
    rounding)? near[i, -1]: of any centre. Returns whether any segment can."""
    n_c = centres.shape[0]
    any_near = False
    for i in range(x.shape[1] - 1):
        ax, ay = x[b, i, 0] * half_size[0], x[b, i, 1] * half_size[1]
        ex, ey = x[b, i + 1, 0] * half_size[0] - ax, x[b, i + 1, 1] * half_size[1] - ay
        seg = ex * ex + ey * ey
        near[i, n_c] = False
        for c in range(n_c):
            cx, cy = centres[c, 0] * half_size[0] - ax, centres[c, 1] * half_size[1] - ay
            t = 0.0 if seg == 0.0 else min(max((cx * ex + cy * ey) / seg, 0.0), 1.0)
            dx, dy = cx - t * ex, cy - t * ey
            near[i, c] = math.sqrt(dx * dx + dy * dy) < radius + 1e-6
            near[i, n_c] = near[i, n_c] or near[i, c]
        any_near = any_near or near[i, n_c]
    return any_near


@njit(cache=True, nogil=True)
def _repair(x, centres, radius, land_distance, land_target, use_land, half_size, iterations, upper, prune=True):
    """In place on normalised paths (B, W, 2): every dense point (100, linear in waypoint index) closer than
    ``radius`` cells to a circle centre, or (with ``use_land``) nearer than ``land_target`` to land on the signed
    distance field, asks to move out by its deficit; the two waypoints it interpolates take that move split by the
    interpolation weights, the endpoints stay fixed. Repeats until clear or ``iterations`` (numba, no allocation per
    point: cheap enough for every sample)."""
    b_n, w, _ = x.shape
    n_c = centres.shape[0]
    move = np.zeros((w, 2))
    weight = np.zeros(w)
    near = np.zeros((w - 1, n_c + 1), dtype=np.bool_)  # the last column: near any centre
    for b in range(b_n):
        for _ in range(iterations):
            move[:] = 0.0
            weight[:] = 0.0
            clear = True
            # A segment farther than ``radius`` from a centre holds no dense point that could ask to move: skip its
            # points for that circle (a bound, not an approximation: the answer is the same, in a fraction of the
            # time, as most segments of most samples pass far from every obstacle).
            if prune:
                any_near = _near_segments(x, b, centres, radius, half_size, near)
            else:  # every point checked: the reference the tests hold the pruned loop to
                near[:] = True
                any_near = n_c > 0
            if not any_near and not use_land:
                break
            for j in range(DENSE_POINTS):
                s = j * (w - 1.0) / (DENSE_POINTS - 1)
                i = min(int(s), w - 2)
                if not use_land and not near[i, n_c]:
                    continue
                f = s - i
                px = x[b, i, 0] * (1 - f) + x[b, i + 1, 0] * f
                py = x[b, i, 1] * (1 - f) + x[b, i + 1, 1] * f
                for c in range(n_c):
                    if not near[i, c]:
                        continue
                    dx = (px - centres[c, 0]) * half_size[0]
                    dy = (py - centres[c, 1]) * half_size[1]
                    r = math.sqrt(dx * dx + dy * dy)
                    if r < radius:
                        clear = False
                        k = (radius - r) / max(r, 1e-6)
                        _accumulate(move, weight, i, f, dx * k / half_size[0], dy * k / half_size[1])
                if use_land:
                    dx, dy = _land_step(land_distance, (px + 1.0) * half_size[0], (py + 1.0) * half_size[1],
                                        land_target)
                    if dx != 0.0 or dy != 0.0:
                        clear = False
                        _accumulate(move, weight, i, f, dx / half_size[0], dy / half_size[1])
            if clear:
                break
            _apply(x, b, move, weight, upper)


@njit(cache=True, nogil=True)
def _land_step(land_distance, cx, cy, target):
    """(dx, dy) in cells that moves (cx, cy) up the signed distance field to ``target``; (0, 0) if clear."""
    nx, ny = land_distance.shape
    xi = min(max(int(round(cx)), 0), nx - 1)
    yi = min(max(int(round(cy)), 0), ny - 1)
    d = land_distance[xi, yi]
    if d >= target:
        return 0.0, 0.0
    gx = land_distance[min(xi + 3, nx - 1), yi] - land_distance[max(xi - 3, 0), yi]
    gy = land_distance[xi, min(yi + 3, ny - 1)] - land_distance[xi, max(yi - 3, 0)]
    g = math.sqrt(gx * gx + gy * gy)
    if g < 1e-6:
        return 0.0, 0.0
    return gx / g * (target - d), gy / g * (target - d)


@njit(cache=True, nogil=True)
def _project_land(x, land_distance, half_size, target, upper):
    """In place on normalised paths: waypoints nearer than ``target`` cells to land step out along the field."""
    for b in range(x.shape[0]):
        for k in range(x.shape[1]):
            dx, dy = _land_step(land_distance, (x[b, k, 0] + 1.0) * half_size[0], (x[b, k, 1] + 1.0) * half_size[1],
                                target)
            if dx != 0.0 or dy != 0.0:
                x[b, k, 0] = min(max(x[b, k, 0] + dx / half_size[0], -1.0), upper[0])
                x[b, k, 1] = min(max(x[b, k, 1] + dy / half_size[1], -1.0), upper[1])


@njit(cache=True, nogil=True)
def _norm32(dx, dy):
    """|(dx, dy)| of float32s as torch's vectorised norm computes it: sqrt(fma(dy, dy, dx * dx)) in float32 (the
    fused multiply-add as float64 arithmetic, exact for float32 operands but for the final rounding)."""
    return np.sqrt(np.float32(np.float64(dy) * np.float64(dy) + np.float64(dx * dx)))


@njit(cache=True, nogil=True)
def _inpaint(x, start, target, snap):
    """``PathGeometry.inpaint`` on float32 arrays, in place, in the same float32 steps as the torch version."""
    for b in range(x.shape[0]):
        x[b, 0, 0], x[b, 0, 1] = start[b, 0], start[b, 1]
        x[b, -1, 0], x[b, -1, 1] = target[b, 0], target[b, 1]
        for k in range(x.shape[1]):
            dx, dy = x[b, k, 0] - target[b, 0], x[b, k, 1] - target[b, 1]
            if _norm32(dx, dy) < snap:
                x[b, k, 0], x[b, k, 1] = target[b, 0], target[b, 1]
        x[b, 0, 0], x[b, 0, 1] = start[b, 0], start[b, 1]


@njit(cache=True, nogil=True)
def _project(x, upper, centres, scale, radius, land_distance, use_land, half_size, land_target, upper64):
    """``PathGeometry.project`` on a float32 array, in place: clamp into the map, push waypoints inside a disc out
    to ``radius`` (the discs in order), then off land. The same float32 operations, in the same order, as torch
    would run them on the whole batch (tested bit for bit), without one dispatch per operation and disc."""
    lo = np.float32(-1.0)
    tiny = np.float32(1e-6)
    for b in range(x.shape[0]):
        for k in range(x.shape[1]):
            px = max(min(x[b, k, 0], upper[0]), lo)
            py = max(min(x[b, k, 1], upper[1]), lo)
            for c in range(centres.shape[0]):
                dx, dy = (px - centres[c, 0]) * scale[0], (py - centres[c, 1]) * scale[1]
                r = _norm32(dx, dy)
                if r < radius:
                    r = max(r, tiny)
                    px = centres[c, 0] + dx / r * radius / scale[0]
                    py = centres[c, 1] + dy / r * radius / scale[1]
            x[b, k, 0], x[b, k, 1] = px, py
    if use_land:
        _project_land(x, land_distance, half_size, land_target, upper64)


@njit(cache=True, nogil=True)
def _constrained_step(x0, x, noise, c0, ct, spread, start, target, snap, upper, centres, scale, radius,
                      land_distance, use_land, half_size, land_target, upper64):
    """One reverse step between its constraints, in place on ``x`` (float32): the prediction ``x0`` inpainted, the
    scheduler's mean ``c0 * x0 + ct * x`` plus ``spread * noise`` (``noise`` empty: none), inpainted again and
    projected. The float32 operations torch runs for ``DiffusionScheduler.step`` (each scalar rounded to float32,
    each product and sum rounded on its own) between ``_inpaint`` and ``_project``, in one call instead of a
    dispatch per operation (tested bit for bit)."""
    _inpaint(x0, start, target, snap)
    a, c, s = np.float32(c0), np.float32(ct), np.float32(spread)
    noisy = noise.shape[0] > 0
    for b in range(x.shape[0]):
        for k in range(x.shape[1]):
            for d in range(2):
                mean = np.float32(np.float32(a * x0[b, k, d]) + np.float32(c * x[b, k, d]))
                x[b, k, d] = np.float32(mean + np.float32(s * noise[b, k, d])) if noisy else mean
    _inpaint(x, start, target, snap)
    _project(x, upper, centres, scale, radius, land_distance, use_land, half_size, land_target, upper64)


def domain_obstacles(cfg: DomainConfig, world: World, obstacle_clearance: float, land_clearance: float) -> Obstacles:
    """What validity keeps clear of, exactly (``models.path_validity``): the circle obstacles (keep-out
    ``obstacle_clearance`` from the centre), the world file's discs and polygons and the land raster (keep-out
    ``land_clearance``). Built once per domain, when its geometry is (the land's boundary cells: about 1 s for Narco),
    from the world's own land and distance arrays, never copies of them."""
    k = land_clearance
    circles = [c.center for c in cfg.circles]
    discs = [(x, y, 0.0, obstacle_clearance) for x, y in circles]
    discs += [(x, y, r, k) for x, y, r in cfg.obstacles.circles]
    labels = [f"the obstacle at ({x:g}, {y:g})" for x, y in circles]
    labels += [f"the obstacle disc at ({x:g}, {y:g})" for x, y, _ in cfg.obstacles.circles]
    land = None
    if world.land is not None and world.land_distance is not None:
        land = LandCells.of(world.land, world.land_distance, k)
    return Obstacles.of(cfg.width, cfg.height, discs, [(p, k) for p in cfg.obstacles.polygons], land, labels,
                        [f"obstacle polygon {i}" for i in range(len(cfg.obstacles.polygons))])


@dataclass
class PathGeometry:
    width: float
    height: float
    circles: np.ndarray  # (k, 2) centres, cells
    obstacle_clearance: float  # validity: dense points farther than this from a centre
    projection_radius: float  # constraint during sampling: waypoints pushed out to this radius
    land_distance: np.ndarray | None  # signed: negative on land (World.signed_land_distance)
    land_clearance: float
    land_projection: float
    snap_radius: float = 0.1  # normalised: waypoints this close to the target are snapped onto it
    obstacles: Obstacles | None = None  # what validity keeps clear of, exactly (``for_domain`` builds it)

    @classmethod
    def for_domain(cls, cfg: DomainConfig, world: World) -> PathGeometry:
        circles = np.array([c.center for c in cfg.circles], dtype=np.float64).reshape(-1, 2)
        # Sampling keeps paths 5 cells outside the motion rule's 160-cell deflection band: a waypoint inside it cannot
        # be reached by a mover that slides along the tangent there (found with a served episode stuck at 151 cells).
        projection = max((c.deflect_outer for c in cfg.circles), default=150.0) + 5.0
        obstacle_clearance, land_clearance = 140.0, 20.0
        return cls(float(cfg.width), float(cfg.height), circles, obstacle_clearance, projection,
                   world.signed_land_distance, land_clearance, 40.0,
                   obstacles=domain_obstacles(cfg, world, obstacle_clearance, land_clearance))

    @property
    def scale(self) -> np.ndarray:
        return np.array([self.width, self.height])

    @property
    def _land(self) -> np.ndarray:
        """The signed land distance for the kernels; without land, a 1 x 1 stand-in they never read."""
        return self.land_distance if self.land_distance is not None else _NO_LAND

    @property
    def upper(self) -> np.ndarray:
        """Normalised coordinates of the last cell on each axis (the map is [0, size - 1])."""
        return self.normalise(self.scale - 1.0)

    # ------------------------------------------------------------------ normalisation
    def normalise(self, cells: np.ndarray) -> np.ndarray:
        return np.asarray(cells, dtype=np.float64) / self.scale * 2.0 - 1.0

    def cells(self, normalised: np.ndarray) -> np.ndarray:
        return (np.asarray(normalised, dtype=np.float64) + 1.0) / 2.0 * self.scale

    # ------------------------------------------------------------------ inpainting and constraints (in place)
    def inpaint(self, x: torch.Tensor, start: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Waypoint 0 := start, last := target; snap waypoints near the target onto it (method.md §2). Training
        needs it differentiable (torch operations); sampling runs the same float32 steps in one numba call."""
        if not x.requires_grad and x.dtype == torch.float32:
            _inpaint(x.numpy(), start.numpy(), target.numpy(), np.float32(self.snap_radius))
            return x
        x[:, 0] = start
        x[:, -1] = target
        near = (x - target[:, None]).norm(dim=2, keepdim=True) < self.snap_radius
        x.copy_(torch.where(near, target[:, None], x))  # a masked copy without boolean indexing's gather/scatter
        x[:, 0] = start
        return x

    def project(self, x: torch.Tensor) -> torch.Tensor:
        """Constraints applied at every denoising step (float32 paths): inside the map, waypoints out of the
        obstacle discs and off land. (Cheaper than the reference's 10 Adam steps of guidance per step, and exact for
        waypoints.)"""
        _project(x.numpy(), *self._projection_arguments)
        return x

    def constrained_step(self, x0: torch.Tensor, x: torch.Tensor, noise: torch.Tensor | None, scheduler: Any,
                         index: int, start: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """``scheduler.step(index)`` between the inpainting of its prediction ``x0`` and the inpainting and
        projection of its result: what a sampling step does. On float32 paths, in place on ``x``, bit for bit in
        one numba call (``DiffusionScheduler.coefficients``); otherwise the calls one by one."""
        plain = all(t.dtype == torch.float32 and not t.requires_grad for t in (x0, x, start, target))
        if not plain or not x.is_contiguous() or not x0.is_contiguous():
            x.copy_(scheduler.step(self.inpaint(x0, start, target), index, x, noise=noise))
            return self.project(self.inpaint(x, start, target))
        c0, ct, spread = scheduler.coefficients(index)
        none = np.zeros((0, 1, 2), np.float32)
        _constrained_step(x0.numpy(), x.numpy(), none if noise is None else noise.numpy(), c0, ct, spread,
                          start.numpy(), target.numpy(), np.float32(self.snap_radius), *self._projection_arguments)
        return x

    @functools.cached_property
    def _projection_arguments(self) -> tuple:
        """``_project``'s arguments after the paths: fixed for a geometry, so made once, not at every step."""
        f32 = np.float32
        scale = (self.scale / 2.0).astype(f32)
        centres = (self.circles.astype(f32).reshape(-1, 2) / (scale * f32(2.0)) * f32(2.0) - f32(1.0)).astype(f32)
        return (self.upper.astype(f32), centres, scale, f32(self.projection_radius), self._land,
                self.land_distance is not None, self.scale / 2.0, self.land_projection, self.upper)

    def repair(self, x: torch.Tensor, iterations: int = 30, prune: bool = True) -> torch.Tensor:
        """Push whole segments, not just waypoints, out of the obstacle discs and off land (see ``_repair``)."""
        _repair(x.numpy(), self.normalise(self.circles), self.projection_radius, self._land, self.land_projection,
                self.land_distance is not None, self.scale / 2.0, iterations, self.upper, prune)  # shares memory
        return x

    # ------------------------------------------------------------------ validity (numpy, cells)
    def clearance(self, paths: np.ndarray) -> np.ndarray:
        """Per path: the smallest margin (cells) by which the path clears a constraint (> 0: valid; exact below
        ``models.path_validity.EXACT_BELOW``, -inf off the map)."""
        assert self.obstacles is not None, "a geometry made by PathGeometry.for_domain"
        return self.obstacles.clearance(paths)

    def valid(self, paths: np.ndarray, start: np.ndarray, targets: np.ndarray) -> np.ndarray:
        ends = (np.abs(paths[:, 0] - start).max(axis=1) <= 0.5) & (np.abs(paths[:, -1] - targets).max(axis=1) <= 0.5)
        return ends & (self.clearance(paths) > 0)
