"""What the routes call: planning with costmap selection, costmaps and zones, served episodes, policy acting.

One ``Services`` object per app holds the loaded models, the store and the micro-batchers; the routers only
translate HTTP to these methods.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import gc
import logging
import math
import re
import secrets
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any, Generic, TypeVar

import numpy as np
import torch

import models
from models.costmap import path_costs, rank
from models.diffusion.planner import DiffusionPlanner, PlanSamples
from models.sac import policy_noise
from sim.domains import DomainConfig, get_domain
from sim.envs import vector_to_polar
from sim.world import World, get_world

from .batching import MicroBatcher
from .config import Settings
from .costmaps import Costmap, _aware, active_zones, blocked_by, default_grid, effective_grid
from .errors import ApiError, invalid, not_found
from .metrics import Metrics
from .policy import ObservationCodec, Policy, load_policy
from .schemas.costmap import CostmapInfo, Zone, ZoneIn
from .schemas.episode import Action, Episode, StepResponse
from .schemas.plan import Candidate, PlanRequest, PlanResponse, Timings
from .store import CostmapSummary, Purged, Store, VersionConflictError
from .validation import check_zone


@dataclass
class PlanJob:
    start: np.ndarray
    hideouts: np.ndarray
    num_samples: int
    seed: int | None
    domain: str
    grid: np.ndarray  # the costmap with its live zones; jobs that share the same array are scored together
    resolution: float
    hard: list[Zone]  # impassable zones
    record: dict[str, Any]  # what the store keeps of the plan besides its best path
    all_candidates: bool


@dataclass
class PlanResult:
    samples: PlanSamples
    candidates: list[Candidate]  # ranked; just the best unless all were asked for
    plan_id: str | None  # None: no valid path, nothing stored
    sample_ms: float
    score_ms: float
    batch_size: int


@dataclass
class EpisodeAdvance:
    """A served episode's next state, committed together with its micro-batch."""

    episode_id: str
    read_at: int  # its step count when it was read: the write applies only if nobody stepped it since
    body: dict[str, Any]


@dataclass
class StepJob:
    domain: str
    view: str
    obs: np.ndarray  # (n, obs size) with the waypoint entries
    noise: np.ndarray | None = None  # (n, 2) the actor's Gaussian draws; None: zeros, the deterministic action
    episode: EpisodeAdvance | None = None


NOISE_BLOCK = 256


@functools.lru_cache(maxsize=4096)  # 8 MB at most
def episode_noise(seed: int, block: int) -> np.ndarray:
    """The draws of steps [block, block + 1) x NOISE_BLOCK of the episode with this seed. One hash call of 256
    rows costs what one of a single row does (about 50 us of numpy call overhead); the rows are the same bits
    as ``policy_noise`` gives for each (seed, step) alone."""
    steps = np.arange(block * NOISE_BLOCK, (block + 1) * NOISE_BLOCK, dtype=np.uint64)
    return policy_noise(np.full(NOISE_BLOCK, seed, np.uint64), steps)


@dataclass
class StepOutcome:
    vectors: np.ndarray  # (n, 2) the policy's output, norm <= 1
    polar: np.ndarray  # (n, 2) speed, heading
    committed: bool = True  # False: the episode's write lost to a concurrent step (or the episode was ended)


@dataclass
class Domain:
    config: DomainConfig
    world: World
    planner: DiffusionPlanner
    codec: ObservationCodec
    policies: dict[str, Policy] = field(default_factory=dict)
    costmap_manifest: dict | None = None  # the served learned costmap's; None: the obstacle-only stand-in


