"""Served episodes and acting: ``/v1/episodes`` (create, read, step, end) and ``POST /v1/policy/act``.

The server keeps an episode's waypoint bookkeeping; the client sends observations. A step is checked
(``Episodes.step``), then its row joins the step micro-batch if the policy is a network; ``Episodes.act_batch``
runs one actor pass per (domain, view) and commits every stepped episode's next state in one transaction, each
write a compare-and-swap on the step count it was read at.
"""

from __future__ import annotations

import asyncio
import functools
import json
import secrets
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any

import numpy as np
import torch

from models.trained_actor import policy_noise
from sim.envs import vector_to_polar

from .batching import MicroBatcher, groups, split_rows
from .config import Settings
from .errors import HttpError, error_body, invalid, not_found
from .fast_json import dumps_bytes
from .idempotency import Once, fingerprint
from .pages import one_page
from .planning import Planning
from .records import EpisodeRecord, Receipt
from .schemas.episode import Action, Episode, EpisodePage, EpisodeTrail
from .schemas.types import SEED_BITS
from .served_models import ServedDomain, ServedModels
from .store import Store
from .telemetry import Telemetry
from .validation import check_hex_id

NOISE_BLOCK = 256


@functools.lru_cache(maxsize=4096)  # 8 MB at most
def episode_noise(seed: int, block: int) -> np.ndarray:
    """The draws of steps [block, block + 1) x NOISE_BLOCK of the episode with this seed. One hash call of 256
    rows costs what one of a single row does (about 50 us of numpy call overhead); the rows are the same bits
    as ``policy_noise`` gives for each (seed, step) alone."""
    steps = np.arange(block * NOISE_BLOCK, (block + 1) * NOISE_BLOCK, dtype=np.uint64)
    return policy_noise(np.full(NOISE_BLOCK, seed, np.uint64), steps)


@dataclass
class EpisodeAdvance:
    """A served episode's next state, committed together with its micro-batch."""

    read_at: int  # its step count when it was read: the write applies only if nobody stepped it since
    next: EpisodeRecord
    position: tuple[float, float] | None = None  # where the evader was at the step read
    once: list[Once] = field(default_factory=list)  # the receipts to store with the step (its key, expected_step)


@dataclass
class StepJob:
    dom: ServedDomain  # as served when the request came: a reload in between does not change its policy
    view: str
    obs: np.ndarray  # (n, obs size) with the waypoint entries
    noise: np.ndarray | None = None  # (n, 2) the actor's Gaussian draws; None: zeros, the deterministic action
    episodes: list[EpisodeAdvance] = field(default_factory=list)  # served steps: one per row (none for /act)


@dataclass
class StepOutcome:
    vectors: np.ndarray  # (n, 2) the policy's output, norm <= 1
    polar: np.ndarray  # (n, 2) speed, heading
    committed: list[bool] = field(default_factory=list)  # per episode row: False if its write lost to a
    # concurrent step (or the episode was ended meanwhile)


@dataclass
class PreparedSteps:
    """Served steps checked and turned into jobs (one per domain and view), and the entries refused on the way."""

    jobs: list[StepJob]
    rows: list[list[int]]  # per job: the entry each of its rows answers
    refused: dict[int, HttpError | Mismatch]


