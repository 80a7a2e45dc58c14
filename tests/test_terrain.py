"""Terrain synthesis (prisoner_escape.md §4, narco_interdiction.md §3.1)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.domains import NARCO_INTERDICTION, PRISONER_ESCAPE, TerrainConfig, get_domain
from sim.world import build_world, get_world

PRISONER_SHA256 = "935f286f4553d388930fad88f52e64a3b851bff1a45b5cd7360749b44a800ce1"  # map_seed 1
# The first build's layers (narco_interdiction_sensors: c_v = 1 - 0.8 u, 1 on land) and the default's (c_v = h / 15,
# 0 on land); the land mask is the same in both.
NARCO_FIRST_SHA256 = "310c60f8297ac9b058c5aac9cf3c770f46c03e3a797d5254b182fe90ecb7adf7"
NARCO_SHA256 = "5027948aca7d14099ff802c339d2d0400b588ea4292b60fb5e2d11993268b26a"


def test_prisoner_map_is_pinned_and_rebuilds_to_the_same_bytes() -> None:
    assert PRISONER_ESCAPE.terrain.map_seed == 1
    fresh = build_world(PRISONER_ESCAPE, use_cache=False)
    assert fresh.checksum() == PRISONER_SHA256
    assert get_world(PRISONER_ESCAPE).checksum() == PRISONER_SHA256  # the cached copy too


def test_prisoner_map_values_follow_the_recipe() -> None:
    v = get_world(PRISONER_ESCAPE).visibility
    assert v.shape == (2428, 2428) and v.dtype == np.float32
    dark = v == np.float32(0.2)
    assert abs(dark.mean() - 0.15 / 0.7) < 1e-3  # about 21.4 % become 0.2
    rest = v[~dark]
    assert rest.min() >= 0.45 and rest.max() <= 1.0
    hist, _ = np.histogram(rest, bins=11, range=(0.45, 1.0))
    assert hist.min() / hist.max() > 0.95  # uniform on [0.45, 1]
    # Smooth value noise, not white noise: neighbouring cells almost never differ by much.
    assert np.median(np.abs(np.diff(v, axis=0))) < 1e-3


def test_another_seed_gives_another_map() -> None:
    other = PRISONER_ESCAPE.with_options(terrain=TerrainConfig(kind="value_noise", map_seed=0))
    assert build_world(other, use_cache=False).checksum() != PRISONER_SHA256


def test_test_maps() -> None:
    uni = build_world(PRISONER_ESCAPE.with_options(terrain=TerrainConfig(kind="uniform", value=1.0)))
    assert (uni.visibility == 1.0).all()
    fb = build_world(PRISONER_ESCAPE.with_options(terrain=TerrainConfig(kind="fallback", value=0.5))).visibility
    assert (fb == 0.5).sum() == 728 * 728 and fb[1214, 1214] == 0.5 and fb[0, 0] == 1.0


def mountain_mask_rule(x: int, y: int) -> bool:
    """[O] the plus-shaped mountain mask (prisoner_escape.md §3), written out as the spec states it."""
    return (abs(x - 1600) <= 48 and 1703 <= y <= 1897) or (1504 <= x <= 1697 and abs(y - 1800) <= 48)


def test_mountain_mask_matches_the_rule() -> None:
    mask = get_world(PRISONER_ESCAPE).blocked
    xs, ys = np.nonzero(mask)
    assert all(mountain_mask_rule(int(x), int(y)) for x, y in zip(xs[::97], ys[::97], strict=True))
    assert mask.sum() == sum(mountain_mask_rule(x, y) for x in range(1500, 1701) for y in range(1700, 1901))


def test_narco_world() -> None:
    w = get_world(NARCO_INTERDICTION)
    assert w.checksum() == NARCO_SHA256
    assert w.land is not None and w.land_distance is not None
    assert w.land[7883, 3537] == 1 and w.land[0, 0] == 0  # land in the north-east, sea at the start
    for hx, hy in NARCO_INTERDICTION.hideouts_known + NARCO_INTERDICTION.hideouts_unknown:
        assert w.land_distance[int(hx), int(hy)] >= 150  # a water disc around every hideout
    water = w.land == 0
    assert w.visibility[water].min() >= 1.55 / 15 - 1e-6 and w.visibility[water].max() <= 2.90 / 15 + 1e-6
    assert (w.visibility[~water] == 0.0).all()
    h = w.wave_height()
    assert np.nanmin(h) >= 1.55 - 1e-4 and np.nanmax(h) <= 2.90 + 1e-4


def test_the_first_narco_build_keeps_its_layers_on_the_same_land() -> None:
    first = get_world(get_domain("narco_interdiction_sensors"))
    assert first.checksum() == NARCO_FIRST_SHA256
    w = get_world(NARCO_INTERDICTION)
    assert first.land is not None and w.land is not None
    np.testing.assert_array_equal(first.land, w.land)
    water = w.land == 0
    assert first.visibility[water].min() >= 0.2 - 1e-6 and (first.visibility[~water] == 1.0).all()
    h = first.wave_height()
    assert np.nanmin(h) >= 0.5 - 1e-4 and np.nanmax(h) <= 5.0 + 1e-4


def test_camera_layouts_from_text_and_the_seeded_alternative(tmp_path) -> None:
    import math

    from sim.domains import PRISONER_ESCAPE_NEW_CAMERAS, format_cameras, load_cameras, parse_cameras

    cams = parse_cameras(["# layout", "k,100,200", "u, 300.5 ,400", ""])
    assert [(c.x, c.y, c.known) for c in cams] == [(100, 200, True), (300.5, 400, False)]
    path = tmp_path / "cams.txt"
    path.write_text(format_cameras(cams))
    assert load_cameras(path) == cams
    for bad in ["x,1,2", "k,1", "k,one,2"]:
        with pytest.raises(ValueError, match="camera line 1"):
            parse_cameras([bad])
    world = get_world(PRISONER_ESCAPE_NEW_CAMERAS)
    assert len(world.cameras) == 49
    pts = [(c.x, c.y) for c in world.cameras]
    avoid = [(1600, 1800), *PRISONER_ESCAPE.hideouts_known, *PRISONER_ESCAPE.hideouts_unknown]
    assert all(math.dist(p, a) >= 200 for p in pts for a in avoid)
    assert all(math.dist(p, q) >= 150 for i, p in enumerate(pts) for q in pts[:i])
