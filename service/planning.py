"""Planning: ``POST /v1/plan`` and the plans it keeps.

A request is checked (``Planning.plan``), then joins the plan micro-batch; ``Planning.plan_batch`` runs a whole
batch: the planners the request asks for (``models.planners``: one diffusion pass per domain, the classical route
of every request that asks), one ranking per request by its costmap's one objective (``models.planners.choose``,
the measure its source names: expected detections on a hazard), and one store transaction for every plan that found
a valid path. The service keeps the batching, the storage and HTTP; what a plan is, is the models' business.

Who answers (docs/planning.md): ``auto`` pools the diffusion samples and the classical routes and the cheapest valid
path wins; outside the diffusion planner's training distribution (``models.training_support``) only the classical
planner is asked. ``diffusion`` and ``classical`` ask one alone (``fallback``, the old name, is ``classical``).
"""

from __future__ import annotations

import functools
import secrets
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from models.planners import (
    ALIASES,
    Choice,
    ClassicalProposer,
    DiffusionProposer,
    Measure,
    PlannerError,
    PlanQuery,
    Proposal,
    RouteSurface,
    choose,
    planner_names,
)

from .batching import MicroBatcher, groups
from .byte_cache import ByteBoundedCache
from .config import Settings
from .costmaps import Costmaps, blocked_by, default_costmap_id, zone_mask, zones_cut
from .errors import HttpError, invalid, not_found
from .idempotency import Once
from .pages import one_page
from .records import PlanRecord, Receipt
from .schemas.costmap import Zone
from .schemas.plan import Candidate, Plan, PlanPage, PlanRequest, PlanResponse, Replanned, Timings
from .schemas.types import SEED_BITS
from .served_models import ServedDomain, ServedModels
from .store import Store
from .telemetry import Telemetry
from .validation import check_hex_id


