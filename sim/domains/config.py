"""Domain configuration objects.

A domain is pure data: the engine reads these fields and never branches on a domain's name.
Every value the domain specs (prisoner_escape.md, narco_interdiction.md) mark [F] is faithful to the reference
benchmark; [O] values are the project's choices and are configurable here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

Point = tuple[float, float]


@dataclass(frozen=True)
class PursuerType:
    """One mobile pursuer unit (helicopter, search party, plane, boat)."""

    name: str
    max_speed: float
    beta: float
    # The evader's own detection of this unit (local view):
    # d <= gain * (evader_beta * c_v(evader) * evader_speed + eta).
    evader_beta: float
    evader_speed: float
    avoids_land: bool = True
    destinations: Literal["free", "anywhere"] = "free"
    spawn: Literal["free", "anywhere"] = "anywhere"
    # Battery: operates while (t mod (battery + recharge)) < battery; None means always operating.
    battery: int | None = None
    recharge: int = 0
    # The Narco reference's aircraft lands to recharge but keeps looking (smuggler_env.py:852-858 asks every
    # helicopter, operating or not); False: a recharging unit neither moves nor detects (Prisoner's reading).
    detects_while_recharging: bool = False
    can_capture: bool = False


@dataclass(frozen=True)
class CircleObstacle:
    """A circular obstacle with the reference's radii (the Prisoner mountain).

    ``deflect_inner``/``deflect_outer`` drive the motion rule, ``redraw`` the pursuers' target re-draw,
    ``spiral`` the spiral test, ``penalty`` the 'rl' reward term.
    """

    center: Point
    deflect_inner: float = 140.0
    deflect_outer: float = 160.0
    redraw: float = 161.0
    spiral: float = 170.0
    penalty: float = 150.0


@dataclass(frozen=True)
class HeuristicConfig:
    """Pursuit heuristic constants (prisoner_escape.md §11); Narco scales distances and speeds by 2."""

    arrival_radius: float = 10.0
    redraw_box: int = 200
    spiral_unit: float = 44.0
    spiral_corners: int = 14
    spiral_speed_cap: float = 30.0
    chase_speed: float = 22.0
    meet_speed: float = 8.0
    chase_margin: float = 30.0
    meet_margin: float = 200.0
    land_margin: float = 40.0
    # [Q] reference quirks, reproduced by default.
    inverted_spiral_condition: bool = True
    x_only_ahead_test: bool = True


@dataclass(frozen=True)
class TerrainConfig:
    """How the visibility (and, for sea domains, land/wave) layers are made.

    kind: ``value_noise`` (Prisoner's synthesized map), ``sea`` (Narco's land + waves), ``uniform`` (all ``value``),
    ``fallback`` (1.0 except a centred square of ``value``, the reference's fallback map) or ``raster`` (a PNG or
    ``.npy`` image resampled to the extent; ``raster`` is its absolute path and ``raster_sha256`` pins its bytes).
    """

    kind: Literal["value_noise", "sea", "uniform", "fallback", "raster"] = "value_noise"
    map_seed: int = 0
    value: float = 1.0
    raster: str = ""
    raster_sha256: str = ""
    fallback_square: int = 728
    # value_noise: octave lattice spacings and amplitudes; then v = lo + (1 - lo) * u, v := dark below threshold.
    spacings: tuple[int, ...] = (1200, 600, 300)
    amplitudes: tuple[float, ...] = (1.0, 0.5, 0.25)
    low: float = 0.3
    dark_threshold: float = 0.45
    dark_value: float = 0.2
    # sea: coast polyline (land on the side of the map's top-right corner), noise, islands, hideout water discs.
    coast: tuple[Point, ...] = ()
    coast_amplitude: float = 80.0
    coast_correlation: float = 400.0
    islands: int = 3
    island_radius: tuple[float, float] = (80.0, 200.0)
    island_clearance: tuple[float, float, float] = (800.0, 600.0, 400.0)  # from start box, hideouts, coast
    hideout_water_radius: float = 150.0
    wave_range: tuple[float, float] = (0.5, 5.0)
    cv_from_waves: tuple[float, float] = (1.0, 0.8)  # c_v = a - b * (h - h_min) / (h_max - h_min)
    # > 0: c_v = h / wave_divisor instead (the Narco reference's rule: terrain.py:268-277 divides the wave height
    # by its detection_max of 15, so rough sea is seen more easily); ``land_cv`` is c_v on land cells (the reference
    # returns 0 there: a detector over land sees nothing).
    wave_divisor: float = 0.0
    land_cv: float = 1.0


@dataclass(frozen=True)
class ObstacleLayer:
    """Impassable obstacles drawn into the world's obstacle (land) raster: discs ``(x, y, radius)``, polygons, and
    an image mask (non-zero = obstacle; absolute path, its sha256 pinning the bytes). Unlike ``CircleObstacle``
    (the reference's mountain, which movers slide around), these block every mover that avoids obstacles."""

    circles: tuple[tuple[float, float, float], ...] = ()
    polygons: tuple[tuple[Point, ...], ...] = ()
    mask: str = ""
    mask_sha256: str = ""

    def __bool__(self) -> bool:
        return bool(self.circles or self.polygons or self.mask)


@dataclass(frozen=True)
class VisibilityRegion:
    """A region of its own visibility ``value``, painted over the base layer: one of an inclusive cell rectangle
    ``(x0, y0, x1, y1)``, a polygon, or a disc ``(x, y, radius)`` (cell centres inside, as obstacles are drawn)."""

    value: float
    rect: tuple[int, int, int, int] | None = None
    polygon: tuple[Point, ...] = ()
    disc: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class RewardConfig:
    """Reward constants for the 'rl' and 'piece' schemes (prisoner_escape.md §14)."""

    goal_bonus: float = 50.0
    detection_penalty: float = 1.0
    obstacle_penalty: float = 1.0
    land_penalty: float = 0.0
    timeout_penalty: float = 50.0
    # [Q] the 'rl' reward pays the goal bonus on every near step (latch and final), reproduced by default.
    bonus_on_every_near_step: bool = True
    waypoint_threshold: float = 10.0
    waypoint_reward: float = 13.0
    distance_scale: float = 2.5
    distance_norm: float = 2428.0


@dataclass(frozen=True)
class Camera:
    x: float
    y: float
    known: bool = False


@dataclass(frozen=True)
class SeededCameras:
    """[O] a seeded camera/sensor layout, generated once per world (all unknown to the evader).

    ``near_coast`` of them are drawn on free cells within ``coast_distance`` of land, the rest uniformly over
    free cells; all at least ``min_spacing`` apart and ``clearance`` from the obstacle centres and hideouts.
    """

    seed: int = 1
    count: int = 49
    near_coast: int = 0
    coast_distance: float = 1500.0
    min_spacing: float = 150.0
    clearance: float = 200.0


@dataclass(frozen=True)
class DomainConfig:
    """Everything the engine needs to run one domain."""

    name: str
    width: int
    height: int
    horizon: int
    terrain: TerrainConfig
    hideouts_known: tuple[Point, ...]
    hideouts_unknown: tuple[Point, ...]
    cameras: tuple[Camera, ...]
    pursuers: tuple[PursuerType, ...]
    evader_speed: float
    spawn_box: tuple[int, int, int, int]  # x0, x1, y0, y1 inclusive (the polygon's bounding box when one is given)
    n_known_drawn: int = 1
    n_unknown_drawn: int = 2
    reach_radius: float = 61.0
    hideout_latch: bool = True
    # [Q] reproduced by default: pursuers act on the previous step's detection; False = on this step's (taken
    # after the evader's move, before theirs).
    pursuer_latency: bool = True
    # [Q] reproduced by default: movers slide around each circle obstacle's radii; False = its raster mask is
    # impassable for every mover (the heading search used for land).
    circle_deflection: bool = True
    camera_beta: float = 0.5
    start_camera: bool = True
    seeded_cameras: SeededCameras | None = None  # added to ``cameras`` when the world is built
    circles: tuple[CircleObstacle, ...] = ()
    evader_avoids_land: bool = True
    capture_radius: float = 0.0  # 0 = capture off
    # Rendezvous (narco_interdiction.md §2, §3.4): with points given, a hideout counts (latch, success, the 'rl'
    # goal bonus) only once the evader has been within ``rendezvous_radius`` of one of them; () = off, the default.
    # The radius defaults to Narco's hideout reach radius: "visiting" a point then means what "reaching" a hideout
    # means, and at 4 steps of the smuggler's speed (30) no step can pass a point without landing inside its disc.
    rendezvous: tuple[Point, ...] = ()
    rendezvous_radius: float = 120.0
    # Detection: r0 = gain * beta * c_v * s + offset (reference: 3 * (4 beta c_v s + 1)).
    detection_gain: float = 12.0
    detection_offset: float = 3.0
    # The reference's probabilistic rule (Narco: abstract_object.py:567-601): certain within b = r0 / 3, a
    # probability 1 - (d - b) / (2 b) falling linearly to 0 at r0 = 3 b, drawn from the episode's own stream.
    # False: detected iff d <= r0 (Prisoner §10, where the reference's fall-off is disabled).
    detection_falloff: bool = False
    cv_at_detector: bool = True
    local_eta: float = 0.5
    obs_scale: tuple[float, float] = (2428.0, 2428.0)
    land_rays: int = 0
    land_ray_cap: float = 1000.0
    num_waypoints: int = 10
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    version: str = "1"
    # A polygon spawn region (the evader starts on a free cell inside it, drawn uniformly); () = the whole box.
    spawn_polygon: tuple[Point, ...] = ()
    obstacles: ObstacleLayer = field(default_factory=ObstacleLayer)
    cell_size_m: float = 21.0  # metres per cell: the paper's maps are 2428 cells ≈ 51 km
    description: str = ""
    # The folder the world was loaded from when it is a fitted bundle (its checkpoints live there); "" = built in.
    bundle_dir: str = ""
    # The domain whose shipped diffusion planner and low-level policies this variant reuses unchanged (same map,
    # obstacles, pursuers and observation layout; only the cameras/sensors differ), or None for the domain's own.
    # Learned costmaps stay per variant (``<name>_costmap``): they are what a new sensor layout changes.
    models_from: str | None = None
    step_s: float = 60.0  # seconds of game time per step (the paper's one minute); converts km/h and minutes
    visibility_regions: tuple[VisibilityRegion, ...] = ()  # painted in order over the visibility layer
    units: Literal["cells", "m"] = "cells"  # the unit its world file was written in: messages to its author use it

    def where(self, x: float, y: float) -> str:
        """A position as its author wrote it: "(240, 350)" in cells, "(2400 m, 3500 m)" in metres."""
        if self.units == "m":
            return f"({x * self.cell_size_m:g} m, {y * self.cell_size_m:g} m)"
        return f"({x:g}, {y:g})"

    def length(self, cells: float) -> str:
        """A length in cells, with metres beside it."""
        return f"{cells:g} cells ({cells * self.cell_size_m:g} m)"

    def with_options(self, **changes: object) -> DomainConfig:
        """A copy with some top-level fields changed (e.g. ``hideout_latch=False``)."""
        return replace(self, **changes)  # type: ignore[arg-type]

    @property
    def model_domain(self) -> str:
        """The name under which this domain's planner and policy checkpoints are shipped."""
        return self.models_from or self.name

    @property
    def num_pursuers(self) -> int:
        return len(self.pursuers)

    @property
    def cameras_known(self) -> tuple[Camera, ...]:
        return tuple(c for c in self.cameras if c.known)

    @property
    def obs_size(self) -> int:
        """Global-view observation size without the waypoint entries."""
        return (
            1
            + 2 * len(self.cameras_known)
            + 3 * (self.n_known_drawn + self.n_unknown_drawn)
            + 2 * len(self.circles)
            + 2
            + 2
            + 4 * self.num_pursuers
            + 1
            + self.land_rays
        )
