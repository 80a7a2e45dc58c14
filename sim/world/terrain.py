"""Seeded terrain synthesis.

Everything here is built from numpy's PCG64 streams and element-wise float64 arithmetic (no BLAS, no
library resampling), so the same seed gives the same bytes on every machine. Arrays are indexed [x, y].
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from ..domains.config import ObstacleLayer, TerrainConfig, VisibilityRegion

Array = np.ndarray


def _cubic_weights(frac: Array) -> Array:
    """Keys cubic-convolution weights (a = -0.5, the usual 'bicubic') for offsets -1, 0, 1, 2."""
    a = -0.5
    t = frac
    w = np.empty((*t.shape, 4), dtype=np.float64)
    d = 1.0 + t
    w[..., 0] = ((a * d - 5 * a) * d + 8 * a) * d - 4 * a
    d = t
    w[..., 1] = ((a + 2) * d - (a + 3)) * d * d + 1
    d = 1.0 - t
    w[..., 2] = ((a + 2) * d - (a + 3)) * d * d + 1
    d = 2.0 - t
    w[..., 3] = ((a * d - 5 * a) * d + 8 * a) * d - 4 * a
    return w


def _axis_interpolation(n: int, spacing: float) -> tuple[Array, Array]:
    """Lattice indices (n, 4) and weights (n, 4) for cells 0..n-1 on a lattice of the given spacing."""
    return _lattice_interpolation(np.arange(n, dtype=np.float64) / spacing)


def _lattice_interpolation(pos: Array) -> tuple[Array, Array]:
    """Indices into a lattice padded by one node, and cubic weights, for positions in lattice units."""
    base = np.floor(pos).astype(np.int64)
    idx = base[:, None] + np.arange(-1, 3)[None, :] + 1  # +1: the lattice is padded by one node
    return idx, _cubic_weights(pos - base)


def _upsample_axis0(lattice: Array, n: int, spacing: float) -> Array:
    """Bicubic upsampling along axis 0 to ``n`` cells; rows in one lattice interval share their 4 nodes."""
    out = np.empty((n, *lattice.shape[1:]), dtype=np.float64)
    idx, w = _axis_interpolation(n, spacing)
    base = idx[:, 0]
    for b in np.unique(base):
        rows = np.nonzero(base == b)[0]
        lo, hi = rows[0], rows[-1] + 1
        acc = lattice[b] * w[lo:hi, 0, None]
        for k in range(1, 4):
            acc += lattice[b + k] * w[lo:hi, k, None]
        out[lo:hi] = acc
    return out


def value_noise(shape: tuple[int, int], spacings: tuple[int, ...], amplitudes: tuple[float, ...],
                rng: np.random.Generator) -> Array:
    """Sum of octaves of white noise on lattices, bicubically upsampled; float64 of ``shape``."""
    width, height = shape
    field = np.zeros(shape, dtype=np.float64)
    for spacing, amplitude in zip(spacings, amplitudes, strict=True):
        nx = int(math.ceil((width - 1) / spacing)) + 4
        ny = int(math.ceil((height - 1) / spacing)) + 4
        lattice = rng.standard_normal((nx, ny))
        along_y = _upsample_axis0(lattice.T, height, spacing).T  # (nx, height), small
        octave = _upsample_axis0(along_y, width, spacing)
        octave *= amplitude
        field += octave
    return field


def equalize(field: Array) -> Array:
    """Histogram equalisation: rank / (N - 1).

    Ranks come from one integer sort of order-preserving keys whose low bits hold the cell index, so ties
    (values equal to about 1e-8 relative) are broken by position and the result does not depend on the sort
    algorithm; this is several times faster than ``argsort`` on tens of millions of cells.
    """
    flat = np.ascontiguousarray(field.ravel(), dtype=np.float64)
    n = flat.size
    index_bits = max(1, int(n - 1).bit_length())
    bits = flat.view(np.int64)
    key = bits ^ ((bits >> np.int64(63)) & np.int64(0x7FFFFFFFFFFFFFFF))  # order-preserving for IEEE doubles
    key = ((key >> np.int64(index_bits)) << np.int64(index_bits)) | np.arange(n, dtype=np.int64)
    key.sort()
    order = key & np.int64((1 << index_bits) - 1)
    ranks = np.empty(n, dtype=np.float64)
    ranks[order] = np.arange(n, dtype=np.float64)
    ranks /= n - 1
    return ranks.reshape(field.shape)


def visibility_value_noise(width: int, height: int, cfg: TerrainConfig) -> Array:
    """Prisoner's synthesized visibility map (prisoner_escape.md §4): {dark} ∪ [threshold, 1]."""
    rng = np.random.default_rng(cfg.map_seed)
    u = equalize(value_noise((width, height), cfg.spacings, cfg.amplitudes, rng))
    v = cfg.low + (1.0 - cfg.low) * u
    v[v < cfg.dark_threshold] = cfg.dark_value
    return v.astype(np.float32)