class Services:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        torch.set_num_threads(settings.torch_threads)
        self.metrics = Metrics()
        self.store = Store(settings.db_path)
        self.domains: dict[str, Domain] = {}
        self.problems: list[str] = []  # shipped models that are not served (damaged files): /readyz says degraded
        # The store is the truth; other worker processes may write it too. Costmaps are cached by version (one
        # cheap version read per use), least recently used first out past DRP_COSTMAP_CACHE_MB; episodes are read
        # from the store on every step.
        self._costmaps = ByteBoundedCache[Costmap](settings.costmap_cache_mb * 2**20)
        self._grids = ByteBoundedCache[tuple[int, tuple[str, ...], np.ndarray, list[Zone]]](
            settings.costmap_cache_mb * 2**20)
        for name in settings.domains:
            cfg = get_domain(name)
            codec = ObservationCodec.for_domain(cfg)
            dom = Domain(cfg, get_world(cfg), models.load_planner(name), codec)
            for view in ("global", "local"):
                dom.policies[view], problem = load_policy(cfg, view, codec)
                if problem is not None:
                    self.problems.append(problem)
            self.domains[name] = dom
            self._install_default_costmap(dom)
            dom.planner.sample(np.array([cfg.width / 2, 5.0]), np.array([[cfg.width / 2, 50.0]]), 2, seed=0)  # warm
        s = settings
        self.plan_batcher: MicroBatcher[PlanJob, PlanResult] = MicroBatcher(
            "plan", self._sample_batch, s.plan_batch_size, s.plan_batch_wait_ms, s.batching, self.metrics.batch,
            gather_ms=s.plan_batch_gather_ms)
        self.step_batcher: MicroBatcher[StepJob, StepOutcome] = MicroBatcher(
            "step", self._act_batch, s.step_batch_size, s.step_batch_wait_ms, s.batching, self.metrics.batch,
            inline=s.step_batch_inline)

    def _install_default_costmap(self, dom: Domain) -> None:
        """The domain's default costmap: the shipped learned one if present, else obstacle-only. The store records
        which default it installed; a restart replaces the grid (a new version, operators' zones kept) only when
        the shipped default changed since, so an operator's upload survives restarts."""
        default = default_grid(dom.config, dom.world)
        grid, resolution, source = default.grid, default.resolution, default.source
        dom.costmap_manifest = default.manifest
        if default.problem is not None:
            self.problems.append(default.problem)
        cid = default_costmap_id(dom.config.name)
        key = f"installed_default:{cid}"
        installed = self.store.get_meta(key)
        stored = self.store.get_costmap(cid)
        if installed is None and stored is not None:
            # a store from before this record: what it holds is the installed default unless an operator uploaded
            installed = source if stored.source == "uploaded" else stored.source
        if stored is None:
            self.store.put_costmap(Costmap(cid, dom.config.name, grid, resolution, source=source), create_only=True)
        elif installed != source:
            self.store.update_costmap(cid, lambda cur: Costmap(cid, dom.config.name, grid, resolution, source=source,
                                                               zones=cur.zones if cur else []))
        if installed != source or self.store.get_meta(key) is None:
            self.store.set_meta(key, source)

    async def start(self) -> None:
        await self.plan_batcher.start()
        await self.step_batcher.start()
        self._sweeper = asyncio.get_running_loop().create_task(self._sweep())
        # The loaded models leave ~300,000 long-lived objects; a full collection walks them all (about 100 ms, a
        # stall every few seconds under load). Frozen, they are skipped: the collector sees only what requests make.
        gc.collect()
        gc.freeze()

    async def stop(self) -> None:
        self._sweeper.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._sweeper
        await self.plan_batcher.stop()
        await self.step_batcher.stop()
        self.store.close()
        gc.unfreeze()  # an app dropped inside a longer-lived process (tests) must stay collectable

    # ------------------------------------------------------------------ validation helpers
    def domain(self, name: str, field_name: str = "domain") -> Domain:
        dom = self.domains.get(name)
        if dom is None:
            raise invalid("unknown_domain", f"domain {name!r} is not served; served: {sorted(self.domains)}",
                          field_name)
        return dom

    def check_point(self, dom: Domain, p: tuple[float, float], field_name: str) -> np.ndarray:
        cfg = dom.config
        x, y = float(p[0]), float(p[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise invalid("not_finite", f"{field_name} must be finite numbers", field_name)
        if not (0 <= x <= cfg.width - 1 and 0 <= y <= cfg.height - 1):
            raise invalid("off_map", f"{field_name} ({x:g}, {y:g}) lies outside the {cfg.width} x {cfg.height} map "
                          f"(cells 0..{cfg.width - 1}, 0..{cfg.height - 1})", field_name)
        g = dom.planner.geometry
        for cx, cy in g.circles:
            if math.hypot(x - cx, y - cy) <= g.obstacle_clearance:
                raise invalid("in_obstacle", f"{field_name} ({x:g}, {y:g}) lies within {g.obstacle_clearance:g} "
                              f"cells of the obstacle at ({cx:g}, {cy:g})", field_name)
        if dom.world.land is not None and dom.world.land[int(round(x)), int(round(y))]:
            raise invalid("in_obstacle", f"{field_name} ({x:g}, {y:g}) is on land", field_name)
        return np.array([x, y])

    # ------------------------------------------------------------------ planning
    def _sample_batch(self, jobs: list[PlanJob]) -> list[PlanResult]:
        """The whole plan for a micro-batch: one diffusion pass per domain, one scoring pass per costmap, one
        transaction for every plan that found a valid path. Results in the jobs' order; each is what the job
        would get alone (seeded noise per request, row-wise scoring)."""
        t0 = time.perf_counter()
        samples: list[PlanSamples] = [None] * len(jobs)  # type: ignore[list-item]  # every slot is filled below
        for name, idx in _groups(j.domain for j in jobs).items():
            results = self.domains[name].planner.sample_many(
                [(jobs[k].start, jobs[k].hideouts, jobs[k].num_samples, jobs[k].seed) for k in idx])
            for k, smp in zip(idx, results, strict=True):
                samples[k] = smp
        t1 = time.perf_counter()
        scores: list[tuple[np.ndarray, np.ndarray]] = [(np.empty(0), np.empty(0))] * len(jobs)
        for idx in _groups(id(j.grid) for j in jobs).values():
            cost, length = path_costs(np.concatenate([samples[k].paths for k in idx]), jobs[idx[0]].grid,
                                      jobs[idx[0]].resolution)
            sizes = [len(samples[k].paths) for k in idx]
            for k, c, n in zip(idx, _split(cost, sizes), _split(length, sizes), strict=True):
                scores[k] = c, n
        ranked, records = [], []
        for job, smp, (cost, length) in zip(jobs, samples, scores, strict=True):
            ok = smp.valid & ~blocked_by(smp.paths, job.grid.shape, job.resolution, job.hard)
            order = rank(cost, length, ok)  # lowest cost wins (method.md §6), equal costs go to the shorter path
            cands = [Candidate(waypoints=[(float(x), float(y)) for x, y in smp.paths[k]],
                               hideout_index=int(smp.hideout_index[k]), cost=float(cost[k]) if ok[k] else None,
                               length=float(length[k]), valid=bool(ok[k]))
                     for k in (order if job.all_candidates else order[:1])]
            plan_id = uuid.uuid4().hex if ok.any() else None
            ranked.append((cands, plan_id))
            if plan_id is not None:
                records.append((plan_id, job.domain, {**job.record, "best": cands[0].model_dump(mode="json")}))
        self.store.put_plans(records)  # committed before any answer leaves
        score_ms = (time.perf_counter() - t1) * 1e3
        return [PlanResult(smp, cands, pid, (t1 - t0) * 1e3, score_ms, len(jobs))
                for smp, (cands, pid) in zip(samples, ranked, strict=True)]

    async def plan(self, req: PlanRequest) -> PlanResponse:
        t0 = time.perf_counter()
        dom = self.domain(req.domain)
        s = self.settings
        n = req.num_samples if req.num_samples is not None else s.default_samples
        if n > s.max_samples:
            raise invalid("too_many_samples", f"num_samples {n} exceeds the limit {s.max_samples}", "num_samples")
        if len(req.hideouts) > s.max_hideouts:
            raise invalid("too_many_hideouts", f"{len(req.hideouts)} hideouts exceed the limit {s.max_hideouts}",
                          "hideouts")
        start = self.check_point(dom, req.start, "start")
        hideouts = np.stack([self.check_point(dom, h, f"hideouts.{i}") for i, h in enumerate(req.hideouts)])
        cm = self.costmap(req.costmap_id or default_costmap_id(req.domain))
        if cm.domain != req.domain:
            raise invalid("costmap_domain", f"costmap {cm.id!r} belongs to {cm.domain!r}, not {req.domain!r}",
                          "costmap_id")
        grid, live = self.effective(cm)
        hard = [z for z in live if z.impassable]
        record = {"request": req.model_dump(mode="json"), "costmap_id": cm.id, "costmap_version": cm.version}
        res = await self.plan_batcher.submit(PlanJob(start, hideouts, n, req.seed, req.domain, grid, cm.resolution,
                                                     hard, record, req.return_candidates))
        if res.plan_id is None:
            raise invalid("no_valid_path", f"none of {n} sampled paths is valid (after {res.samples.rounds} "
                          "sampling rounds" + (", impassable zones included)" if hard else ")"), None)
        return PlanResponse(plan_id=res.plan_id, domain=req.domain, best=res.candidates[0],
                            candidates=res.candidates if req.return_candidates else None, costmap_id=cm.id,
                            costmap_version=cm.version,
                            timings=Timings(sample_ms=res.sample_ms, score_ms=res.score_ms,
                                            total_ms=(time.perf_counter() - t0) * 1e3, batch_size=res.batch_size))

    # ------------------------------------------------------------------ costmaps and zones
    def costmap(self, cid: str) -> Costmap:
        """A copy the caller may change (write changes with ``update_costmap``)."""
        cm = self._costmaps.get(cid)
        if cm is None or cm.version != self.store.costmap_version(cid):
            cm = self.store.get_costmap(cid)
            if cm is None:
                raise not_found("costmap", cid)
            self._costmaps.put(cid, cm, cm.grid.nbytes)
        return Costmap(cm.id, cm.domain, cm.grid, cm.resolution, cm.version, cm.source, list(cm.zones),
                       cm.updated_at)

    def effective(self, cm: Costmap) -> tuple[np.ndarray, list[Zone]]:
        """The costmap with its live zones rasterised, recomputed only when the version or the live set changes."""
        live_ids = tuple(z.id for z in active_zones(cm.zones))
        hit = self._grids.get(cm.id)
        if hit is None or hit[0] != cm.version or hit[1] != live_ids:
            grid, live = effective_grid(cm)
            hit = (cm.version, live_ids, grid, live)
            self._grids.put(cm.id, hit, grid.nbytes)
        return hit[2], hit[3]

    def info(self, cm: Costmap | CostmapSummary) -> CostmapInfo:
        live = {z.id for z in active_zones(cm.zones)}
        zones = [Zone.model_validate({**z.model_dump(), "active": z.id in live}) for z in cm.zones]
        rows, cols = (cm.grid.shape if isinstance(cm, Costmap) else (cm.rows, cm.cols))
        return CostmapInfo(id=cm.id, domain=cm.domain, version=cm.version, etag=cm.etag, source=cm.source,
                           rows=rows, cols=cols, resolution=cm.resolution, zones=zones, updated_at=cm.updated_at)

    def list_costmaps(self) -> list[CostmapInfo]:
        return [self.info(cm) for cm in self.store.list_costmaps()]

    def update_costmap(self, cid: str, change: Callable[[Costmap | None], Costmap], if_match: str | None,
                       ) -> Costmap:
        """One read-modify-write against the stored version, under every worker's write lock, so concurrent
        writers never lose each other's changes, If-Match or not. With If-Match (other than *), the stored ETag
        must be the one given: 412 otherwise. ``change`` sees the stored costmap and may raise an ApiError."""
        expected = None
        if if_match is not None and if_match.strip() != "*":
            m = re.fullmatch(r'(?:W/)?"(.+)-v(\d{1,18})"', if_match.strip())
            if m is None or m[1] != cid:
                raise ApiError(412, "etag_mismatch", f"If-Match {if_match} is not an ETag of costmap {cid!r}",
                               "If-Match")
            expected = int(m[2])
        try:
            stored = self.store.update_costmap(cid, change, expected)
        except VersionConflictError as exc:
            now = f'"{cid}-v{exc.current}"' if exc.current else "(none: the costmap does not exist)"
            raise ApiError(412, "etag_mismatch", f"If-Match {if_match} does not match the current ETag {now}",
                           "If-Match") from None
        self._costmaps.put(stored.id, stored, stored.grid.nbytes)
        return stored

    def put_grid(self, cid: str, domain: str, grid: np.ndarray, resolution: float, if_match: str | None) -> Costmap:
        """Upload a whole grid: the stored zones are kept (or none for a new costmap)."""
        return self.update_costmap(cid, lambda cur: Costmap(cid, domain, grid, resolution, source="uploaded",
                                                            zones=cur.zones if cur else []), if_match)

    def zone(self, dom: Domain, z: ZoneIn, index: int | None = None) -> Zone:
        where = "zone" if index is None else f"zones.{index}"
        if z.shape == "polygon" and z.points is not None and len(z.points) > self.settings.max_polygon_vertices:
            raise invalid("too_many_vertices", f"polygon has {len(z.points)} vertices; the limit is "
                          f"{self.settings.max_polygon_vertices}", f"{where}.points")
        check_zone(dom.config, z, where)
        return Zone.model_validate({**z.model_dump(), "id": z.id or uuid.uuid4().hex[:12], "active": True})

    def _existing(self, cid: str, cur: Costmap | None) -> Costmap:
        if cur is None:  # deleted by another worker between our read and the write
            raise not_found("costmap", cid)
        return cur

    def _bounded_zones(self, zones: list[Zone], where: str) -> list[Zone]:
        """At most DRP_MAX_ZONES live zones; expired ones stay listed (``active: false``) until they would push
        the list past the limit, then the longest expired go first. Expired zones never block a live one."""
        limit = self.settings.max_zones
        live = {z.id for z in active_zones(zones)}
        if len(live) > limit:
            raise invalid("too_many_zones", f"{len(live)} live zones exceed the limit {limit}", where)
        expired = sorted((z for z in zones if z.id not in live), key=lambda z: _aware(z.expires_at))
        drop = {z.id for z in expired[:max(0, len(zones) - limit)]}
        return [z for z in zones if z.id not in drop]

    def set_zones(self, cid: str, zones: list[ZoneIn], if_match: str | None) -> Costmap:
        dom = self.domain(self.costmap(cid).domain)
        made = [self.zone(dom, z, i) for i, z in enumerate(zones)]
        ids = [z.id for z in made]
        if len(set(ids)) != len(ids):
            raise invalid("duplicate_zone_id", "zone ids must be unique within a costmap", "zones")
        kept = self._bounded_zones(made, "zones")

        def change(cur: Costmap | None) -> Costmap:
            cm = self._existing(cid, cur)
            cm.zones = kept
            return cm

        return self.update_costmap(cid, change, if_match)

    def add_zone(self, cid: str, zone: ZoneIn, if_match: str | None) -> tuple[Costmap, Zone]:
        made = self.zone(self.domain(self.costmap(cid).domain), zone)

        def change(cur: Costmap | None) -> Costmap:
            cm = self._existing(cid, cur)
            if any(z.id == made.id for z in cm.zones):
                raise ApiError(409, "duplicate_zone_id", f"zone {made.id!r} already exists", "id")
            cm.zones = self._bounded_zones([*cm.zones, made], "zone")
            return cm

        return self.update_costmap(cid, change, if_match), made

    def delete_zone(self, cid: str, zone_id: str, if_match: str | None) -> Costmap:
        def change(cur: Costmap | None) -> Costmap:
            cm = self._existing(cid, cur)
            kept = [z for z in cm.zones if z.id != zone_id]
            if len(kept) == len(cm.zones):
                raise not_found("zone", zone_id)
            cm.zones = kept
            return cm

        return self.update_costmap(cid, change, if_match)

    # ------------------------------------------------------------------ retention
    def purge(self, now: datetime | None = None) -> Purged:
        """Drop plans and episodes past their time to live or beyond the caps (DRP_PLAN_TTL_S, DRP_EPISODE_TTL_S,
        DRP_MAX_PLANS, DRP_MAX_EPISODES)."""
        now = now or datetime.now(UTC)
        s = self.settings
        return self.store.purge(now - timedelta(seconds=s.plan_ttl_s), now - timedelta(seconds=s.episode_ttl_s),
                                s.max_plans, s.max_episodes)

    async def _sweep(self) -> None:
        while True:
            try:
                await asyncio.to_thread(self.purge)
            except Exception:  # a failed sweep must not end the loop; the next one retries
                logging.getLogger("service").exception("retention sweep failed")
            await asyncio.sleep(self.settings.retention_sweep_s)

    # ------------------------------------------------------------------ episodes and acting
    def _act_batch(self, jobs: list[StepJob]) -> list[StepOutcome]:
        """One actor pass per (domain, view) in the batch, then every served episode's next state in one
        transaction; each job gets back the rows it sent."""
        results: list[StepOutcome] = [None] * len(jobs)  # type: ignore[list-item]  # every slot is filled below
        for (domain, view), idx in _groups((j.domain, j.view) for j in jobs).items():
            dom = self.domains[domain]
            acts = dom.policies[view].act(np.concatenate([jobs[k].obs for k in idx]),
                                          self._noise([jobs[k] for k in idx]))
            polar = vector_to_polar(acts, dom.config.evader_speed)
            sizes = [len(jobs[k].obs) for k in idx]
            for k, a, p in zip(idx, _split(acts, sizes), _split(polar, sizes), strict=True):
                results[k] = StepOutcome(a, p)
        writes = [(r, j.episode) for r, j in zip(results, jobs, strict=True) if j.episode is not None]
        if writes:
            done = self.store.advance_episodes([(e.episode_id, e.read_at, e.body) for _, e in writes])
            for (r, _), ok in zip(writes, done, strict=True):
                r.committed = ok
        return results

    @staticmethod
    def _noise(jobs: list[StepJob]) -> np.ndarray:
        if all(j.noise is None for j in jobs):
            return np.zeros((sum(len(j.obs) for j in jobs), 2), np.float32)
        return np.concatenate([np.zeros((len(j.obs), 2), np.float32) if j.noise is None else j.noise
                               for j in jobs])

    def check_obs(self, dom: Domain, obs: list[float], with_waypoint: bool, field_name: str) -> np.ndarray:
        size = dom.codec.full_size if with_waypoint else dom.codec.base_size
        arr = np.asarray(obs, dtype=np.float64)
        if arr.shape != (size,):
            raise invalid("bad_observation", f"{field_name} must have {size} values for {dom.config.name}"
                          f"{' with the waypoint' if with_waypoint else ''}, got {arr.size}", field_name)
        if not np.isfinite(arr).all():
            raise invalid("not_finite", f"{field_name} must be finite numbers", field_name)
        return arr.astype(np.float32)

    def create_episode(self, domain: str, view: str, plan_id: str | None,
                       waypoints: list[tuple[float, float]] | None, seed: int | None = None,
                       deterministic: bool = False) -> Episode:
        dom = self.domain(domain)
        if plan_id is not None:
            plan = self.store.get_plan(plan_id)
            if plan is None:
                raise not_found("plan", plan_id)
            if plan["request"]["domain"] != domain:
                raise invalid("plan_domain", f"plan {plan_id!r} is for {plan['request']['domain']!r}", "plan_id")
            path = [tuple(p) for p in plan["best"]["waypoints"]]
        else:
            assert waypoints is not None
            n = dom.config.num_waypoints
            if len(waypoints) != n:
                raise invalid("bad_waypoints", f"waypoints must have {n} points, got {len(waypoints)}", "waypoints")
            path = [tuple(map(float, self.check_point(dom, p, f"waypoints.{i}"))) for i, p in enumerate(waypoints)]
        ep = {"episode_id": uuid.uuid4().hex, "domain": domain, "view": view, "waypoints": path,
              "waypoint_index": 1, "finished": False, "policy": dom.policies[view].name, "steps": 0,
              "seed": int(seed) if seed is not None else secrets.randbits(63), "deterministic": deterministic,
              "created_at": datetime.now(UTC).isoformat()}
        self.store.put_episode(ep["episode_id"], ep)
        return Episode.model_validate(ep)

    def episode(self, eid: str) -> dict[str, Any]:
        ep = self.store.get_episode(eid)
        if ep is None:
            raise not_found("episode", eid)
        return ep

    def end_episode(self, eid: str) -> bool:
        return self.store.delete_episode(eid)

    async def step(self, eid: str, observation: list[float]) -> StepResponse:
        ep = self.episode(eid)
        dom = self.domain(ep["domain"])
        obs = self.check_obs(dom, observation, False, "observation")
        wps = np.asarray(ep["waypoints"], dtype=np.float64)
        k = int(ep["waypoint_index"])
        full = dom.codec.with_waypoint(obs, wps[k])
        pos = dom.codec.position(obs)
        # The engine's bookkeeping: this observation still shows the waypoint it reaches; the next shows the next.
        reached = ep["steps"] > 0 and math.dist(pos, wps[k]) <= dom.config.reward.waypoint_threshold
        nxt = min(k + 1, len(wps) - 1) if reached else k
        finished = math.dist(pos, wps[-1]) <= dom.config.reach_radius
        body = {**ep, "waypoint_index": nxt, "finished": finished, "steps": ep["steps"] + 1}
        step = ep["steps"]
        noise = None if ep.get("deterministic") else \
            episode_noise(ep.get("seed", 0), step // NOISE_BLOCK)[step % NOISE_BLOCK][None]
        job = StepJob(ep["domain"], ep["view"], full[None], noise, EpisodeAdvance(eid, step, body))
        res = await self._act(job)  # committed before the answer leaves
        if not res.committed:
            raise ApiError(409, "episode_conflict", f"episode {eid!r} was stepped or ended by another request "
                           f"while this step ran; this step did not count", None)
        return StepResponse(action=_action(res.vectors[0], res.polar[0]), waypoint_index=nxt, finished=finished,
                            step=body["steps"])

    async def _act(self, job: StepJob) -> StepOutcome:
        """A learned policy's rows join the step micro-batch; a scripted one costs microseconds, less than the
        trip through the batcher."""
        policy = self.domains[job.domain].policies[job.view]
        if policy.batched:
            return await self.step_batcher.submit(job)
        return self._act_batch([job])[0]

    async def act(self, domain: str, view: str, observations: list[list[float]], seeds: list[int] | None = None,
                  steps: list[int] | None = None) -> list[Action]:
        dom = self.domain(domain)
        arrs = np.stack([self.check_obs(dom, o, True, f"observations.{i}") for i, o in enumerate(observations)])
        noise = None
        if seeds is not None:
            assert steps is not None  # the schema asks for both
            noise = policy_noise(np.asarray(seeds, np.uint64), np.asarray(steps, np.uint64))
        res = await self._act(StepJob(domain, view, arrs, noise))
        return [_action(v, p) for v, p in zip(res.vectors, res.polar, strict=True)]


T = TypeVar("T")


class ByteBoundedCache(Generic[T]):
    """Least recently used entries out once the entries' declared sizes pass ``budget`` bytes (the newest entry is
    always kept, whatever its size)."""

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self._items: OrderedDict[str, tuple[T, int]] = OrderedDict()
        self.nbytes = 0

    def get(self, key: str) -> T | None:
        hit = self._items.get(key)
        if hit is None:
            return None
        self._items.move_to_end(key)
        return hit[0]

    def put(self, key: str, value: T, nbytes: int) -> None:
        old = self._items.pop(key, None)
        if old is not None:
            self.nbytes -= old[1]
        self._items[key] = (value, nbytes)
        self.nbytes += nbytes
        while self.nbytes > self.budget and len(self._items) > 1:
            _, (_, size) = self._items.popitem(last=False)
            self.nbytes -= size

    def __len__(self) -> int:
        return len(self._items)


def _action(vector: np.ndarray, polar: np.ndarray) -> Action:
    return Action(speed=float(polar[0]), heading=float(polar[1]), vector=(float(vector[0]), float(vector[1])))


def _groups(keys: Iterable[Hashable]) -> dict[Any, list[int]]:
    """Positions by key, keys in first-seen order: the jobs of a micro-batch that share one model pass."""
    groups: dict[Any, list[int]] = {}
    for k, key in enumerate(keys):
        groups.setdefault(key, []).append(k)
    return groups


def _split(rows: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    """The rows of one concatenated pass, back to the jobs that sent ``sizes`` rows each (views, no copies)."""
    return np.split(rows, np.cumsum(sizes)[:-1])


def default_costmap_id(domain: str) -> str:
    return f"{domain}-default"
