"""Narco Interdiction: a smuggler boat crossing a sea to the coast (the spec: narco_interdiction.md).

The reference has no implementation of this domain; every value here that the supplementary does not give
is the project's choice [O] from the spec's section 3, with Prisoner rules applying where nothing is restated.
"""

from __future__ import annotations

from dataclasses import replace

from .config import DomainConfig, HeuristicConfig, PursuerType, RewardConfig, SeededCameras, TerrainConfig

WIDTH, HEIGHT = 7884, 3538
COAST = ((3900.0, 3537.0), (4600.0, 3300.0), (5300.0, 2950.0), (6200.0, 2500.0), (6900.0, 1950.0),
         (7350.0, 1300.0), (7450.0, 0.0))
KNOWN_HIDEOUTS = ((4840.0, 2900.0), (6400.0, 2030.0), (7150.0, 700.0))
UNKNOWN_HIDEOUTS = ((4170.0, 3180.0), (5640.0, 2500.0), (6920.0, 1480.0))
RENDEZVOUS = ((3000.0, 1500.0), (2000.0, 2500.0), (5000.0, 1000.0), (6300.0, 500.0))

NARCO_INTERDICTION = DomainConfig(
    name="narco_interdiction",
    width=WIDTH,
    height=HEIGHT,
    horizon=500,
    terrain=TerrainConfig(kind="sea", map_seed=0, spacings=(2000, 1000, 500), amplitudes=(1.0, 0.5, 0.25),
                          coast=COAST),
    hideouts_known=KNOWN_HIDEOUTS,
    hideouts_unknown=UNKNOWN_HIDEOUTS,
    cameras=(),
    seeded_cameras=SeededCameras(seed=1, count=40, near_coast=20, coast_distance=1500.0, min_spacing=200.0,
                                 clearance=0.0),
    pursuers=(
        PursuerType("plane", max_speed=250.0, beta=1.5, evader_beta=0.7, evader_speed=250.0,
                    avoids_land=False, destinations="anywhere", spawn="anywhere"),
        PursuerType("boat_1", max_speed=40.0, beta=1.5, evader_beta=3.5, evader_speed=40.0, spawn="free"),
        PursuerType("boat_2", max_speed=40.0, beta=1.5, evader_beta=3.5, evader_speed=40.0, spawn="free"),
    ),
    evader_speed=30.0,
    spawn_box=(0, 349, 0, 349),
    reach_radius=120.0,
    camera_beta=2.0,
    circles=(),
    evader_avoids_land=True,
    local_eta=1.0,
    obs_scale=(float(WIDTH), float(HEIGHT)),
    land_rays=8,
    land_ray_cap=1000.0,
    heuristic=HeuristicConfig(arrival_radius=20.0, redraw_box=400, spiral_unit=88.0, spiral_speed_cap=60.0,
                              chase_speed=44.0, meet_speed=16.0, chase_margin=60.0, meet_margin=400.0,
                              land_margin=40.0, inverted_spiral_condition=False),
    reward=RewardConfig(land_penalty=1.0, obstacle_penalty=0.0, waypoint_threshold=30.0, waypoint_reward=20.0,
                        distance_scale=5.0, distance_norm=float(WIDTH)),
)

# The earlier release's start (4000, 100), behind a flag: x in [3800, 4199], y in [0, 349].
ALT_SPAWN_BOX = (3800, 4199, 0, 349)

# [O] Table II's generalisation test for Narco: a new sensor layout drawn by the same rules of §3.2 (40 unknown
# sensors, 20 on water within 1,500 cells of the coast and 20 uniform over water, pairwise >= 200 apart) with the
# next camera_seed. Count, kind and placement rules stay those the models were trained under, so the test asks the
# paper's question (do the planner and the low level carry over to sensors at unseen positions once only the costmap
# is rebuilt?) and not a different one (more sensors, or a new density near the coast). Prisoner's new layout is made
# the same way (a seeded draw). Everything else, map and observation included, is the original's, so the Narco
# planner and SAC low level are reused unchanged (``models_from``).
NARCO_INTERDICTION_NEW_SENSORS = NARCO_INTERDICTION.with_options(
    name="narco_interdiction_new_sensors",
    models_from="narco_interdiction",
    seeded_cameras=replace(NARCO_INTERDICTION.seeded_cameras or SeededCameras(), seed=2),
)

# The rendezvous option (§2, §3.4) on: a hideout counts only after one of the four earlier points was visited. The
# observation is unchanged (35 values), so the Narco models still fit; the evader is not told whether it has visited.
NARCO_INTERDICTION_RENDEZVOUS = NARCO_INTERDICTION.with_options(
    name="narco_interdiction_rendezvous",
    models_from="narco_interdiction",
    rendezvous=RENDEZVOUS,
    rendezvous_radius=120.0,
)