def visibility_uniform(width: int, height: int, cfg: TerrainConfig) -> Array:
    return np.full((width, height), cfg.value, dtype=np.float32)


def visibility_fallback(width: int, height: int, cfg: TerrainConfig) -> Array:
    """The reference's fallback map: 1.0 except a centred square of ``cfg.value``."""
    v = np.ones((width, height), dtype=np.float32)
    half = cfg.fallback_square // 2
    cx, cy = width // 2, height // 2
    v[cx - half:cx + half, cy - half:cy + half] = cfg.value
    return v


def _densify_polyline(points: Array, spacing: float) -> tuple[Array, Array, Array]:
    """Points every ``spacing`` along a polyline, their arc length and unit normals."""
    seg = np.diff(points, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.arange(0.0, cum[-1], spacing)
    s = np.append(s, cum[-1])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[k]) / seg_len[k]
    pts = points[k] + frac[:, None] * seg[k]
    tangent = seg[k] / seg_len[k, None]
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)  # right-hand normal
    return pts, s, normal


def coast_polygon(width: int, height: int, cfg: TerrainConfig, rng: np.random.Generator) -> Array:
    """The displaced coast closed around the land side (the map's top-right corner)."""
    base = np.asarray(cfg.coast, dtype=np.float64)
    pts, s, normal = _densify_polyline(base, 10.0)
    # Orient the normal toward the land corner.
    corner = np.array([width - 1.0, height - 1.0])
    mid = len(pts) // 2
    if np.dot(corner - pts[mid], normal[mid]) < 0:
        normal = -normal
    n_lat = int(math.ceil(s[-1] / cfg.coast_correlation)) + 4
    lattice = rng.uniform(-1.0, 1.0, size=n_lat)
    idx, w = _lattice_interpolation(s / cfg.coast_correlation)
    noise = np.zeros(len(s))
    for k in range(4):
        noise += lattice[idx[:, k]] * w[:, k]
    disp = np.clip(noise * cfg.coast_amplitude, -cfg.coast_amplitude, cfg.coast_amplitude)
    shore = pts + disp[:, None] * normal
    # Close the polygon along the map's right and top edges (the endpoints sit on the top and bottom edges).
    closing = np.array([[width - 1.0, shore[-1, 1]], [width - 1.0, height - 1.0], [shore[0, 0], height - 1.0]])
    return np.concatenate([shore, closing])


