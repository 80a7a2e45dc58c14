"""What each served domain loads, and what ``GET /v1/models`` says of it.

Per domain: the diffusion planner, the low-level policy of each view (``served_policy``), and the default
costmap: the shipped hazard (``models.hazard``) with its calibration, else the paper's learned costmap, else the
obstacle-only stand-in; beside a hazard default, the paper's costmap is served too (``<domain>-paper``). A shipped
file that does not load does not keep the service down: it is reported in ``problems`` (``/readyz`` says
degraded) and a labelled stand-in is served. The checks every resource module makes of a domain's points also
live here, beside the geometry they read.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

import models
from models.checkpoint import CheckpointError, checkpoint_dir
from models.costmap import RESOLUTION, costmap_path, load_costmap, obstacle_grid
from models.costmap_planner import blocked_pixels, plan_on_grid
from models.diffusion.planner import DiffusionPlanner
from models.hazard import TIME_PRICE, Hazard, hazard_path, load_hazard
from models.hazard_calibration import calibration_path
from models.planners import Measure
from models.training_support import TrainingSupport, load_support
from sim.domains import BUNDLE_WORLD, DomainConfig, WorldFileError, get_domain, load_world
from sim.policies.common import ObservationReader
from sim.world import World, get_world

from .byte_cache import ByteBoundedCache
from .errors import HttpError, invalid
from .schemas.common import ModelInfo
from .schemas.domain import (
    CameraInfo,
    Disc,
    DomainInfo,
    Extent,
    Hideouts,
    ObservationBlock,
    ObservationInfo,
    Obstacles,
    PursuerInfo,
    SpawnRegion,
)
from .served_policy import ServedPolicy, load_policy


def _kept(cache: ByteBoundedCache[np.ndarray], shape: tuple[int, int], resolution: float,
          make: Callable[[], np.ndarray]) -> np.ndarray:
    """The pixels of a grid of this shape and resolution from ``cache``, made and kept there when missing."""
    key = f"{shape}@{float(resolution)!r}"
    pixels = cache.get(key)
    if pixels is None:
        pixels = make()
        cache.put(key, pixels, pixels.nbytes)
    return pixels


# [O] Obstacle and blocked pixels kept per domain: 64 MiB each, some 60 grids of a million pixels, more than the
# costmaps a worker caches (DRP_COSTMAP_CACHE_MB) at the usual sizes.
PIXEL_CACHE_BYTES = 64 * 2**20


@dataclass(frozen=True)
class DefaultGrid:
    grid: np.ndarray
    resolution: float
    source: str
    manifest: dict | None  # the learned costmap's manifest; None for the obstacle-only stand-in
    problem: str | None = None  # why a shipped learned costmap is not served (a damaged file)


# A costmap's ``source`` says how its grid is read (``models.planners.Measure``): one that starts with this is a
# hazard (detected steps per step), any other a risk grid (the paper's Algorithm 3, or an upload in [0, 1]).
HAZARD_SOURCE = "hazard: "


def paper_grid(cfg: DomainConfig, world: World) -> DefaultGrid:
    """The paper's costmap (``models.costmap``, Algorithm 3) if one is shipped, else the obstacle-only map (0
    everywhere, 1 on the obstacle pixels). A shipped file that does not load is not a quiet downgrade: it is
    logged and reported (``problem``), and the stand-in is labelled as one."""
    path = costmap_path(cfg.name)
    try:
        grid, resolution, manifest = load_costmap(cfg.name)
    except CheckpointError as exc:
        problem = None
        if path.exists() or path.with_suffix(".json").exists():
            problem = f"learned costmap {path.name} not served: {exc}"
            logging.getLogger("service").error("%s; serving the obstacle-only stand-in", problem)
        return DefaultGrid(obstacle_grid(cfg, world), RESOLUTION,
                           "obstacle-only default (no learned costmap shipped)" if problem is None else
                           "obstacle-only stand-in (the shipped learned costmap is damaged)", None, problem)
    return DefaultGrid(grid, resolution,
                       f"learned from rollouts ({manifest['weights']}, sha256 {manifest['sha256'][:12]})", manifest)


def hazard_grid(cfg: DomainConfig) -> tuple[DefaultGrid | None, Hazard | None]:
    """The shipped hazard costmap (``models.hazard``) as a default grid, and the hazard itself; (None, None) when
    none is shipped, and a reported problem when the file is damaged."""
    path = hazard_path(cfg.name)
    try:
        hazard, manifest = load_hazard(cfg.name)
    except CheckpointError as exc:
        if not (path.exists() or path.with_suffix(".json").exists()):
            return None, None
        problem = f"hazard costmap {path.name} not served: {exc}"
        logging.getLogger("service").error("%s; the paper's costmap is the default", problem)
        return DefaultGrid(np.zeros((1, 1)), RESOLUTION, "", None, problem), None
    return DefaultGrid(hazard.rate, hazard.resolution, f"{HAZARD_SOURCE}detected steps per step, from "
                       f"{manifest['metrics']['episodes']} rollouts ({manifest['weights']}, sha256 "
                       f"{manifest['sha256'][:12]})", manifest), hazard


# [O] Served only where the calibration holds on its held-out paths: R² at least 0.6 and the slope of observed on
# predicted within [0.8, 1.25] (the goal of the risk issue), on the hazard build it was measured on.
MIN_CALIBRATION_R2 = 0.6
CALIBRATION_SLOPE = (0.8, 1.25)


@dataclass(frozen=True)
class Calibration:
    """How far to trust the hazard's expected detections: its held-out R² and slope, and the band of observed /
    predicted (5 % to 95 %) quoted around every served figure."""

    r2: float
    slope: float
    low: float
    high: float
    holds: bool


def load_calibration(cfg: DomainConfig, hazard: DefaultGrid | None) -> Calibration | None:
    """The hazard's calibration (``models.hazard_calibration``), if one was measured on this build of it."""
    path = calibration_path(cfg.name)
    if hazard is None or hazard.manifest is None or not path.exists():
        return None
    try:
        cal = json.loads(path.read_text())
        if cal.get("hazard_sha256") != hazard.manifest["sha256"]:
            return None  # measured on another build of the hazard
        fit = cal["hazard"]["all"]
        r2, slope = float(fit["r2"]), float(fit["slope"])
        holds = r2 >= MIN_CALIBRATION_R2 and CALIBRATION_SLOPE[0] <= slope <= CALIBRATION_SLOPE[1]
        band = cal["hazard"]["interval"]
        return Calibration(r2, slope, float(band["low"]), float(band["high"]), holds)
    except (ValueError, KeyError, TypeError):
        logging.getLogger("service").error("hazard calibration %s unreadable; not served", path)
        return None