@dataclass(kw_only=True)
class PlanJob:
    query: PlanQuery  # start, hideouts, samples, and the seed (the request's, or one drawn for it: it is answered)
    domain: str
    dom: ServedDomain  # as served when the request came: a reload in between does not change its models
    grid: np.ndarray  # the costmap with its live zones; jobs that share the same array share its route search
    resolution: float
    measure: Measure  # how the costmap's grid is read (its source says)
    live: list[Zone]  # the costmap's live zones
    request: dict[str, Any]  # the request as JSON, what the plan's record keeps
    costmap_id: str
    costmap_version: int
    all_candidates: bool
    planners: tuple[str, ...]  # the registry names asked (``models.planners.planner_names``)
    asked: str = "auto"  # the request's ``planner``, as sent
    alternatives: int = 0  # 0: none asked for
    per_hideout: bool = False
    separation: float = 0.0  # cells between alternatives (mean waypoint distance)
    source: str = ""  # the costmap's source: with ``live``, whether its expected detections are calibrated
    outside: str | None = None  # why the request lies outside the diffusion planner's training distribution
    once: Once | None = None  # its Idempotency-Key: the answer is stored with the plan, in one transaction
    respond: Callable[[PlanResult], PlanResponse] | None = None  # the answer, from the batch's result

    @property
    def hard(self) -> list[Zone]:
        """The impassable zones."""
        return [z for z in self.live if z.impassable]

    def blocked(self, paths: np.ndarray) -> np.ndarray:
        """Which paths touch an impassable zone (exactly: ``blocked_by``)."""
        return blocked_by(paths, self.dom.config.width, self.dom.config.height, self.hard)

    def objective(self, paths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.measure.objective(paths, self.grid, self.resolution)


@dataclass
class Extras:
    alternatives: list[Candidate] | None
    best_per_hideout: list[Candidate | None] | None


def candidate(choice: Choice, job: PlanJob, k: int) -> Candidate:
    """Candidate ``k`` of a job's choice as the API returns it."""
    ok = bool(choice.ok[k])
    expected = None
    if ok and job.measure.name == "hazard":  # the objective less its time term is the expected detections
        expected = job.dom.expected(job.source, job.live,
                                    float(choice.objective[k] - job.measure.price * choice.length[k]))
    return Candidate(waypoints=[(float(x), float(y)) for x, y in choice.paths[k]],
                     hideout_index=int(choice.hideout_index[k]), cost=float(choice.objective[k]) if ok else None,
                     length=float(choice.length[k]), valid=ok, planner=str(choice.planner[k]),
                     expected_detections=expected[0] if expected else None,
                     expected_detections_interval=expected[1] if expected else None)


def why_classical(job: PlanJob, choice: Choice) -> str | None:
    """Why the classical planner answered (None: the diffusion planner did)."""
    if choice.answered_by != "classical":
        return None
    if "diffusion" not in job.planners:
        return job.outside or f"asked for (planner: {job.asked})"
    sampled = (choice.planner == "diffusion") & choice.ok
    if not sampled.any():
        return "no sampled path was valid"
    best = float(choice.objective[sampled].min())
    return (f"the classical route is cheaper on the costmap's {job.measure.name} ({choice.objective[choice.best]:.4g} "
            f"against the best sampled path's {best:.4g})")


def distinct(paths: np.ndarray, order: list[int], ok: np.ndarray, k: int, separation: float) -> list[int]:
    """Up to ``k`` valid paths in rank order, each at a mean waypoint distance of at least ``separation`` from every
    one already kept (the waypoints share their parameterisation: start first, hideout last)."""
    kept: list[int] = []
    for i in order:
        if not ok[i]:
            break  # ``rank`` puts every invalid path after the valid ones
        if all(np.linalg.norm(paths[i] - paths[j], axis=1).mean() >= separation for j in kept):
            kept.append(int(i))
            if len(kept) == k:
                break
    return kept


def best_each(hideout_index: np.ndarray, order: list[int], ok: np.ndarray, n: int) -> list[int | None]:
    """The best valid path to each of the ``n`` hideouts (None where none is valid)."""
    best: list[int | None] = [None] * n
    for i in order:
        if ok[i] and best[int(hideout_index[i])] is None:
            best[int(hideout_index[i])] = int(i)
    return best


@dataclass(kw_only=True)
class PlanResult:
    choice: Choice
    candidates: list[Candidate]  # ranked; just the best unless all were asked for
    plan_id: str | None  # None: no valid path, nothing stored
    sample_ms: float
    score_ms: float
    batch_size: int
    extras: Extras | None = None
    planner: str = "diffusion"
    reason: str | None = None
    classical_ms: float = 0.0
    response: PlanResponse | None = None  # the answer (made in the batch, where it is stored with a key)
    receipt: Receipt | None = None  # a duplicate request's stored answer, where its key won first


# [O] The classical planner keeps up to 16 MiB per effective grid (the pooled grid and ~35 searches from hideouts at
# ~450 kB each with their straightening's jumps), for the last 8 grids: a domain's hideout candidates all fit
# (Prisoner draws from 20, Narco from 6), requests to new points age out. At 8 MiB Prisoner's 20 did not, and 60
# requests ran 79 searches instead of 20 (classical_ms p50 12.5 ms against 2.3).
ROUTE_CACHE_BYTES = 16 * 2**20

# [O] The classical planner's routes run between pixel centres: they keep off every pixel an impassable zone widened
# by 1.5 pixels reaches, so that a straight run between two free centres (at most a pixel's diagonal from both) clears
# the zone; the exact check (``blocked_by``) still has the last word.
ROUTE_ZONE_MARGIN = 1.5

# [O] A stored plan keeps its 16 best-ranked paths for the costmap image (about 2 kB of JSON a plan): enough to
# show what the choice was made among, without storing all of up to 200 samples.
DRAWN_PATHS = 16

# [O] Alternatives must differ by a mean waypoint distance of 5 % of the map's long side (121 cells in Prisoner):
# raw candidates are typically 36-40 cells apart, the width of one corridor.
SEPARATION = 0.05


class Planning:
    def __init__(self, settings: Settings, store: Store, served: ServedModels, costmaps: Costmaps,
                 telemetry: Telemetry) -> None:
        self.settings = settings
        self.store = store
        self.served = served
        self.costmaps = costmaps
        s = settings
        self._routes: dict[int, tuple[np.ndarray, RouteSurface]] = {}  # see ``route_surface``
        self.batcher: MicroBatcher[PlanJob, PlanResult] = MicroBatcher(
            "plan", self.plan_batch, s.plan_batch_size, s.plan_batch_wait_ms, s.batching, telemetry.batch,
            gather_ms=s.plan_batch_gather_ms, thread_setup=functools.partial(torch.set_num_threads, s.torch_threads))

    def route_surface(self, job: PlanJob) -> RouteSurface:
        """What the classical planner searches on a job's grid (the measure's cost per cell; obstacles with their
        clearance and the impassable zones blocked), with its searches from each hideout seen so far, kept per
        effective grid (a new costmap version or zone set is a new grid array): a request to a known hideout then
        walks down a stored search."""
        key = id(job.grid)
        hit = self._routes.get(key)
        if hit is None or hit[0] is not job.grid:
            blocked = job.dom.route_blocked(job.grid.shape, job.resolution).copy()
            for z in job.hard:
                blocked |= zone_mask(z, *job.grid.shape, job.resolution,
                                     grow=ROUTE_ZONE_MARGIN * job.resolution)
            hit = (job.grid, job.measure.surface(job.grid, blocked, job.resolution,
                                                 ByteBoundedCache[Any](ROUTE_CACHE_BYTES)))
            self._routes[key] = hit
            while len(self._routes) > 8:
                self._routes.pop(next(iter(self._routes)))
        return hit[1]

    def plan_batch(self, jobs: list[PlanJob]) -> list[PlanResult]:
        """The whole plan for a micro-batch: one diffusion pass per domain, the classical route of every job that
        asks for it, every job's candidates ranked by its costmap's one objective (``models.planners.choose``), one
        transaction for every plan that found a valid path. Results in the jobs' order; each is what the job would
        get alone (seeded noise per request, row-wise scoring)."""
        t0 = time.perf_counter()
        proposals: list[list[Proposal]] = [[] for _ in jobs]
        for key, idx in groups(id(j.dom) if "diffusion" in j.planners else None for j in jobs).items():
            if key is not None:
                sampled = DiffusionProposer(jobs[idx[0]].dom.planner).propose([jobs[k].query for k in idx])
                for k, proposal in zip(idx, sampled, strict=True):
                    proposals[k].append(proposal)
        t1 = time.perf_counter()
        # One after the other: run beside the diffusion pass in a thread, the routes hid their 1-1.5 ms but slowed the
        # sampler as much on the two shared cores
        classical_ms = []
        for k, job in enumerate(jobs):
            tr = time.perf_counter()
            if "classical" in job.planners:
                geometry = job.dom.planner.geometry
                proposals[k] += ClassicalProposer(geometry, job.dom.planner.num_waypoints,
                                                  self.route_surface(job)).propose([job.query])
            classical_ms.append((time.perf_counter() - tr) * 1e3)
        t2 = time.perf_counter()
        results, records = [], []
        for k, job in enumerate(jobs):
            choice = choose(proposals[k], job.objective, job.blocked)
            order, ok = choice.order, choice.ok
            cands = [candidate(choice, job, i) for i in (order if job.all_candidates else order[:1])]
            extra = Extras(
                [candidate(choice, job, i) for i in distinct(choice.paths, order, ok, job.alternatives,
                                                             job.separation)] if job.alternatives else None,
                [None if i is None else candidate(choice, job, i)
                 for i in best_each(choice.hideout_index, order, ok, len(job.query.hideouts))]
                if job.per_hideout else None)
            plan_id = uuid.uuid4().hex if ok.any() else None
            planner, reason = choice.answered_by, why_classical(job, choice)
            if plan_id is not None:
                drawn = np.round(choice.paths[order[:DRAWN_PATHS]], 2).tolist()
                records.append(PlanRecord(plan_id=plan_id, domain=job.domain, request=job.request,
                                          costmap_id=job.costmap_id, costmap_version=job.costmap_version,
                                          best=cands[0], planner=planner, reason=reason, seed=job.query.seed,
                                          candidate_paths=drawn))
            results.append(PlanResult(choice=choice, candidates=cands, plan_id=plan_id, sample_ms=(t1 - t0) * 1e3,
                                      score_ms=0.0, batch_size=len(jobs), extras=extra, planner=planner,
                                      reason=reason, classical_ms=classical_ms[k]))
        score_ms = (time.perf_counter() - t2) * 1e3
        for res in results:
            res.score_ms = score_ms
        stored = [(job, res) for job, res in zip(jobs, results, strict=True) if res.plan_id is not None]
        receipts = []
        for job, res in stored:  # the answers, made before the commit: a key's answer is committed with its plan
            res.response = job.respond(res) if job.respond is not None else None
            receipts.append(job.once.receipt(200, res.response.model_dump_json().encode())
                            if job.once is not None and res.response is not None else None)
        kept = self.store.put_plans(records, receipts)  # committed before any answer leaves
        for (job, res), ok in zip(stored, kept, strict=True):
            if not ok and job.once is not None:  # a duplicate of this key committed first: its answer is this one's
                res.receipt = job.once.winner(self.store)
        return results

    async def plan(self, req: PlanRequest, once: Once | None = None) -> PlanResponse | Receipt:
        """The plan's answer; with ``once`` (an Idempotency-Key), the stored answer of a duplicate that won."""
        t0 = time.perf_counter()
        dom = self.served.domain(req.domain)
        s = self.settings
        n = req.num_samples if req.num_samples is not None else s.default_samples
        if n > s.max_samples:
            raise invalid("too_many_samples", f"num_samples {n} exceeds the limit {s.max_samples}", "num_samples")
        if req.hideouts is not None and len(req.hideouts) > s.max_hideouts:
            raise invalid("too_many_hideouts", f"{len(req.hideouts)} hideouts exceed the limit {s.max_hideouts}",
                          "hideouts")
        old = self.earlier(req)
        per = 1.0 / dom.config.cell_size_m if req.units == "m" else 1.0  # the engine and the store work in cells
        start = dom.parse_point((req.start[0] * per, req.start[1] * per), "start")
        wanted = [(x * per, y * per) for x, y in req.hideouts] if req.hideouts is not None else \
            old.request["hideouts"] if old else None
        if wanted is None:
            raise invalid("invalid_request", "hideouts: required unless replanning with from_plan_id", "hideouts")
        hideouts = np.stack([dom.parse_point(h, f"hideouts.{i}") for i, h in enumerate(wanted)])
        cm = await self.costmaps.current(req.costmap_id or (old.costmap_id if old else default_costmap_id(req.domain)))
        if cm.domain != req.domain:
            raise invalid("costmap_domain", f"costmap {cm.id!r} belongs to {cm.domain!r}, not {req.domain!r}",
                          "costmap_id")
        grid, live = self.costmaps.effective(cm)
        hard = [z for z in live if z.impassable]
        cut: list[int] = []
        if hard:  # a reason before sampling: the start in a zone, or zones that cut every route
            inside, cut = zones_cut(start, hideouts, hard, dom.obstacle_pixels(grid.shape, cm.resolution),
                                    cm.resolution)
            if inside is not None:
                raise invalid("start_in_zone", f"start ({start[0]:g}, {start[1]:g}) lies inside the impassable zone "
                              f"{inside.id!r}", "start")
            if len(cut) == len(hideouts):
                raise invalid("no_route", "the impassable zones " + ", ".join(repr(z.id) for z in hard) +
                              " cut every route from the start to the hideouts", "hideouts")
        seed = req.seed if req.seed is not None else secrets.randbits(SEED_BITS)
        measure = dom.measure(cm.source)
        replanned = self.rest_of(old, req, dom, start, grid, cm.resolution, hard, measure) if old else None
        outside = self.outside(dom, start, hideouts)
        try:
            planners = planner_names(req.planner, inside=outside is None)
        except PlannerError as exc:
            raise invalid(exc.code, str(exc), exc.field) from None

        def respond(res: PlanResult) -> PlanResponse:
            made = PlanResponse(plan_id=res.plan_id, domain=req.domain, planner=res.planner, reason=res.reason,
                                measure=measure.describe(), seed=seed, best=res.candidates[0],
                                candidates=res.candidates if req.return_candidates else None,
                                alternatives=res.extras.alternatives if res.extras else None,
                                best_per_hideout=res.extras.best_per_hideout if res.extras else None,
                                costmap_id=cm.id, costmap_version=cm.version, replanned_from=replanned,
                                timings=Timings(sample_ms=res.sample_ms, score_ms=res.score_ms,
                                                total_ms=(time.perf_counter() - t0) * 1e3,
                                                batch_size=res.batch_size, classical_ms=res.classical_ms,
                                                fallback_ms=res.classical_ms))
            return made.in_metres(dom.config.cell_size_m) if req.units == "m" else made

        res = await self.batcher.submit(PlanJob(
            query=PlanQuery(start=start, hideouts=hideouts, num_samples=n, seed=seed), domain=req.domain, dom=dom,
            grid=grid, resolution=cm.resolution, measure=measure, live=live,
            request={**req.model_dump(mode="json"), "hideouts": hideouts.tolist(),
                     **({"start": start.tolist(), "units": "cells"} if req.units == "m" else {})}, costmap_id=cm.id,
            costmap_version=cm.version, all_candidates=req.return_candidates, alternatives=req.alternatives or 0,
            per_hideout=req.best_per_hideout, separation=SEPARATION * max(dom.config.width, dom.config.height),
            source=cm.source, outside=outside, planners=planners, asked=req.planner, once=once,
            respond=respond))
        if res.receipt is not None:
            return res.receipt
        if res.plan_id is None:
            reachable = [k for k in range(len(hideouts)) if k not in cut]
            tried = (f"the classical planner found no valid route ({res.reason})" if "diffusion" not in planners else
                     f"none of {n} sampled paths is valid (after {res.choice.rounds} sampling rounds"
                     + (", impassable zones included)" if hard else ")") + ", nor is a classical route")
            raise invalid("no_valid_path", tried + (f"; hideouts {cut} cannot be reached around the impassable "
                                                    f"zones, hideouts {reachable} can" if cut else ""), None)
        assert res.response is not None  # made in the batch for every plan it stored
        return res.response

    def earlier(self, req: PlanRequest) -> PlanRecord | None:
        """The plan a replanning request goes on from (None when it is not replanning)."""
        if req.from_plan_id is None:
            if req.waypoint_index is not None:
                raise invalid("invalid_request", "waypoint_index: only with from_plan_id", "waypoint_index")
            return None
        old = self.store.get_plan(req.from_plan_id)
        if old is None:
            raise HttpError(404, "not_found", f"plan {req.from_plan_id!r} does not exist (or has expired)",
                            "from_plan_id")
        if old.domain != req.domain:
            raise invalid("plan_domain", f"plan {req.from_plan_id!r} is for {old.domain!r}, not {req.domain!r}",
                          "from_plan_id")
        n = len(old.best.waypoints)
        if req.waypoint_index is not None and not 1 <= req.waypoint_index < n:
            raise invalid("invalid_request", f"waypoint_index must lie in 1..{n - 1} (the old path's waypoints "
                          "after its start)", "waypoint_index")
        return old

    @staticmethod
    def rest_of(old: PlanRecord, req: PlanRequest, dom: ServedDomain, start: np.ndarray, grid: np.ndarray,
                resolution: float, hard: list[Zone], measure: Measure) -> Replanned:
        """The old path from the current position on, scored on the latest costmap: what replanning is weighed
        against."""
        wps = np.asarray(old.best.waypoints, dtype=np.float64)
        k = req.waypoint_index
        if k is None:  # the waypoint after the nearest one, unless the nearest is the hideout itself
            k = min(int(np.argmin(np.hypot(*(wps - start).T))) + 1, len(wps) - 1)
        rest = np.concatenate([start[None], wps[k:]])[None]
        cost, length = measure.objective(rest, grid, resolution)
        ok = bool(dom.planner.geometry.clearance(rest)[0] > 0 and
                  not blocked_by(rest, dom.config.width, dom.config.height, hard)[0])
        return Replanned(plan_id=old.plan_id, costmap_version=old.costmap_version,
                         remaining=[(float(x), float(y)) for x, y in rest[0]],
                         remaining_cost=float(cost[0]) if ok else None, remaining_length=float(length[0]),
                         remaining_valid=ok)

    @staticmethod
    def outside(dom: ServedDomain, start: np.ndarray, hideouts: np.ndarray) -> str | None:
        """Why a request lies outside the diffusion planner's training distribution (None: inside, or no support
        recorded); ``auto`` then asks the classical planner alone."""
        found = dom.support.outside(start, hideouts) if dom.support is not None else None
        return None if found is None else f"outside the diffusion planner's training distribution: {found}"

    def get(self, plan_id: str, field: str = "plan_id") -> PlanRecord:
        check_hex_id(plan_id, field)
        plan = self.store.get_plan(plan_id)
        if plan is None:
            raise not_found("plan", plan_id, field)
        return plan

    @staticmethod
    def describe(plan: PlanRecord) -> Plan:
        return Plan(plan_id=plan.plan_id, domain=plan.domain, created_at=plan.created_at or None,
                    planner=ALIASES.get(plan.planner, plan.planner), reason=plan.reason, seed=plan.seed,
                    request=plan.request,
                    costmap_id=plan.costmap_id, costmap_version=plan.costmap_version, best=plan.best,
                    candidate_paths=plan.candidate_paths)

    def page(self, domain: str | None, limit: int, cursor: str | None) -> PlanPage:
        """Newest first, ``limit`` at a time, optionally one domain's."""
        plans, after = one_page(functools.partial(self.store.list_plans, domain), limit, cursor,
                                lambda p: (p.created_at, p.plan_id))
        return PlanPage(items=[self.describe(p) for p in plans], next_cursor=after)
