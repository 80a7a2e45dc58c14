"""Uploaded costmap grids: PNG, .npy or JSON in, a float64 (rows, cols) array out, or a typed 422.

Each format's size is read from its header and refused past the cell limit before anything is decoded: a
389 KB PNG of 20000 x 20000 zeros inflates to 400 MB (3.4 GB at the peak of the old float conversion), and a
.npy header can claim any shape. Only plain numbers pass: bool, int, uint or float arrays; JSON grids of
numbers that are not bools, strings or non-finite. The caller runs ``decode`` in a worker thread.
"""

from __future__ import annotations

import io
import re
import struct
import zlib
from typing import Any

import cv2
import numpy as np
from pydantic import TypeAdapter, ValidationError

from .errors import invalid
from .schemas.types import Real, RequestModel

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NPY_TYPES = ("application/octet-stream", "application/x-npy")
_Rows = list[list[Real]]
_ROWS: TypeAdapter[_Rows] = TypeAdapter(_Rows)


class _GridBody(RequestModel):  # an unknown field is refused, as on every route with a body
    grid: _Rows


def decode(body: bytes, content_type: str, max_cells: int) -> np.ndarray:
    ct = content_type.split(";")[0].strip().lower()
    if ct == "image/png":
        return _png(body, max_cells)
    if ct in NPY_TYPES:
        return _npy(body, max_cells)
    if ct == "application/json":
        return _json(body, max_cells)
    raise invalid("bad_content_type", f"content type {ct!r} is not supported: use image/png, application/x-npy "
                  "(or application/octet-stream) or application/json", "Content-Type")


def check_cells(rows: int, cols: int, max_cells: int) -> None:
    if rows * cols > max_cells:  # Python ints: a claimed shape cannot overflow
        raise invalid("grid_too_large", f"a {rows} x {cols} grid ({rows * cols} cells) exceeds the limit "
                      f"{max_cells}", "grid")


def _png(body: bytes, max_cells: int) -> np.ndarray:
    # The signature, then IHDR first (the PNG spec's order): 4-byte length 13, type, width, height.
    if not body.startswith(PNG_SIGNATURE):
        raise invalid("bad_grid", "the body is not a PNG (no PNG signature; JPEG, BMP or TIFF are not accepted)",
                      "body")
    if len(body) < 33 or body[8:16] != b"\x00\x00\x00\x0dIHDR":
        raise invalid("bad_grid", "the PNG has no IHDR header", "body")
    width, height = struct.unpack(">II", body[16:24])
    if width == 0 or height == 0:
        raise invalid("bad_grid", f"the PNG header says {width} x {height} pixels", "body")
    check_cells(height, width, max_cells)
    _check_inflated_size(body, width, height)
    img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise invalid("bad_grid", "the body is not a readable PNG", "body")
    if img.ndim == 3:
        img = img[..., 0]
    return img.astype(np.float64) / (65535.0 if img.dtype == np.uint16 else 255.0)


# Samples per pixel of each PNG colour type (grey, RGB, palette, grey + alpha, RGBA).
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
# Adam7's passes: (x start, y start, x step, y step).
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))