@dataclass
class ServedDomain:
    config: DomainConfig
    world: World
    planner: DiffusionPlanner
    reader: ObservationReader  # decodes the observations its episodes send
    default_costmap: DefaultGrid  # what ``costmaps.Costmaps.install_default`` puts in the store at start
    paper_costmap: DefaultGrid | None = None  # beside a hazard default: the paper's costmap, ``<domain>-paper``
    hazard_costmap: DefaultGrid | None = None  # the hazard as loaded (a damaged one: its problem, no manifest)
    policies: dict[str, ServedPolicy] = field(default_factory=dict)
    planner_manifest: dict = field(default_factory=dict)  # read when the planner was loaded, as it was then
    # obstacle pixels by (grid shape, resolution), least recently used out: uploads choose the resolution, and a
    # plain dict grew by a grid's pixels with each new one (a probe: +1 MB per upload at a new resolution)
    _obstacles: ByteBoundedCache[np.ndarray] = field(
        default_factory=lambda: ByteBoundedCache[np.ndarray](PIXEL_CACHE_BYTES), repr=False)
    calibration: Calibration | None = None  # of the hazard default's expected detections
    hazard: Hazard | None = None  # the shipped hazard (its pace reads every hazard grid of the domain)
    support: TrainingSupport | None = None  # the planner's training distribution; None: not recorded, all inside
    _blocked: ByteBoundedCache[np.ndarray] = field(  # the classical planner's blocked pixels, likewise
        default_factory=lambda: ByteBoundedCache[np.ndarray](PIXEL_CACHE_BYTES), repr=False)

    def measure(self, source: str) -> Measure:
        """How a costmap of ``source`` is read: a hazard at the shipped hazard's pace (or the evader's top speed
        where none is shipped), else a risk grid."""
        if source.startswith(HAZARD_SOURCE):
            pace = self.hazard.steps_per_cell if self.hazard is not None else 1.0 / self.config.evader_speed
            return Measure.hazard(pace, TIME_PRICE)
        return Measure.risk()

    def expected(self, source: str, zones: list, detections: float) -> tuple[float, tuple[float, float]] | None:
        """A path's expected detections on a costmap of ``source`` with live ``zones``, and the interval quoted with
        it: only on the shipped hazard whose calibration holds, without zones (their rates are the user's word)."""
        cal = self.calibration
        if cal is None or not cal.holds or zones or source != self.default_costmap.source:
            return None
        return detections, (detections * cal.low, detections * cal.high)

    def obstacle_pixels(self, shape: tuple[int, int], resolution: float) -> np.ndarray:
        """The obstacle pixels of a costmap grid of this shape and resolution (bool, row 0 at the north edge)."""
        def make() -> np.ndarray:
            grid = obstacle_grid(self.config, self.world, resolution) > 0
            if grid.shape != shape:  # an uploaded grid of another size: the nearest pixel of the domain's own
                grid = cv2.resize(grid.astype(np.uint8), (shape[1], shape[0]),
                                  interpolation=cv2.INTER_NEAREST).astype(bool)
            return grid

        return _kept(self._obstacles, shape, resolution, make)

    def route_blocked(self, shape: tuple[int, int], resolution: float) -> np.ndarray:
        """The pixels the classical planner's routes may not enter on a grid of this shape (zones aside)."""
        return _kept(self._blocked, shape, resolution,
                     lambda: blocked_pixels(self.planner.geometry, shape, resolution))

    def parse_point(self, p: tuple[float, float], field_name: str) -> np.ndarray:
        """A point a request names (a start, a hideout, a waypoint): finite, on the map, clear of obstacles."""
        cfg = self.config
        x, y = float(p[0]), float(p[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise invalid("not_finite", f"{field_name} must be finite numbers", field_name)
        if not (0 <= x <= cfg.width - 1 and 0 <= y <= cfg.height - 1):
            raise invalid("off_map", f"{field_name} ({x:g}, {y:g}) lies outside the {cfg.width} x {cfg.height} map "
                          f"(cells 0..{cfg.width - 1}, 0..{cfg.height - 1})", field_name)
        obstacles = self.planner.geometry.obstacles  # the paths' own rule (models.path_validity)
        margin, kind, which = obstacles.point_margin((x, y))
        if margin <= 0:
            keep = obstacles.keep_out(kind, which)
            raise invalid("in_obstacle", f"{field_name} ({x:g}, {y:g}) lies within {keep:g} cells of "
                          f"{obstacles.label(kind, which)} (every path keeps more than {keep:g} cells from it)",
                          field_name)
        return np.array([x, y])


class ServedModels:
    """The served domains: the built-in worlds named in ``DRP_DOMAINS`` and every fitted bundle under
    ``DRP_BUNDLES_DIR``. A bundle that does not load is reported in ``problems``, not fatal; a built-in one is."""

    def __init__(self, domain_names: tuple[str, ...], bundles_dir: Path | None = None,
                 planner_precision: str = "fp32") -> None:
        self.planner_precision = planner_precision
        self.domains: dict[str, ServedDomain] = {}
        self.problems: list[str] = []  # shipped models that are not served (damaged files): /readyz says degraded
        self._reload_lock = threading.Lock()
        for name in domain_names:
            self.domains[name] = self._load(get_domain(name))
        for folder in sorted(bundles_dir.iterdir()) if bundles_dir is not None and bundles_dir.is_dir() else []:
            if not (folder / BUNDLE_WORLD).is_file():
                continue
            try:
                cfg = load_world(folder)
                self.domains[cfg.name] = self._load(cfg)
            except (WorldFileError, CheckpointError, OSError) as exc:
                self.problems.append(f"bundle {folder} not served: {exc}")
                logging.getLogger("service").error("bundle %s not served: %s", folder, exc)

    def _load(self, cfg: DomainConfig) -> ServedDomain:
        """Everything one domain serves, loaded fresh (the planner, each view's policy, the default costmap)."""
        world = get_world(cfg)
        planner = models.load_planner(cfg.name, precision=self.planner_precision)
        policies: dict[str, ServedPolicy] = {}
        for view in ("global", "local"):
            policies[view], problem = load_policy(cfg, view)
            if problem is not None:
                self.problems.append(problem)
        paper = paper_grid(cfg, world)
        hazard_default, hazard = hazard_grid(cfg)
        for grid in (paper, hazard_default):
            if grid is not None and grid.problem is not None:
                self.problems.append(grid.problem)
        default, beside = (hazard_default, paper) if hazard is not None and hazard_default is not None else (
            paper, None)
        owner = cfg.model_domain
        manifest = json.loads((checkpoint_dir(owner) / f"{owner}_diffusion.json").read_text())
        dom = ServedDomain(cfg, world, planner, ObservationReader.for_domain(cfg), default, beside, hazard_default,
                           policies, manifest, calibration=load_calibration(cfg, hazard_default), hazard=hazard,
                           support=load_support(cfg.name))
        dom.planner.sample(np.array([cfg.width / 2, 5.0]), np.array([[cfg.width / 2, 50.0]]), 2, seed=0)  # warm
        plan_on_grid(np.zeros((3, 3)), np.zeros((3, 3), bool), 1.0, np.array([0.5, 0.5]), np.array([[2.5, 2.5]]),
                     planner.num_waypoints)  # the classical planner's kernels compiled (or read from numba's cache)
        return dom

    def reload(self, name: str) -> ServedDomain:
        """Load a domain's world and models again (a refitted bundle) and serve them from now on. Work already
        holding the old ``ServedDomain`` (batched plans and steps capture it when submitted) finishes on it."""
        old = self.domain(name)
        return self._serve(name, lambda: load_world(old.config.bundle_dir) if old.config.bundle_dir else old.config)

    def serve_bundle(self, folder: Path) -> ServedDomain:
        """Serve the bundle in ``folder``: a world not served yet is added, a served one's models replaced (as
        ``reload``, from another folder: a fitted bundle published through the store, ``service.bundle_sync``)."""
        with self._reload_lock:
            name = load_world(folder).name
        if name not in self.domains:
            with self._reload_lock:
                try:
                    dom = self._load(load_world(folder))
                except (WorldFileError, CheckpointError, OSError) as exc:
                    raise HttpError(422, "bundle_invalid", f"{name!r} is not served: {exc}", None) from None
                self.domains[name] = dom
            return dom
        return self._serve(name, lambda: load_world(folder))

    def _serve(self, name: str, read: Callable[[], DomainConfig]) -> ServedDomain:
        old = self.domain(name)
        with self._reload_lock:  # two reloads of one bundle at once would load it twice
            try:
                cfg = read()
                if (cfg.width, cfg.height) != (old.config.width, old.config.height):
                    raise HttpError(409, "extent_changed", f"the refitted {name!r} has a new extent ({cfg.width} x "
                                    f"{cfg.height}, was {old.config.width} x {old.config.height}); its stored "
                                    "costmaps no longer fit: restart the service to serve it", None)
                new = self._load(cfg)
            except (WorldFileError, CheckpointError, OSError) as exc:
                raise HttpError(422, "bundle_invalid", f"{name!r} was not reloaded, the old models are still "
                                f"served: {exc}", None) from None
            self.domains[name] = new
        return new

    def domain(self, name: str, field_name: str = "domain") -> ServedDomain:
        dom = self.domains.get(name)
        if dom is None:
            raise invalid("unknown_domain", f"domain {name!r} is not served; served: {sorted(self.domains)}",
                          field_name)
        return dom

    def catalog(self) -> list[ModelInfo]:
        """Every served model with its manifest's summary; stand-ins are listed too, labelled untrained."""
        return [m for name, dom in list(self.domains.items()) for m in self.models_of(name, dom)]

    def describe(self, name: str) -> DomainInfo:
        """A served world as ``GET /v1/domains/{name}`` tells it."""
        dom = self.domain(name, "name")
        cfg, world = dom.config, dom.world
        o = cfg.obstacles
        blocked = int(world.land.sum()) if world.land is not None else int(world.blocked.sum())
        return DomainInfo(
            name=cfg.name, description=cfg.description, source=cfg.bundle_dir or "built-in",
            extent=Extent(width=cfg.width, height=cfg.height), cell_size_m=cfg.cell_size_m, step_s=cfg.step_s,
            horizon=cfg.horizon,
            evader_speed=cfg.evader_speed, num_waypoints=cfg.num_waypoints,
            obstacles=Obstacles(circles=[Disc(center=(x, y), radius=r) for x, y, r in o.circles],
                                polygons=[list(poly) for poly in o.polygons], mask=bool(o.mask),
                                deflecting_circles=[Disc(center=c.center, radius=c.deflect_inner)
                                                    for c in cfg.circles], obstacle_cells=blocked),
            cameras=[CameraInfo(position=(c.x, c.y), known=c.known) for c in world.cameras],
            hideouts=Hideouts(known=list(cfg.hideouts_known), unknown=list(cfg.hideouts_unknown),
                              known_drawn=cfg.n_known_drawn, unknown_drawn=cfg.n_unknown_drawn,
                              reach_radius=cfg.reach_radius),
            spawn=SpawnRegion(rect=(cfg.spawn_box[0], cfg.spawn_box[2], cfg.spawn_box[1], cfg.spawn_box[3]),
                              box=cfg.spawn_box, polygon=list(cfg.spawn_polygon) or None),
            pursuers=[PursuerInfo(name=p.name, speed=p.max_speed, beta=p.beta, crosses_obstacles=not p.avoids_land)
                      for p in cfg.pursuers],
            observation=ObservationInfo(blocks=[ObservationBlock(name=b, size=n) for b, n in dom.reader.layout.blocks],
                                        size=dom.reader.size, size_with_waypoint=dom.reader.size_with_waypoint,
                                        scale=(float(dom.reader.scale[0]), float(dom.reader.scale[1]))),
            models_from=cfg.models_from, models=self.models_of(name, dom))

    @staticmethod
    def models_of(name: str, dom: ServedDomain) -> list[ModelInfo]:
        out = []
        manifest = dom.planner_manifest
        out.append(ModelInfo(name=f"{name}_diffusion", domain=name, kind="diffusion",
                             version=manifest["sha256"][:12], sha256=manifest["sha256"],
                             parameters=manifest["parameters"], trained=True,
                             summary={"metrics": manifest.get("metrics"), "command": manifest.get("command"),
                                      "training_seconds": manifest.get("training_seconds"),
                                      "inference_steps": manifest.get("inference_steps"),
                                      "precision": dom.planner.precision,
                                      "data": {k: manifest.get("data", {}).get(k) for k in ("file", "train",
                                                                                            "val")}}))
        for view, policy in dom.policies.items():
            pm: dict = getattr(policy, "manifest", {})
            actor = getattr(policy, "actor", None)  # the served network only, not the critics kept for resuming
            out.append(ModelInfo(name=f"{name}_policy_{view}", domain=name, kind="policy",
                                 version=pm.get("sha256", "scripted")[:12], sha256=pm.get("sha256", ""),
                                 parameters=sum(p.numel() for p in actor.parameters()) if actor else 0,
                                 trained=policy.trained,
                                 summary={"policy": policy.name, "metrics": pm.get("metrics"),
                                          "command": pm.get("command"),
                                          "training_seconds": pm.get("training_seconds")}))
        cal = dom.calibration
        paper = dom.paper_costmap or (dom.default_costmap if dom.hazard is None else None)
        for kind, grid in (("hazard", dom.hazard_costmap), ("costmap", paper)):
            if grid is None:
                continue
            cm = grid.manifest
            if cm is None:  # nothing learned (the obstacle-only grid, or a damaged file), and labelled so
                what = grid.problem or "obstacle-only stand-in (no learned costmap is served)"
                out.append(ModelInfo(name=f"{name}_{kind}", domain=name, kind=kind, version="stand-in", sha256="",
                                     parameters=0, trained=False, summary={kind: what}))
                continue
            summary = {"metrics": cm.get("metrics"), "command": cm.get("command"), "source": grid.source}
            if kind == "hazard":
                summary["calibration"] = None if cal is None else {
                    "r2": cal.r2, "slope": cal.slope, "interval": [cal.low, cal.high], "served": cal.holds}
            out.append(ModelInfo(name=f"{name}_{kind}", domain=name, kind=kind, version=cm["sha256"][:12],
                                 sha256=cm["sha256"], parameters=int(cm["parameters"]), trained=True,
                                 summary=summary))
        return out
