"""Prisoner Escape, as the reference benchmark runs it (the spec: prisoner_escape.md)."""

from __future__ import annotations

from .config import (
    Camera,
    CircleObstacle,
    DomainConfig,
    HeuristicConfig,
    PursuerType,
    RewardConfig,
    SeededCameras,
    TerrainConfig,
)

MAP_SIZE = 2428
MOUNTAIN_CENTER = (1600.0, 1800.0)

KNOWN_HIDEOUTS = (
    (323, 1623), (1804, 737), (317, 2028), (819, 1615), (1145, 182),
    (1304, 624), (234, 171), (2398, 434), (633, 2136), (1590, 2),
)
UNKNOWN_HIDEOUTS = (
    (376, 1190), (909, 510), (397, 798), (2059, 541), (2011, 103),
    (901, 883), (1077, 1445), (602, 372), (80, 2274), (279, 477),
)
# The 49 fixed cameras; the duplicate (2200, 2200) is kept on purpose ([F], §16).
FIXED_CAMERAS = (
    (1000, 800), (1400, 400), (1750, 1800), (1580, 1200), (2200, 2200), (2000, 2400), (1800, 200), (1000, 1600),
    (110, 1200), (1400, 2000), (1876, 1903), (207, 949), (667, 2380), (311, 768), (323, 1334), (77, 1440),
    (1718, 892), (1596, 628), (659, 1805), (1228, 101), (1111, 1319), (1894, 926), (1778, 2118), (790, 802),
    (1261, 598), (2183, 2324), (750, 149), (588, 663), (1601, 55), (1499, 1722), (1491, 2294), (39, 804),
    (2400, 1000), (2300, 1250), (2366, 2148), (2125, 1330), (1900, 1632), (1800, 1525), (1700, 1300), (1600, 1415),
    (1500, 1202), (1432, 200), (1535, 900), (1742, 851), (1805, 765), (1922, 696), (1028, 2063), (2340, 300),
    (2200, 2200),
)


def mountain_mask_rule(x: int, y: int) -> bool:
    """[O] raster of the plus-shaped mountain mask (prisoner_escape.md §3)."""
    return (abs(x - 1600) <= 48 and 1703 <= y <= 1897) or (1504 <= x <= 1697 and abs(y - 1800) <= 48)


PRISONER_ESCAPE = DomainConfig(
    name="prisoner_escape",
    width=MAP_SIZE,
    height=MAP_SIZE,
    horizon=400,
    # [O] map_seed 1, not the spec's suggested 0: seed 0 puts the whole spawn corner on bright cells (mean c_v 0.90,
    # no dark cell), which hands the pursuers the evader from the first steps and gives every scripted baseline
    # ~1.7x the reference's logged detections; seed 1 reproduces the reference's baseline regime
    # (benchmarks/RESULTS.md, "map seed").
    terrain=TerrainConfig(kind="value_noise", map_seed=1),
    hideouts_known=tuple((float(x), float(y)) for x, y in KNOWN_HIDEOUTS),
    hideouts_unknown=tuple((float(x), float(y)) for x, y in UNKNOWN_HIDEOUTS),
    cameras=tuple(Camera(float(x), float(y), known=False) for x, y in FIXED_CAMERAS),
    pursuers=(
        # Observation order: helicopter, then search party (§12).
        PursuerType("helicopter", max_speed=127.0, beta=0.75, evader_beta=0.7, evader_speed=127.0,
                    battery=401, recharge=40),
        PursuerType("search_party", max_speed=20.0, beta=0.75, evader_beta=3.5, evader_speed=20.0),
    ),
    evader_speed=15.0,
    spawn_box=(2078, 2427, 2078, 2427),
    reach_radius=61.0,
    camera_beta=0.5,
    circles=(CircleObstacle(center=MOUNTAIN_CENTER),),
    local_eta=0.5,
    obs_scale=(2428.0, 2428.0),
    heuristic=HeuristicConfig(),
    reward=RewardConfig(),
)

# [O] The generalisation study's new layout (results.md §3; unpublished): 49 seeded uniform cameras, >= 200 from the
# mountain centre and every hideout candidate, pairwise >= 150 apart.
PRISONER_ESCAPE_NEW_CAMERAS = PRISONER_ESCAPE.with_options(
    name="prisoner_escape_new_cameras",
    models_from="prisoner_escape",  # Table II: the planner and the low level are reused, only the costmap is rebuilt
    cameras=(),
    seeded_cameras=SeededCameras(seed=1, count=49, near_coast=0, min_spacing=150.0, clearance=200.0),
)