def png_raw_size(width: int, height: int, bit_depth: int, colour_type: int, interlaced: bool) -> int:
    """The bytes a PNG's image data inflates to, by its header: every scanline's filter byte and its samples."""
    bits = _CHANNELS[colour_type] * bit_depth

    def rows(w: int, h: int) -> int:
        return 0 if w == 0 or h == 0 else h * (1 + (w * bits + 7) // 8)

    if not interlaced:
        return rows(width, height)
    return sum(rows((width - x0 + dx - 1) // dx if width > x0 else 0, (height - y0 + dy - 1) // dy if height > y0
                    else 0) for x0, y0, dx, dy in _ADAM7)


def _check_inflated_size(body: bytes, width: int, height: int) -> None:
    """Inflate the image data with a ceiling: what its header's size says, and not a byte more. Only the header's
    width and height were checked before: a 7.5 MiB PNG that said 243 x 243 but inflated to 7.5 GiB took 44 s of
    CPU in the decoder. Here inflating stops at the ceiling, so a bomb is refused after at most the image's own
    size (under 4 MB at the cell limit), in milliseconds."""
    bit_depth, colour_type, interlace = body[24], body[25], body[28]
    if colour_type not in _CHANNELS or bit_depth not in (1, 2, 4, 8, 16):
        raise invalid("bad_grid", f"the PNG header has colour type {colour_type} and bit depth {bit_depth}", "body")
    limit = png_raw_size(width, height, bit_depth, colour_type, interlace == 1)
    inflate = zlib.decompressobj()
    produced, pos = 0, 8
    try:
        while pos + 8 <= len(body):
            length, kind = struct.unpack(">I4s", body[pos:pos + 8])
            data = body[pos + 8:pos + 8 + length]
            pos += 12 + length  # length, type, data, CRC
            if kind == b"IEND":
                break
            if kind != b"IDAT":
                continue
            while data and not inflate.eof:
                produced += len(inflate.decompress(data, limit - produced + 1))
                if produced > limit:
                    raise invalid("bad_grid", f"the PNG's image data inflates past the {limit} bytes its header's "
                                  f"{width} x {height} pixels need (a decompression bomb?)", "body")
                data = inflate.unconsumed_tail
    except zlib.error as exc:
        raise invalid("bad_grid", f"the PNG's image data is not valid zlib ({exc})", "body") from None


def _npy(body: bytes, max_cells: int) -> np.ndarray:
    f = io.BytesIO(body)
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except (ValueError, OSError, EOFError, SyntaxError) as exc:
        raise invalid("bad_grid", f"the body is not a .npy array ({_plain(exc)}; .npz archives and pickles are "
                      "refused)", "body") from None
    if dtype.kind not in "biuf" or dtype.fields is not None or dtype.subdtype is not None:
        raise invalid("bad_grid", f"a .npy grid must hold bool, int, uint or float values, not {dtype.str!r}",
                      "grid")
    # numpy's header parser takes any literal: a shape of (True, True) made read_array raise TypeError (a 500)
    if len(shape) != 2 or not all(type(n) is int for n in shape):
        raise invalid("bad_grid", f"the grid must be 2-D with whole-number sides, got shape {shape}", "grid")
    check_cells(*shape, max_cells)
    try:
        arr = np.lib.format.read_array(io.BytesIO(body), allow_pickle=False)
    except (ValueError, TypeError, OSError, EOFError) as exc:
        raise invalid("bad_grid", f"the .npy body is damaged ({_plain(exc)})", "body") from None
    return np.asarray(arr, dtype=np.float64)


def _plain(exc: Exception) -> str:
    """A parser's message as a client may see it: short, and without the process's memory addresses (the reprs of
    numpy's internals carry them)."""
    return re.sub(r" (?:object )?at 0x[0-9a-fA-F]+", "", str(exc))[:300]


def _json(body: bytes, max_cells: int) -> np.ndarray:
    try:
        rows = _ROWS.validate_json(body) if body.lstrip()[:1] == b"[" else _GridBody.model_validate_json(body).grid
    except ValidationError as exc:
        first: dict[str, Any] = dict(exc.errors()[0])
        loc = [str(p) for p in first["loc"] if p != "grid"]
        field = ".".join(["grid", *loc])
        if first["type"] == "json_invalid":
            raise invalid("bad_grid", f"the body is not valid JSON ({first['msg']})", "body") from None
        if first["type"] == "extra_forbidden":
            name = ".".join(str(p) for p in first["loc"])
            raise invalid("invalid_request", f"{name}: unknown field (a JSON grid body is {{\"grid\": [[...]]}})",
                          name) from None
        raise invalid("bad_grid", f"{field}: {first['msg']} (JSON grids are a 2-D list of numbers or "
                      "{\"grid\": [[...]]})", field) from None
    if not rows or not rows[0] or any(len(r) != len(rows[0]) for r in rows):
        raise invalid("bad_grid", "the grid's rows must all have the same, non-zero length", "grid")
    check_cells(len(rows), len(rows[0]), max_cells)
    return np.asarray(rows, dtype=np.float64)
