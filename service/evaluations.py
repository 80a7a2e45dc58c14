"""Rollouts of a stored plan on the server: ``POST /v1/plans/{id}/evaluations`` and ``/v1/evaluations/{id}``.

An evaluation plays the plan's best path in N simulated episodes: each placed at the plan's start with its hideouts
(``sim.runner.Placement``), the pursuers and the luck from its seed, the served low level following the path. It
runs batched on the engine, ``evaluation_batch`` episodes at a time, on one worker thread per process.

Its id is a digest of what decides its episodes (the plan, its costmap version, the seeds, the view, the horizon,
the low level and its weights), so a request sent again, by a retrying client or by another user, finds the same
evaluation: running, it is waited on; done, it is answered from the store. No receipt is needed for that. The store
row is the job: the worker that claims it (``Store.claim_job``) writes its progress after every batch and
keeps it only while it is running and its own. Any replica answers a GET from the row; a DELETE removes it, which
the worker sees at its next check and stops; a row whose worker died stops being updated, and the next request for
it after ``evaluation_stale_s`` takes it over.

The episodes are the simulator's: the same code as ``python -m sim.bench --plan`` (``sim.runner``), with the
served actor in ``models.learned_methods.LearnedEvader`` (the noise per (seed, step), the actor batch-invariant), so
the same seeds give the same episodes there, and a trail replayed alone (``trail``) is the episode as evaluated.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import math
import threading
import time
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import torch
from starlette.concurrency import run_in_threadpool

from models.learned_methods import LearnedEvader
from sim.runner import Placement, placed_engine, record, step_to_end

from .config import Settings
from .errors import HttpError, invalid, not_found
from .job_rows import JobRows, stamp
from .planning import Planning
from .records import EvaluationRecord, PlanRecord
from .schemas.evaluation import (
    DetectionCount,
    DetectionSpread,
    EvaluatedEpisode,
    Evaluation,
    EvaluationRequest,
    EvaluationSummary,
    EvaluationTrail,
    Interval,
    StepSpread,
)
from .schemas.types import SEED_MAX
from .served_models import ServedDomain, ServedModels
from .store import Store
from .validation import check_hex_id

log = logging.getLogger("service")
# What decides an evaluation's episodes, and so its id (the rest of its spec follows from these)
KEYED = ("plan_id", "costmap_version", "view", "first_seed", "episodes", "horizon", "deterministic", "policy",
         "policy_sha256")
CHECK_S = 1.0  # how often a playing worker asks the store whether its evaluation is still its own
Z95 = 1.959964  # the normal's 97.5 % point


def evaluation_id(spec: dict[str, Any]) -> str:
    text = json.dumps({k: spec[k] for k in KEYED}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def wilson(successes: int, n: int) -> Interval:
    p = successes / n
    centre = (p + Z95 ** 2 / (2 * n)) / (1 + Z95 ** 2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95 ** 2 / (4 * n * n)) / (1 + Z95 ** 2 / n)
    return Interval(low=max(0.0, centre - half), high=min(1.0, centre + half))


def step_spread(values: list[int]) -> StepSpread:
    if not values:
        return StepSpread(episodes=0, mean=None, p50=None, p90=None)
    v = np.asarray(values, dtype=np.float64)
    return StepSpread(episodes=len(v), mean=float(v.mean()), p50=float(np.percentile(v, 50)),
                      p90=float(np.percentile(v, 90)))


def summarize(results: list[dict[str, Any]], spec: dict[str, Any]) -> EvaluationSummary:
    """What an operator asks of an evaluation: how often it gets there, how often it is seen (mean with its
    interval, and the whole distribution), how long it takes and when it is first seen."""
    n = len(results)
    det = np.array([r["detections"] for r in results], dtype=np.float64)
    wins = sum(bool(r["success"]) for r in results)
    half = Z95 * float(det.std(ddof=1)) / math.sqrt(n) if n > 1 else 0.0
    values, counts = np.unique(det.astype(np.int64), return_counts=True)
    detections = DetectionSpread(
        mean=float(det.mean()), interval=Interval(low=float(det.mean()) - half, high=float(det.mean()) + half),
        std=float(det.std(ddof=0)),
        quantiles={f"p{q}": float(np.percentile(det, q)) for q in (5, 25, 50, 75, 95)},
        histogram=[DetectionCount(detections=int(v), episodes=int(c)) for v, c in zip(values, counts, strict=True)])
    seen = [r["first_detection_step"] for r in results if r["first_detection_step"] is not None]
    return EvaluationSummary(
        episodes=n, success_rate=wins / n, success_interval=wilson(wins, n), detections=detections,
        time_to_hideout=step_spread([r["steps"] for r in results if r["success"]]),
        first_detection=step_spread(seen),
        never_detected=n - len(seen), expected_detections=spec.get("expected_detections"),
        expected_detections_interval=spec.get("expected_detections_interval"))


class Evaluations:
    def __init__(self, settings: Settings, store: Store, served: ServedModels, planning: Planning) -> None:
        self.settings = settings
        self.store = store
        self.rows = JobRows(store, "evaluations", EvaluationRecord)
        self.served = served
        self.planning = planning
        self.owner = uuid.uuid4().hex  # this worker's claim on the evaluations it plays
        # One at a time per worker: an evaluation already uses the engine's threads and the actor's
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="evaluation", initializer=torch.set_num_threads,
                                        initargs=(settings.torch_threads,))
        self._playing: dict[str, Future[None]] = {}
        self._dropped: set[str] = set()  # deleted here while playing: stop at once
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ what to play
    def spec(self, plan: PlanRecord, req: EvaluationRequest) -> dict[str, Any]:
        s = self.settings
        dom = self.served.domain(plan.domain)
        if req.episodes > s.max_evaluation_episodes:
            raise invalid("too_many_episodes", f"episodes must be at most {s.max_evaluation_episodes} "
                          "(DRP_MAX_EVALUATION_EPISODES)", "episodes")
        if req.first_seed + req.episodes - 1 > SEED_MAX:
            raise invalid("bad_seed", f"first_seed + episodes - 1 must be at most {SEED_MAX}", "first_seed")
        horizon = req.horizon if req.horizon is not None else dom.config.horizon
        if horizon > dom.config.horizon:
            raise invalid("bad_horizon", f"horizon must be at most {plan.domain}'s {dom.config.horizon} steps",
                          "horizon")
        policy = dom.policies[req.view]
        best = plan.best
        # the hideouts an episode holds: the path's own first where the plan named more than the world draws
        placement = Placement.of(plan.request["start"], plan.request["hideouts"], best.waypoints).fitted(
            dom.config.n_known_drawn + dom.config.n_unknown_drawn)
        return {"plan_id": plan.plan_id, "costmap_id": plan.costmap_id, "costmap_version": plan.costmap_version,
                "view": req.view, "first_seed": req.first_seed, "episodes": req.episodes, "horizon": horizon,
                "deterministic": req.deterministic, "policy": policy.name,
                "policy_sha256": getattr(policy, "manifest", {}).get("sha256"),
                "start": placement.start.tolist(), "hideouts": placement.hideouts.tolist(),
                "waypoints": placement.waypoints.tolist(),
                "expected_detections": best.expected_detections,
                "expected_detections_interval": best.expected_detections_interval}

    # ------------------------------------------------------------------ the job
    def start(self, plan_id: str, req: EvaluationRequest) -> EvaluationRecord:
        """The evaluation of this plan and request: the stored one where it is done or still being played, else
        claimed and started here. Runs store calls: call it off the event loop."""
        plan = self.planning.get(plan_id)
        spec = self.spec(plan, req)
        eid = evaluation_id(spec)
        now = datetime.now(UTC)
        stored = self.rows.get(eid)
        if stored is not None and (stored.status == "done" or not self._stale(stored, now)):
            return stored
        self._room()
        rec = EvaluationRecord(evaluation_id=eid, plan_id=plan_id, domain=plan.domain, status="running",
                               owner=self.owner, spec=spec, created_at=stamp(now), updated_at=stamp(now))
        stored = self.rows.claim(rec, stamp(now - timedelta(seconds=self.settings.evaluation_stale_s)))
        if stored.owner == self.owner and stored.status == "running":
            with self._lock:
                self._dropped.discard(eid)
                if eid not in self._playing:
                    self._playing[eid] = self._pool.submit(self._play, stored)
        return stored

    def _room(self) -> None:
        """Refuse a new evaluation while this worker holds ``max_queued_evaluations`` (played one at a time, a flood
        of distinct ones would queue without end)."""
        with self._lock:
            held = len(self._playing)
        if held >= self.settings.max_queued_evaluations:
            raise HttpError(429, "too_many_evaluations", f"this worker is playing or holding {held} evaluations "
                            "(DRP_MAX_QUEUED_EVALUATIONS); ask again when one is done", None, {"Retry-After": "1"})

    def _stale(self, rec: EvaluationRecord, now: datetime) -> bool:
        if rec.status != "running":
            return True  # failed: played again
        if rec.owner == self.owner:
            with self._lock:
                return rec.evaluation_id not in self._playing  # ours, but this worker no longer plays it
        return rec.updated_at < stamp(now - timedelta(seconds=self.settings.evaluation_stale_s))

    def _play(self, rec: EvaluationRecord) -> None:
        eid = rec.evaluation_id
        checked = [time.monotonic()]

        def stop() -> bool:
            """Deleted here, or (asked at most every CHECK_S) deleted or taken over elsewhere."""
            if eid in self._dropped:
                return True
            if time.monotonic() - checked[0] < CHECK_S:
                return False
            checked[0] = time.monotonic()
            now = self.rows.get(eid)
            return now is None or now.owner != self.owner or now.status != "running"

        try:
            t0 = time.perf_counter()
            spec = rec.spec
            seeds = np.arange(spec["first_seed"], spec["first_seed"] + spec["episodes"], dtype=np.int64)
            results: list[dict[str, Any]] = []
            for a in range(0, len(seeds), self.settings.evaluation_batch):
                chunk = seeds[a:a + self.settings.evaluation_batch]
                engine, policy = self._episodes(rec, chunk)
                first = step_to_end(engine, policy, stop)
                if not engine.state.done.all():
                    return  # stopped: the row is gone or another's
                results += [self._result(engine, i, a + i, int(seed), int(first[i])) for i, seed in enumerate(chunk)]
                rec = replace(rec, results=results, elapsed_s=time.perf_counter() - t0,
                              updated_at=stamp(datetime.now(UTC)))
                if len(results) == len(seeds):
                    rec = replace(rec, status="done")
                if not self.rows.update(rec):
                    return
        except Exception as exc:  # any failure of a job is reported in its row, not lost
            log.exception("evaluation %s failed", eid)
            self.rows.update(replace(rec, status="failed", error=f"{type(exc).__name__}: {exc}"[:500],
                                                 updated_at=stamp(datetime.now(UTC))))
        finally:
            with self._lock:
                self._playing.pop(eid, None)
                self._dropped.discard(eid)

    def _episodes(self, rec: EvaluationRecord, seeds: np.ndarray) -> tuple[Any, LearnedEvader]:
        """The evaluation's episodes of these seeds, placed, with the served low level to play them."""
        spec = rec.spec
        dom = self.served.domain(rec.domain)
        cfg = dom.config if spec["horizon"] == dom.config.horizon else dom.config.with_options(
            horizon=spec["horizon"])
        placement = Placement.of(spec["start"], spec["hideouts"], spec["waypoints"])
        engine = placed_engine(cfg, spec["view"], seeds, placement)
        policy = LearnedEvader(engine, deterministic=spec["deterministic"], actor=self._actor(dom, rec))
        policy.reset(engine, np.arange(len(seeds)), seeds)
        return engine, policy

    @staticmethod
    def _actor(dom: ServedDomain, rec: EvaluationRecord) -> Any:
        policy = dom.policies[rec.spec["view"]]
        if policy.name != rec.spec["policy"]:  # reloaded since: its episodes would be another low level's
            raise HttpError(409, "policy_changed", f"the served low level is now {policy.name!r}, not the "
                            f"{rec.spec['policy']!r} this evaluation was made with; ask for it again", None)
        return policy

    @staticmethod
    def _result(engine: Any, i: int, index: int, seed: int, first: int) -> dict[str, Any]:
        """Row ``i`` of the engine, the evaluation's episode ``index``."""
        s = engine.state
        reached = int(s.reached[i])
        return {"index": index, "seed": seed, "success": bool(s.success[i]), "detections": int(s.detections[i]),
                "steps": int(s.t[i]), "first_detection_step": first if first >= 0 else None,
                "hideout": reached if reached >= 0 else None}

    # ------------------------------------------------------------------ reads
    def get(self, eid: str) -> EvaluationRecord:
        check_hex_id(eid, "evaluation_id")
        rec = self.rows.get(eid)
        if rec is None:
            raise not_found("evaluation", eid)
        return rec

    async def wait(self, rec: EvaluationRecord, wait_s: float) -> EvaluationRecord:
        """``rec`` once done (or failed), or as it stands after ``wait_s`` seconds."""
        deadline = time.monotonic() + wait_s
        while rec.status == "running" and time.monotonic() < deadline:
            with self._lock:
                mine = self._playing.get(rec.evaluation_id)
            if mine is not None:
                await asyncio.wait([asyncio.wrap_future(mine)], timeout=max(0.0, deadline - time.monotonic()))
            else:  # another worker plays it: its row tells
                await asyncio.sleep(min(0.1, max(0.0, deadline - time.monotonic())))
            found = await run_in_threadpool(self.rows.get, rec.evaluation_id)
            if found is None:
                raise not_found("evaluation", rec.evaluation_id)
            rec = found
        return rec

    def delete(self, eid: str) -> None:
        """Forget an evaluation; one being played stops (here at once, elsewhere at its worker's next check)."""
        check_hex_id(eid, "evaluation_id")
        with self._lock:
            if eid in self._playing:
                self._dropped.add(eid)
        if not self.rows.delete(eid):
            raise not_found("evaluation", eid)

    def trail(self, eid: str, index: int) -> EvaluationTrail:
        """Episode ``index`` of an evaluation, played again alone from its seed: where everyone was at every step
        and every detection."""
        rec = self.get(eid)
        if not 0 <= index < rec.spec["episodes"]:
            raise invalid("bad_index", f"index must be from 0 to {rec.spec['episodes'] - 1}", "index")
        seed = rec.spec["first_seed"] + index
        engine, policy = self._episodes(rec, np.array([seed], dtype=np.int64))
        played = record(engine, policy)[0]
        return EvaluationTrail(evaluation_id=eid, index=index, seed=seed,
                               evader=[tuple(p) for p in played["evader"]],
                               pursuers=[[tuple(q) for q in step] for step in played["pursuers"]],
                               radii=played["radii"],
                               detections_at=played["detections_at"],
                               waypoints=[tuple(p) for p in played["waypoints"]],
                               success=bool(played["success"]), detections=int(played["detections"]),
                               steps=int(played["time"]))

    @staticmethod
    def describe(rec: EvaluationRecord) -> Evaluation:
        spec = rec.spec
        done = rec.status == "done"
        return Evaluation(
            evaluation_id=rec.evaluation_id, plan_id=rec.plan_id, domain=rec.domain, status=rec.status,
            episodes=spec["episodes"], episodes_done=len(rec.results), first_seed=spec["first_seed"],
            view=spec["view"], horizon=spec["horizon"], deterministic=spec["deterministic"], policy=spec["policy"],
            costmap_id=spec["costmap_id"], costmap_version=spec["costmap_version"],
            start=tuple(spec["start"]), hideouts=[tuple(h) for h in spec["hideouts"]],
            waypoints=[tuple(w) for w in spec["waypoints"]], created_at=rec.created_at, updated_at=rec.updated_at,
            elapsed_s=rec.elapsed_s, error=rec.error, summary=summarize(rec.results, spec) if done else None,
            results=[EvaluatedEpisode(**r) for r in rec.results] if done else None)

    def close(self) -> None:
        """At shutdown: stop playing, and mark what was being played failed, so that the next request for it plays
        it again at once instead of waiting for it to go stale."""
        with self._lock:
            playing = list(self._playing)
            self._dropped.update(playing)
        self._pool.shutdown(wait=True, cancel_futures=True)
        for eid in playing:
            rec = self.rows.get(eid)
            if rec is not None and rec.owner == self.owner:
                self.rows.update(replace(rec, status="failed", error="the worker playing it stopped",
                                                     updated_at=stamp(datetime.now(UTC))))
