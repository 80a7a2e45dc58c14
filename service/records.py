"""What the store keeps, as typed records: costmaps (with and without their grid), plans, episodes, purge counts.

``service.store`` reads and writes these and nothing looser; the resource modules (``costmaps``, ``planning``,
``episodes``) build them. Plans and episodes are stored as JSON documents whose layout is ``body()``: the same
keys as before the records existed, so a store file written by an older build still reads.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from .schemas.costmap import Zone
from .schemas.plan import Candidate


def costmap_etag(costmap_id: str, version: int) -> str:
    """The ETag of one version of a costmap (If-Match is parsed back by ``costmaps.Costmaps.update_costmap``)."""
    return f'"{costmap_id}-v{version}"'


def zone_etag(costmap_id: str, zone: Zone) -> str:
    """A zone's own ETag: a digest of its costmap's id and its body (not ``active``, which time changes). Zones
    never change in place, so it names one zone of one costmap; it can never equal a costmap's ETag."""
    body = zone.model_dump_json(exclude={"active"})
    return '"zone-' + hashlib.sha256(f"{costmap_id}\n{body}".encode()).hexdigest()[:20] + '"'


@dataclass
class Costmap:
    """A costmap with its grid. Mutable on purpose: a read-modify-write (``Store.update_costmap``) changes a copy's
    zones and returns it as what to store."""

    id: str
    domain: str
    grid: np.ndarray  # float64 (rows, cols), row 0 = top
    resolution: float
    version: int = 1
    source: str = "uploaded"
    zones: list[Zone] = field(default_factory=list)
    updated_at: datetime = field(default_factory=lambda: datetime.now(UTC))

    @property
    def etag(self) -> str:
        return costmap_etag(self.id, self.version)


@dataclass(frozen=True)
class CostmapSummary:
    """A costmap's row without its grid: what listing needs."""

    id: str
    domain: str
    version: int
    source: str
    resolution: float
    rows: int
    cols: int
    zones: list[Zone]
    updated_at: datetime

    @property
    def etag(self) -> str:
        return costmap_etag(self.id, self.version)


@dataclass(frozen=True, kw_only=True)
class PlanRecord:
    """A plan that found a valid path: what was asked, on which costmap version, who answered, and the paths."""

    plan_id: str
    domain: str
    request: dict[str, Any]  # the PlanRequest as JSON, kept as it was answered (replanning reads its hideouts)
    costmap_id: str
    costmap_version: int
    best: Candidate
    planner: str = "diffusion"
    reason: str | None = None
    seed: int | None = None  # None: a plan stored before seeds were kept
    candidate_paths: list[list[tuple[float, float]]] = field(default_factory=list)  # best first, for drawing
    created_at: str = ""  # ISO 8601; the store's column, not the body

    def body(self) -> dict[str, Any]:
        return {"request": self.request, "costmap_id": self.costmap_id, "costmap_version": self.costmap_version,
                "best": self.best.model_dump(mode="json"), "planner": self.planner, "reason": self.reason,
                "seed": self.seed, "candidate_paths": self.candidate_paths}

    @classmethod
    def from_body(cls, plan_id: str, domain: str, body: dict[str, Any], created_at: str = "") -> PlanRecord:
        return cls(plan_id=plan_id, domain=domain, request=body["request"], costmap_id=body["costmap_id"],
                   costmap_version=int(body["costmap_version"]), best=Candidate.model_validate(body["best"]),
                   planner=body.get("planner", "diffusion"), reason=body.get("reason"), seed=body.get("seed"),
                   candidate_paths=[[(float(x), float(y)) for x, y in p] for p in body.get("candidate_paths", [])],
                   created_at=created_at)


@dataclass(frozen=True, kw_only=True)
class EpisodeRecord:
    """A served episode's state between steps. The field order is the stored JSON's key order."""

    episode_id: str
    domain: str
    view: str
    waypoints: list[tuple[float, float]]
    waypoint_index: int
    finished: bool
    policy: str  # the served policy's name when the episode was created
    steps: int
    seed: int
    deterministic: bool
    created_at: str  # ISO 8601
    path_version: int = 0  # +1 at every switch to a new plan: a step read before a switch must not write after it

    def body(self) -> dict[str, Any]:
        # Written out: dataclasses.asdict deep-copies every waypoint tuple, about a tenth of a served step's CPU.
        return {"episode_id": self.episode_id, "domain": self.domain, "view": self.view,
                "waypoints": self.waypoints, "waypoint_index": self.waypoint_index, "finished": self.finished,
                "policy": self.policy, "steps": self.steps, "seed": self.seed, "deterministic": self.deterministic,
                "created_at": self.created_at, "path_version": self.path_version}

    @classmethod
    def from_body(cls, body: dict[str, Any]) -> EpisodeRecord:
        # Episodes stored before seeds existed have none: they replay with seed 0 and sampled actions, as then.
        return cls(episode_id=body["episode_id"], domain=body["domain"], view=body["view"],
                   waypoints=[(float(x), float(y)) for x, y in body["waypoints"]],
                   waypoint_index=int(body["waypoint_index"]), finished=bool(body["finished"]),
                   policy=body["policy"], steps=int(body["steps"]), seed=int(body.get("seed", 0)),
                   deterministic=bool(body.get("deterministic", False)), created_at=body.get("created_at", ""),
                   path_version=int(body.get("path_version", 0)))

    def with_state(self, steps: int, waypoint_index: int, finished: bool | int, path_version: int) -> EpisodeRecord:
        """This episode with a row's state columns (written out: dataclasses.replace costs several times more)."""
        return EpisodeRecord(episode_id=self.episode_id, domain=self.domain, view=self.view,
                             waypoints=self.waypoints, waypoint_index=int(waypoint_index), finished=bool(finished),
                             policy=self.policy, steps=int(steps), seed=self.seed, deterministic=self.deterministic,
                             created_at=self.created_at, path_version=int(path_version))