class KnownStates:
    """The last state of up to ``size`` episodes, as this process created, stepped or switched them (the oldest
    used goes first), so that a step can start from it instead of reading the store.

    It is safe because every step is a compare-and-swap on the step count and the path version: a copy that another
    process made stale (another replica stepped the episode, or ended it) makes the write fail, and that step is
    tried once more from a fresh read, as if it had come a moment later. A step that lost to another step of the
    same episode in this process (the same episode twice in one batch, or overlapping requests) is not retried: it
    gets the 409 it gets without copies. When overlapping steps all lose to another process, none of them lost to
    the others, and each is tried again from a fresh read, where one wins and the rest get their 409 (before, all
    got a 409 and none counted). ``_running`` counts the steps of each episode in progress here, and ``_wins`` the
    steps of it committed here while some were running."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._states: dict[str, EpisodeRecord] = {}
        self._running: dict[str, int] = {}
        self._wins: dict[str, int] = {}

    def get(self, eid: str) -> EpisodeRecord | None:
        return self._states.get(eid)

    def put(self, ep: EpisodeRecord) -> None:
        if self.size:
            self._states.pop(ep.episode_id, None)  # to the end: the most recently used
            self._states[ep.episode_id] = ep
            if len(self._states) > self.size:
                del self._states[next(iter(self._states))]

    def drop(self, eid: str) -> None:
        self._states.pop(eid, None)

    def begin(self, eids: list[str]) -> list[int]:
        """Steps of these episodes start here: the wins so far of each, to tell later whether one was beaten by a
        step of this process."""
        for e in eids:
            self._running[e] = self._running.get(e, 0) + 1
        return [self._wins.get(e, 0) for e in eids]

    def won(self, eid: str) -> None:
        self._wins[eid] = self._wins.get(eid, 0) + 1

    def beaten_here(self, eid: str, wins_before: int) -> bool:
        return self._wins.get(eid, 0) > wins_before

    def end(self, eids: list[str]) -> None:
        for e in eids:
            n = self._running[e] - 1
            if n:
                self._running[e] = n
            else:
                del self._running[e]
                self._wins.pop(e, None)


STALE = object()  # a step from a copy that the store no longer holds: try again from a fresh read


@dataclass(frozen=True)
class Mismatch:
    """A step whose ``expected_step`` is not its episode's step count (``steps``)."""

    steps: int


def step_mismatch(eid: str, expected: int, steps: int) -> HttpError:
    return HttpError(409, "step_mismatch", f"episode {eid!r} has taken {steps} steps, and this step expected "
                     f"{expected}: " + ("a step from that count counted already, but not with this observation, or "
                                        "its answer has expired (DRP_IDEMPOTENCY_TTL_S)" if steps > expected else
                                        "it has not got that far"), "expected_step")


def step_once(eid: str, expected: int, observation: list[float]) -> Once:
    """The receipt of a step that carried its ``expected_step``: unique per episode and step count."""
    return Once(f"episode {eid}", f"step {expected}", fingerprint(dumps_bytes(observation)))


def conflict(eid: str) -> HttpError:
    return HttpError(409, "episode_conflict", f"episode {eid!r} was stepped or ended by another request while this "
                     "step ran; this step did not count", None)


def check_observations(dom: ServedDomain, observations: list[list[float]], fields: list[str],
                       with_waypoint: bool = False) -> tuple[np.ndarray, list[int], dict[int, HttpError]]:
    """Each observation checked (its length, finite values), all at once: the good ones as one float32 array
    (n, size), their positions in ``observations``, and an error for each refused one, naming its field."""
    size = dom.reader.size_with_waypoint if with_waypoint else dom.reader.size
    refused = {k: invalid("bad_observation", f"{fields[k]} must have {size} values for {dom.config.name}"
                          f"{' with the waypoint' if with_waypoint else ''}, got {len(o)}", fields[k])
               for k, o in enumerate(observations) if len(o) != size}
    kept = [k for k in range(len(observations)) if k not in refused]
    arr = np.asarray([observations[k] for k in kept], dtype=np.float64).reshape(len(kept), size)
    finite = np.isfinite(arr).all(axis=1)
    if finite.all():  # the usual case, without the masks
        return arr.astype(np.float32), kept, refused
    for k, ok in zip(kept, finite, strict=True):
        if not ok:
            refused[k] = invalid("not_finite", f"{fields[k]} must be finite numbers", fields[k])
    return arr[finite].astype(np.float32), [k for k, ok in zip(kept, finite, strict=True) if ok], refused


def _action(vector: np.ndarray, polar: np.ndarray) -> Action:
    return Action(speed=float(polar[0]), heading=float(polar[1]), vector=(float(vector[0]), float(vector[1])))