def sea_layers(width: int, height: int, cfg: TerrainConfig, spawn_box: tuple[int, int, int, int],
               hideouts: Array) -> tuple[Array, Array]:
    """Narco's land mask (uint8, 1 = land) and visibility from a static wave field (narco_interdiction.md §3.1)."""
    rng = np.random.default_rng(cfg.map_seed)
    poly = coast_polygon(width, height, cfg, rng)
    land_hw = np.zeros((height, width), dtype=np.uint8)  # cv2 works in (row = y, col = x)
    cv2.fillPoly(land_hw, [np.rint(poly).astype(np.int32).reshape(-1, 1, 2)], 1)
    # Islands: discs away from the start box, the hideouts and the coast.
    coast_dist = cv2.distanceTransform((1 - land_hw).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    x0, x1, y0, y1 = spawn_box
    d_start, d_hide, d_coast = cfg.island_clearance
    placed = 0
    for _ in range(100_000):
        if placed >= cfg.islands:
            break
        cx, cy = rng.uniform(0, width - 1), rng.uniform(0, height - 1)
        r = rng.uniform(*cfg.island_radius)
        dx = max(x0 - cx, 0.0, cx - x1)
        dy = max(y0 - cy, 0.0, cy - y1)
        if math.hypot(dx, dy) < d_start + r:
            continue
        if np.min(np.hypot(hideouts[:, 0] - cx, hideouts[:, 1] - cy)) < d_hide + r:
            continue
        if coast_dist[int(cy), int(cx)] < d_coast + r:
            continue
        cv2.circle(land_hw, (int(round(cx)), int(round(cy))), int(round(r)), 1, thickness=-1)
        placed += 1
    for hx, hy in hideouts:
        cv2.circle(land_hw, (int(round(hx)), int(round(hy))), int(round(cfg.hideout_water_radius)), 0, thickness=-1)
    land = np.ascontiguousarray(land_hw.T)
    u = equalize(value_noise((width, height), cfg.spacings, cfg.amplitudes, rng))
    if cfg.wave_divisor > 0.0:
        lo, hi = cfg.wave_range
        cv = ((lo + (hi - lo) * u) / cfg.wave_divisor).astype(np.float32)
    else:
        a, b = cfg.cv_from_waves
        cv = (a - b * u).astype(np.float32)
    cv[land == 1] = cfg.land_cv
    return land, cv


def distance_to(mask: Array) -> Array:
    """Exact Euclidean distance (cells, float32, [x, y]) from every cell to the nearest cell where mask is set."""
    free = (mask == 0).astype(np.uint8).T  # cv2: distance to the nearest zero pixel
    dist = cv2.distanceTransform(np.ascontiguousarray(free), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.ascontiguousarray(dist.T)


class RasterError(ValueError):
    """A raster file that cannot serve as a layer: ``field`` names the world-file key that pointed at it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


MAX_RASTER_PIXELS = 64 << 20  # 8192 x 8192: a layer is resampled to the extent anyway; past it, a mistake or a bomb


def _raster_size(path: str) -> tuple[int, int] | None:
    """(columns, rows) from a PNG's header or a .npy's, without decoding it; None when it cannot be read."""
    try:
        with open(path, "rb") as f:
            if path.endswith(".npy"):  # the header alone: the data may be missing (a header that claims 75 GB)
                major, _ = np.lib.format.read_magic(f)
                read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
                shape = read(f)[0]
                return (int(shape[1]), int(shape[0])) if len(shape) == 2 else (0, 0)
            head = f.read(24)
        if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
            return None
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    except (OSError, ValueError, TypeError):
        return None


def read_raster(path: str, width: int, height: int, field: str, kind: str) -> Array:
    """A PNG or ``.npy`` image as a [x, y] layer of the extent (row 0 of the image is the north edge, column 0 the
    west edge: maps are drawn north up). ``kind`` ``unit``: values in [0, 1] (PNG levels scale to it), resampled
    bilinearly; ``mask``: non-zero = set, resampled by nearest cell. The aspect ratio must be the extent's (2 %)."""
    size = _raster_size(path)
    if size is None and not path.endswith(".npy"):  # OpenCV decodes whatever it is given, a 100 MP TIFF included
        raise RasterError(field, f"cannot read {Path(path).name} as a PNG image: its first bytes are no PNG signature "
                                 "and header")
    if size is not None and size[0] * size[1] > MAX_RASTER_PIXELS:
        raise RasterError(field, f"is {size[0]} x {size[1]} pixels; at most {MAX_RASTER_PIXELS:,} pixels are read "
                                 "(it is resampled to the extent anyway)")
    if path.endswith(".npy"):
        try:
            img = np.load(path, allow_pickle=False)
        except (OSError, ValueError, MemoryError) as exc:
            raise RasterError(field, f"cannot read {path} as .npy: {exc}") from None
        if img.ndim != 2 or img.dtype.kind not in "biuf":
            raise RasterError(field, f"needs a 2-D numeric array, not {img.dtype} of shape {img.shape}")
        img = img.astype(np.float64)
        if not np.isfinite(img).all():
            raise RasterError(field, "holds NaN or infinite values")
    else:
        raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise RasterError(field, f"cannot read {path} as an image (PNG or .npy)")
        if raw.ndim == 3:
            raw = cv2.cvtColor(raw[..., :3], cv2.COLOR_BGR2GRAY)
        img = raw.astype(np.float64) / float(np.iinfo(raw.dtype).max if raw.dtype.kind in "iu" else 1.0)
    rows, cols = img.shape
    if rows < 2 or cols < 2:
        raise RasterError(field, f"is {cols} x {rows} pixels; it needs at least 2 x 2")
    if abs(cols / rows - width / height) > 0.02 * (width / height):
        raise RasterError(field, f"is {cols} x {rows} pixels (width x height) but the extent is {width} x {height} "
                                 "cells: the aspect ratios must match (within 2 %)")
    if kind == "unit":
        if img.min() < 0.0 or img.max() > 1.0:
            raise RasterError(field, f"values must lie in [0, 1]; they span [{img.min():g}, {img.max():g}]")
        out = cv2.resize(img.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
        out = np.clip(out, 0.0, 1.0)
    else:
        out = cv2.resize((img != 0).astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(out[::-1].T)


def visibility_raster(width: int, height: int, cfg: TerrainConfig) -> Array:
    return read_raster(cfg.raster, width, height, "visibility.file", "unit").astype(np.float32)


def shapes_mask(width: int, height: int, discs: tuple[tuple[float, float, float], ...] = (),
                polygons: tuple[tuple[tuple[float, float], ...], ...] = ()) -> Array:
    """[x, y] uint8 mask of the cells whose centres lie inside any of the discs ``(x, y, r)`` or polygons."""
    mask_hw = np.zeros((height, width), dtype=np.uint8)  # cv2 works in (row = y, col = x)
    for x, y, r in discs:
        cv2.circle(mask_hw, (int(round(x)), int(round(y))), int(round(r)), 1, thickness=-1)
    for poly in polygons:
        cv2.fillPoly(mask_hw, [np.rint(np.asarray(poly)).astype(np.int32).reshape(-1, 1, 2)], 1)
    return np.ascontiguousarray(mask_hw.T)


def obstacle_mask(width: int, height: int, layer: ObstacleLayer) -> Array:
    """The impassable cells of an obstacle layer, [x, y] uint8 (discs and polygons filled, cell centres inside)."""
    mask = shapes_mask(width, height, layer.circles, layer.polygons)
    if layer.mask:
        mask |= read_raster(layer.mask, width, height, "obstacles.mask", "mask")
    return mask


def polygon_cells(width: int, height: int, polygon: tuple[tuple[float, float], ...]) -> Array:
    """[x, y] uint8 mask of the cells inside a polygon."""
    return shapes_mask(width, height, polygons=(polygon,))


def paint_regions(visibility: Array, regions: tuple[VisibilityRegion, ...]) -> Array:
    """The visibility layer with each region's value painted over it, in order (a copy; the cached layer stays).
    Each shape is rasterised in its own bounding window, so a small region costs its size, not the map's."""
    if not regions:
        return visibility
    out = visibility.copy()
    width, height = out.shape
    for region in regions:
        if region.rect is not None:
            x0, y0, x1, y1 = region.rect
            out[max(x0, 0):x1 + 1, max(y0, 0):y1 + 1] = region.value
            continue
        if region.disc is not None:
            x, y, r = region.disc
            xs, ys = [x - r, x + r], [y - r, y + r]
        else:
            xs, ys = [p[0] for p in region.polygon], [p[1] for p in region.polygon]
        a, b = max(int(math.floor(min(xs))) - 1, 0), min(int(math.ceil(max(xs))) + 2, width)
        c, d = max(int(math.floor(min(ys))) - 1, 0), min(int(math.ceil(max(ys))) + 2, height)
        if a >= b or c >= d:
            continue  # wholly off the map
        discs = ((region.disc[0] - a, region.disc[1] - c, region.disc[2]),) if region.disc else ()
        polygons = (tuple((px - a, py - c) for px, py in region.polygon),) if region.polygon else ()
        inside = shapes_mask(b - a, d - c, discs, polygons)
        out[a:b, c:d][inside != 0] = region.value
    return out
