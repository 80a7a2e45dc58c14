"""Grid uploads as a hostile client sends them: PNGs inflate with a ceiling, the bytes their header's size needs and
not one more (the outage-and-hostile-clients issue, item 5); parser errors carry no memory addresses (item 6)."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.errors import HttpError
from service.grids import _plain, decode, png_raw_size


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _png(width: int, height: int, raw: bytes, interlace: int = 0) -> bytes:
    """A grey 8-bit PNG whose image data is ``raw`` (scanlines with their filter bytes), deflated."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, interlace)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(raw, 9))
            + _chunk(b"IEND", b""))


def test_the_raw_size_of_a_png_by_its_header() -> None:
    assert png_raw_size(243, 243, 8, 0, False) == 243 * 244
    assert png_raw_size(10, 3, 16, 6, False) == 3 * (1 + 10 * 8)  # RGBA, 16 bits
    assert png_raw_size(9, 2, 1, 0, False) == 2 * (1 + 2)  # 1-bit grey: 9 pixels in 2 bytes
    # Adam7 on 8 x 8: passes of 1x1, 1x1, 2x1, 2x2, 4x2, 4x4 and 8x4 pixels, a filter byte per row of each
    assert png_raw_size(8, 8, 8, 0, True) == 2 + 2 + 3 + 2 * 3 + 2 * 5 + 4 * 5 + 4 * 9
    assert png_raw_size(1, 1, 8, 0, True) == 2  # only the first pass has a pixel


@pytest.mark.parametrize("image", [np.zeros((243, 243), np.uint8), np.full((20, 30), 40000, np.uint16),
                                   np.zeros((50, 70, 3), np.uint8), np.zeros((5, 7, 4), np.uint8)],
                         ids=["grey8", "grey16", "rgb", "rgba"])
def test_honest_pngs_decode(image: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", image)
    assert ok and decode(buf.tobytes(), "image/png", 10**6).shape == image.shape[:2]


def test_a_png_whose_data_outgrows_its_header_is_refused() -> None:
    honest = _png(243, 243, b"\x00" * (243 * 244))
    assert decode(honest, "image/png", 10**6).shape == (243, 243)
    bomb = _png(243, 243, b"\x00" * 50_000_000)  # about 50 KB that inflate to 50 MB
    assert len(bomb) < 100_000
    with pytest.raises(HttpError) as err:
        decode(bomb, "image/png", 10**6)
    assert err.value.status == 422 and err.value.field == "body" and "inflates past" in err.value.message
    one_more = _png(243, 243, b"\x00" * (243 * 244 + 1))  # the ceiling is exact
    with pytest.raises(HttpError):
        decode(one_more, "image/png", 10**6)


def test_a_bomb_upload_is_a_422_naming_the_body(client: TestClient) -> None:
    bomb = _png(243, 243, b"\x00" * 50_000_000)
    r = client.put("/v1/costmaps/bomb?domain=prisoner_escape", content=bomb, headers={"content-type": "image/png"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "body"
    assert client.get("/v1/costmaps/bomb").status_code == 404


def test_parser_messages_carry_no_memory_address() -> None:
    said = _plain(ValueError("cannot use <numpy.dtype object at 0x7f3a2b10> or <function f at 0xDEADBEEF>"))
    assert "0x" not in said and "<numpy.dtype>" in said and "<function f>" in said
    assert len(_plain(ValueError("x" * 10_000))) == 300