def _step_answer(vector: np.ndarray, polar: np.ndarray, after: EpisodeRecord) -> dict[str, Any]:
    """A served step's answer as ``StepResponse``'s JSON, built as plain dicts: the step routes send it as it is,
    since validating (or even constructing) three models per step cost a fifth of a batched step's time. The
    routes' tests read every answer back through the schema."""
    return {"action": {"speed": float(polar[0]), "heading": float(polar[1]),
                       "vector": [float(vector[0]), float(vector[1])]},
            "waypoint_index": after.waypoint_index, "finished": after.finished, "step": after.steps}


def _entry(eid: str, answer: dict[str, Any] | HttpError) -> dict[str, Any]:
    """One entry of a batched step's answer, as ``EpisodeStepResult``'s JSON: its step, or its error."""
    if isinstance(answer, HttpError):
        return {"episode_id": eid, "status": answer.status, "step": None,
                **error_body(answer.code, answer.message, answer.field)}
    return {"episode_id": eid, "status": 200, "step": answer, "error": None}


def answer_json(answer: object) -> bytes:
    """The step routes' answers on the wire: compact, as pydantic writes them."""
    return dumps_bytes(answer)


class Episodes:
    def __init__(self, settings: Settings, store: Store, served: ServedModels, planning: Planning,
                 telemetry: Telemetry) -> None:
        self.store = store
        self.served = served
        self.planning = planning
        s = settings
        self.inline = s.step_batch_inline if s.step_batch_inline is not None else store.in_process
        self.batcher: MicroBatcher[StepJob, StepOutcome] = MicroBatcher(
            "step", self.act_batch, s.step_batch_size, s.step_batch_wait_ms, s.batching, telemetry.batch,
            inline=self.inline, thread_setup=functools.partial(torch.set_num_threads, s.torch_threads))
        # A step's read of its episode is batched too: every step request read in one loop iteration fetches its
        # episode in one store call (one round trip to PostgreSQL instead of one per request)
        self.reads: MicroBatcher[str, EpisodeRecord | None] = MicroBatcher(
            "episode_read", self._read_batch, s.step_batch_size, 0.0, s.batching, inline=self.inline)
        self.known = KnownStates(s.episode_cache)

    def act_batch(self, jobs: list[StepJob]) -> list[StepOutcome]:
        """One actor pass per (domain, view) in the batch, then every served episode's next state in one
        transaction; each job gets back the rows it sent."""
        results: list[StepOutcome] = [None] * len(jobs)  # type: ignore[list-item]  # every slot is filled below
        for (_, view), idx in groups((id(j.dom), j.view) for j in jobs).items():
            dom = jobs[idx[0]].dom
            acts = dom.policies[view].act_vectors(np.concatenate([jobs[k].obs for k in idx]),
                                          self._noise([jobs[k] for k in idx]))
            polar = vector_to_polar(acts, dom.config.evader_speed)
            sizes = [len(jobs[k].obs) for k in idx]
            for k, a, p in zip(idx, split_rows(acts, sizes), split_rows(polar, sizes), strict=True):
                results[k] = StepOutcome(a, p)
        writes = [e for j in jobs for e in j.episodes]
        if writes:
            # a step's receipts hold its answer, committed with the step (service.idempotency)
            receipts = [[o.receipt(200, answer_json(_step_answer(r.vectors[row], r.polar[row], e.next)))
                         for o in e.once] for r, j in zip(results, jobs, strict=True)
                        for row, e in enumerate(j.episodes)]
            done = iter(self.store.advance_episodes([(e.read_at, e.next) for e in writes],
                                                    positions=[e.position for e in writes],
                                                    receipts=receipts if any(receipts) else None))
            for r, j in zip(results, jobs, strict=True):
                r.committed = [next(done) for _ in j.episodes]
        return results

    @staticmethod
    def _noise(jobs: list[StepJob]) -> np.ndarray:
        if all(j.noise is None for j in jobs):
            return np.zeros((sum(len(j.obs) for j in jobs), 2), np.float32)
        return np.concatenate([np.zeros((len(j.obs), 2), np.float32) if j.noise is None else j.noise
                               for j in jobs])

    def create(self, domain: str, view: str, plan_id: str | None, waypoints: list[tuple[float, float]] | None,
               seed: int | None = None, deterministic: bool = False, once: Once | None = None) -> Episode | Receipt:
        """A new episode; with ``once``, its receipt (stored with it), or a duplicate's where that won first."""
        dom = self.served.domain(domain)
        if plan_id is not None:
            plan = self.planning.get(plan_id)
            if plan.domain != domain:
                raise invalid("plan_domain", f"plan {plan_id!r} is for {plan.domain!r}", "plan_id")
            path = [(float(x), float(y)) for x, y in plan.best.waypoints]
        else:
            assert waypoints is not None
            n = dom.config.num_waypoints
            if len(waypoints) != n:
                raise invalid("bad_waypoints", f"waypoints must have {n} points, got {len(waypoints)}", "waypoints")
            path = [(float(x), float(y)) for x, y in (dom.parse_point(p, f"waypoints.{i}")
                                                      for i, p in enumerate(waypoints))]
        ep = EpisodeRecord(episode_id=uuid.uuid4().hex, domain=domain, view=view, waypoints=path, waypoint_index=1,
                           finished=False, policy=dom.policies[view].name, steps=0,
                           seed=int(seed) if seed is not None else secrets.randbits(SEED_BITS),
                           deterministic=deterministic, created_at=datetime.now(UTC).isoformat())
        made = self.describe(ep)
        receipt = None if once is None else once.receipt(201, made.model_dump_json().encode(),
                                                         [("Location", f"/v1/episodes/{ep.episode_id}")])
        if not self.store.put_episode(ep, receipt):
            assert once is not None  # only a receipt can be refused
            return once.winner(self.store)
        self.known.put(ep)
        return made if receipt is None else receipt

    @staticmethod
    def describe(ep: EpisodeRecord) -> Episode:
        return Episode.model_validate({**ep.body(), "created_at": ep.created_at or None})

    def page(self, domain: str | None, limit: int, cursor: str | None) -> EpisodePage:
        """Newest first, ``limit`` at a time, optionally one domain's."""
        episodes, after = one_page(functools.partial(self.store.list_episodes, domain), limit, cursor,
                                   lambda e: (e.created_at, e.episode_id))
        return EpisodePage(items=[self.describe(e) for e in episodes], next_cursor=after)

    def switch_plan(self, eid: str, plan_id: str, waypoint_index: int | None = None) -> Episode:
        """Follow another plan from now on (a replanned one) without restarting: the steps, the seed and the noise
        stream go on; the waypoint bookkeeping starts on the new path. A step that read the episode before the
        switch does not write after it (compare-and-swap on the path version), and vice versa: 409 then."""
        ep = self.get(eid)
        plan = self.planning.get(plan_id)
        if plan.domain != ep.domain:
            raise invalid("plan_domain", f"plan {plan_id!r} is for {plan.domain!r}, the episode for {ep.domain!r}",
                          "plan_id")
        path = [(float(x), float(y)) for x, y in plan.best.waypoints]
        k = 1 if waypoint_index is None else waypoint_index
        if not 1 <= k < len(path):
            raise invalid("invalid_request", f"waypoint_index must lie in 1..{len(path) - 1}", "waypoint_index")
        after = replace(ep, waypoints=path, waypoint_index=k, finished=False, path_version=ep.path_version + 1)
        if not self.store.advance_episodes([(ep.steps, after)], [ep.path_version])[0]:
            self.known.drop(eid)
            raise HttpError(409, "episode_conflict", f"episode {eid!r} was stepped, switched or ended by another "
                            "request meanwhile; the switch did not happen", None)
        self.known.put(after)
        return self.describe(after)

    def _read_batch(self, ids: list[str]) -> list[EpisodeRecord | None]:
        found = self.store.get_episodes(ids)
        return [found.get(i) for i in ids]

    def get(self, eid: str) -> EpisodeRecord:
        check_hex_id(eid, "episode_id")
        ep = self.store.get_episode(eid)
        if ep is None:
            raise not_found("episode", eid)
        return ep

    def trail(self, eid: str, after: int = -1) -> EpisodeTrail:
        """``GET /v1/episodes/{id}/trail``: the episode's state and where its evader was at each step."""
        ep = self.get(eid)
        return EpisodeTrail(episode=self.describe(ep), first_step=after + 1,
                            positions=self.store.episode_positions(eid, after))

    def end(self, eid: str) -> bool:
        self.known.drop(eid)
        return self.store.delete_episode(eid)

    def _prepare(self, ids: list[str], episodes: list[EpisodeRecord | None], observations: list[list[float]],
                 fields: list[str], expected: list[int | None], once: list[Once | None]) -> PreparedSteps:
        """Served steps as jobs: each observation checked, its waypoint entries added, its episode's next state
        worked out (the engine's bookkeeping), for all rows of a domain and view at once. ``None`` episodes (not
        found) and bad observations are refused, each with its own error."""
        refused: dict[int, HttpError | Mismatch] = {}
        by_key: dict[tuple[str, str], list[int]] = {}
        for k, ep in enumerate(episodes):
            if ep is None:
                refused[k] = not_found("episode", ids[k])
            elif expected[k] is not None and ep.steps != expected[k]:
                refused[k] = Mismatch(ep.steps)
            else:
                by_key.setdefault((ep.domain, ep.view), []).append(k)
        jobs, rows = [], []
        for (domain, view), idx in by_key.items():
            dom = self.served.domain(domain)
            obs, good, bad = check_observations(dom, [observations[k] for k in idx], [fields[k] for k in idx])
            refused.update({idx[j]: err for j, err in bad.items()})
            idx = [idx[j] for j in good]
            if not idx:
                continue
            eps = [episodes[k] for k in idx]
            heading = np.array([ep.waypoints[ep.waypoint_index] for ep in eps], dtype=np.float64)  # type: ignore[union-attr]
            last = np.array([ep.waypoints[-1] for ep in eps], dtype=np.float64)  # type: ignore[union-attr]
            pos = dom.reader.position(obs)
            # This observation still shows the waypoint it reaches; the next one shows the next (as the engine).
            reached = np.hypot(*(pos - heading).T) <= dom.config.reward.waypoint_threshold
            finished = np.hypot(*(pos - last).T) <= dom.config.reach_radius
            advances, noise = [], np.zeros((len(idx), 2), np.float32)
            for j, ep in enumerate(eps):
                assert ep is not None
                step, k = ep.steps, ep.waypoint_index
                nxt = min(k + 1, len(ep.waypoints) - 1) if step > 0 and reached[j] else k
                after = ep.with_state(step + 1, nxt, finished[j], ep.path_version)
                k_in = idx[j]
                receipts = [o for o in (once[k_in], None if expected[k_in] is None else
                                        step_once(ep.episode_id, step, observations[k_in])) if o is not None]
                advances.append(EpisodeAdvance(step, after, (float(pos[j, 0]), float(pos[j, 1])), receipts))
                if not ep.deterministic:
                    noise[j] = episode_noise(ep.seed, step // NOISE_BLOCK)[step % NOISE_BLOCK]
            jobs.append(StepJob(dom, view, dom.reader.with_waypoint(obs, heading), noise, advances))
            rows.append(idx)
        return PreparedSteps(jobs, rows, refused)

    async def _run(self, ids: list[str], episodes: list[EpisodeRecord | None], observations: list[list[float]],
                   fields: list[str], from_copy: list[bool], expected: list[int | None],
                   once: list[Once | None]) -> list[dict[str, Any] | HttpError | object]:
        """Served steps of these episodes as read (from the store, or this process's copy where ``from_copy``):
        per entry its answer, its error, a ``Mismatch`` of its ``expected_step``, or ``STALE`` (a copy the store
        no longer holds)."""
        prepared = self._prepare(ids, episodes, observations, fields, expected, once)
        answers: dict[int, dict[str, Any] | HttpError | object] = dict(prepared.refused)
        wins_before = self.known.begin(ids)
        try:
            jobs = prepared.jobs  # one job (the single-step route) is awaited as is: a task per request measurably
            # slowed single steps (wrk on SQLite), more than the store read the copies save
            outcomes = [await self._act(jobs[0])] if len(jobs) == 1 else await asyncio.gather(*map(self._act, jobs))
            lost = []
            for job, idx, res in zip(prepared.jobs, prepared.rows, outcomes, strict=True):
                for row, (k, advance) in enumerate(zip(idx, job.episodes, strict=True)):
                    if res.committed[row]:  # committed before the answer leaves, or not at all
                        self.known.won(ids[k])
                        self.known.put(advance.next)
                        answers[k] = _step_answer(res.vectors[row], res.polar[row], advance.next)
                    else:
                        lost.append(k)
            for k in lost:  # after every win of the batch is counted, wherever it came in the batch
                if self.known.beaten_here(ids[k], wins_before[k]):
                    answers[k] = conflict(ids[k])  # the copy now holds the winner's state: kept
                else:  # beaten elsewhere (or the episode ended): the copy is stale
                    self.known.drop(ids[k])
                    answers[k] = STALE if from_copy[k] else conflict(ids[k])
        finally:
            self.known.end(ids)
        return [answers[k] for k in range(len(ids))]

    async def step(self, eid: str, observation: list[float], expected_step: int | None = None,
                   once: Once | None = None) -> dict[str, Any] | Receipt:
        """``POST /v1/episodes/{id}/step``: ``StepResponse``'s JSON (see ``_step_answer``), or the stored answer of
        this key or this ``expected_step`` (``service.idempotency``)."""
        check_hex_id(eid, "episode_id")
        if once is not None:
            stored = await self._receipts(once.scope, [once.key])
            if once.key in stored:
                return once.check(stored[once.key])
        answer, = await self._steps([eid], [observation], ["observation"], self._read_batched, [expected_step],
                                    [once])
        if isinstance(answer, HttpError):
            raise answer
        return answer

    async def step_many(self, steps: list[tuple[str, list[float]]], fields: list[str] | None = None,
                        expected: list[int | None] | None = None, key: str | None = None) -> list[dict[str, Any]]:
        """``POST /v1/episodes/step``: many episodes' steps in one call, each checked and committed as a step of its
        own would be (one store read for all, one micro-batch: one actor pass and one transaction), each entry
        with its own answer or error (``fields``: how each entry's observation is named in its error). With an
        Idempotency-Key, entry i's answer is stored under "key#i" with its step: a retry replays the entries that
        counted and steps the others."""
        ids = [eid for eid, _ in steps]
        fields = fields or [f"steps.{k}.observation" for k in range(len(steps))]
        expected = expected or [None] * len(steps)
        once: list[Once | None] = [None] * len(steps)
        replayed: dict[int, dict[str, Any]] = {}
        if key is not None:
            scope = "POST /v1/episodes/step"
            once = [Once(scope, f"{key}#{k}", fingerprint(eid, dumps_bytes(obs))) for k, (eid, obs) in enumerate(steps)]
            stored = await self._receipts(scope, [o.key for o in once if o is not None])
            for k, o in enumerate(once):
                if o is not None and o.key in stored:
                    replayed[k] = json.loads(o.check(stored[o.key]).body)
        todo = [k for k in range(len(steps)) if k not in replayed]
        answers = dict(replayed)
        ran = await self._steps([ids[k] for k in todo], [steps[k][1] for k in todo], [fields[k] for k in todo],
                                self._read_many, [expected[k] for k in todo], [once[k] for k in todo])
        for k, answer in zip(todo, ran, strict=True):
            answers[k] = json.loads(answer.body) if isinstance(answer, Receipt) else answer  # type: ignore[assignment]
        return [_entry(eid, answers[k]) for k, eid in enumerate(ids)]  # type: ignore[arg-type]

    async def _receipts(self, scope: str, keys: list[str]) -> dict[str, Receipt]:
        if not keys:
            return {}
        if self.inline:
            return self.store.get_receipts(scope, keys)
        return await asyncio.to_thread(self.store.get_receipts, scope, keys)

    async def _steps(self, ids: list[str], observations: list[list[float]], fields: list[str],
                     read: Callable[[list[str]], Awaitable[dict[str, EpisodeRecord]]],
                     expected: list[int | None], once: list[Once | None]) -> list[dict[str, Any] | HttpError | Receipt]:
        """Served steps, each from this process's copy of its episode where it has one, else as ``read`` (ids ->
        the records found) gives it; an entry whose copy was stale (or, with ``expected_step``, behind) is stepped
        once more from a fresh read, as if it had come a moment later. Per entry its answer, its error, or the
        stored answer of a step that counted already (its ``expected_step`` passed)."""
        copies = [self.known.get(eid) for eid in ids]
        found = await read([eid for eid, c in zip(ids, copies, strict=True) if c is None])
        answers = await self._run(ids, [c or found.get(eid) for eid, c in zip(ids, copies, strict=True)],
                                  observations, fields, [c is not None for c in copies], expected, once)
        stale = [k for k, a in enumerate(answers) if a is STALE or (isinstance(a, Mismatch) and copies[k] is not None)]
        if stale:
            found = await read([ids[k] for k in stale])
            again = await self._run([ids[k] for k in stale], [found.get(ids[k]) for k in stale],
                                    [observations[k] for k in stale], [fields[k] for k in stale], [False] * len(stale),
                                    [expected[k] for k in stale], [once[k] for k in stale])
            for k, a in zip(stale, again, strict=True):
                answers[k] = a
        for k, a in enumerate(answers):
            if isinstance(a, Mismatch):  # the episode is elsewhere than this step expected: a repeat, or a 409
                want = expected[k]
                assert want is not None
                mine = step_once(ids[k], want, observations[k])
                stored = (await self._receipts(mine.scope, [mine.key])).get(mine.key) if a.steps > want else None
                answers[k] = stored if stored is not None and stored.fingerprint == mine.fingerprint else \
                    step_mismatch(ids[k], want, a.steps)
        return answers  # type: ignore[return-value]  # no STALE is left

    async def _read_batched(self, ids: list[str]) -> dict[str, EpisodeRecord]:
        """The single-step route's read (of its one episode, or none): through the read batcher, so the reads of
        every step request parsed in one event-loop iteration are one store call."""
        found = {}
        for eid in ids:
            ep = await self.reads.submit(eid)
            if ep is not None:
                found[eid] = ep
        return found

    async def _read_many(self, ids: list[str]) -> dict[str, EpisodeRecord]:
        """One store call for all; off the event loop where it is a network round trip (PostgreSQL)."""
        if not ids:
            return {}
        return self.store.get_episodes(ids) if self.inline else await asyncio.to_thread(self.store.get_episodes, ids)

    async def _act(self, job: StepJob) -> StepOutcome:
        """A learned policy's rows join the step micro-batch; a scripted one costs microseconds, less than the
        trip through the batcher."""
        policy = job.dom.policies[job.view]
        if policy.batched:
            return await self.batcher.submit(job)
        return self.act_batch([job])[0]

    async def act(self, domain: str, view: str, observations: list[list[float]], seeds: list[int] | None = None,
                  steps: list[int] | None = None) -> list[Action]:
        dom = self.served.domain(domain)
        fields = [f"observations.{i}" for i in range(len(observations))]
        arrs, _, refused = check_observations(dom, observations, fields, with_waypoint=True)
        if refused:
            raise refused[min(refused)]  # the first bad observation, as when they were checked one by one
        noise = None
        if seeds is not None:
            assert steps is not None  # the schema asks for both
            noise = policy_noise(np.asarray(seeds, np.uint64), np.asarray(steps, np.uint64))
        res = await self._act(StepJob(dom, view, arrs, noise))
        return [_action(v, p) for v, p in zip(res.vectors, res.polar, strict=True)]