@dataclass(frozen=True)
class Purged:
    plans: int
    episodes: int


@dataclass(frozen=True)
class Receipt:
    """The answer to a write that asked to happen once (``service.idempotency``): stored in the write's own
    transaction, so the effect and the record of its answer exist together or not at all."""

    scope: str  # what the key is unique within: "POST /v1/plan", "POST /v1/episodes/{id}/step", "episode {id}", ...
    key: str  # the Idempotency-Key (or "step N" for a step that carried its expected_step)
    fingerprint: str  # sha256 of what the request asked (a retry must ask the same)
    status: int
    body: bytes
    headers: tuple[tuple[str, str], ...] = ()
    # read back from the store: an earlier request's answer, sent again (marked Idempotency-Replayed)
    replayed: bool = field(default=False, compare=False)


@dataclass(frozen=True, kw_only=True)
class ReportRecord:
    """A played episode reported against a hazard costmap, as the counts it adds: per pixel it crossed, the steps
    spent there and how many were detected (``models.hazard``'s units). Deleting it subtracts exactly these."""

    report_id: str
    source: str  # "trail", or "episode:<id>" (the stored trail of a served episode)
    steps: int
    detections: int
    pixels: list[tuple[int, int, int]]  # (flat pixel index, steps, detected steps), by pixel
    created_at: str  # ISO 8601

    def body(self) -> dict[str, Any]:
        return {"report_id": self.report_id, "source": self.source, "steps": self.steps,
                "detections": self.detections, "pixels": self.pixels, "created_at": self.created_at}

    @classmethod
    def from_body(cls, body: dict[str, Any]) -> ReportRecord:
        return cls(report_id=body["report_id"], source=body["source"], steps=int(body["steps"]),
                   detections=int(body["detections"]), pixels=[(int(a), int(b), int(c)) for a, b, c in body["pixels"]],
                   created_at=body["created_at"])


@dataclass(frozen=True)
class JobRow:
    """A job as the store keeps it (evaluations, fits): who runs it (``owner``, a worker's token; ``updated_at`` its
    last sign of life), its status, what it is about (``subject``: a plan, a world) and its JSON ``body``."""

    job_id: str
    subject: str
    status: str  # "running", then "done", "failed" or "cancelled"
    owner: str
    body: dict[str, Any]
    created_at: str
    updated_at: str


@dataclass(frozen=True, kw_only=True)
class EvaluationRecord:
    """Rollouts of a stored plan: what to play (``spec``: the plan's start, hideouts and path, the seeds, view,
    horizon and low level), who plays it (``owner``, a worker's token; ``updated_at`` its last sign of life), and
    every episode played so far (``results``). Self-contained: it replays without the plan, which retention may
    delete first."""

    evaluation_id: str
    plan_id: str
    domain: str
    status: str  # "running", "done" or "failed"
    owner: str
    spec: dict[str, Any]
    results: list[dict[str, Any]] = field(default_factory=list)
    elapsed_s: float = 0.0
    error: str | None = None
    created_at: str = ""  # ISO 8601 (the store's columns, not the body)
    updated_at: str = ""

    def body(self) -> dict[str, Any]:
        return {"domain": self.domain, "spec": self.spec, "results": self.results, "elapsed_s": self.elapsed_s,
                "error": self.error}

    def row(self) -> JobRow:
        return JobRow(self.evaluation_id, self.plan_id, self.status, self.owner, self.body(), self.created_at,
                      self.updated_at)

    @classmethod
    def from_job(cls, r: JobRow) -> EvaluationRecord:
        body = r.body
        return cls(evaluation_id=r.job_id, plan_id=r.subject, domain=body["domain"], status=r.status, owner=r.owner,
                   spec=body["spec"], results=body.get("results", []), elapsed_s=float(body.get("elapsed_s", 0.0)),
                   error=body.get("error"), created_at=r.created_at, updated_at=r.updated_at)


@dataclass(frozen=True, kw_only=True)
class FitRecord:
    """A fit of an uploaded world (``service.fit_jobs``): what to run (``spec``: the world's name and version, the
    budget, the stages, the fixed sizes), who runs it, and where it stands (``progress``: the stage, its progress in
    its own units, the ETA, the log's tail; ``bundle_version`` once published)."""

    fit_id: str
    world: str
    status: str  # "running", "done", "failed" or "cancelled"
    owner: str
    spec: dict[str, Any]
    progress: dict[str, Any] = field(default_factory=dict)
    bundle_version: str | None = None
    error: str | None = None
    created_at: str = ""
    updated_at: str = ""

    def row(self) -> JobRow:
        return JobRow(self.fit_id, self.world, self.status, self.owner,
                      {"spec": self.spec, "progress": self.progress, "bundle_version": self.bundle_version,
                       "error": self.error}, self.created_at, self.updated_at)

    @classmethod
    def from_job(cls, r: JobRow) -> FitRecord:
        return cls(fit_id=r.job_id, world=r.subject, status=r.status, owner=r.owner, spec=r.body["spec"],
                   progress=r.body.get("progress", {}), bundle_version=r.body.get("bundle_version"),
                   error=r.body.get("error"), created_at=r.created_at, updated_at=r.updated_at)


@dataclass(frozen=True)
class ArchiveRecord:
    """A stored folder (``service.archives``): an uploaded world with its rasters (kind ``world``) or a fitted bundle
    (kind ``bundle``), one immutable row per (kind, name, version); ``version`` is the archive's sha256."""

    kind: str
    name: str
    version: str
    archive: bytes
    info: dict[str, Any]
    created_at: str
