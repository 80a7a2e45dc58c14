"""Typed HTTP client of the planning service, sync and async, on httpx.

    from clients import PlannerClient
    with PlannerClient("http://127.0.0.1:8000", api_key=None) as c:
        plan = c.plan("prisoner_escape", start=(2300, 2200), hideouts=[(323, 1623), (376, 1190)], seed=0)
        ep = c.create_episode("prisoner_escape", plan_id=plan.plan_id)
        step = c.step(ep.episode_id, observation)

Responses are the service's own pydantic schemas (the only thing shared with it). 4xx answers raise
``ApiError`` (or a subclass by status) with the server's code, message and field; 503 and connection failures are
retried with backoff, a bounded number of times.
"""

from __future__ import annotations

import asyncio
import base64
import http.client
import io
import random
import time
import tomllib
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import quote

import httpx
import numpy as np
from pydantic import BaseModel

from service.schemas.costmap import CostmapInfo, ZoneIn, ZoneInfo
from service.schemas.domain import DomainInfo
from service.schemas.episode import (
    ActResponse,
    Episode,
    EpisodePage,
    EpisodePlanSwitch,
    EpisodeStepResult,
    EpisodeTrail,
    StepManyResponse,
    StepResponse,
)
from service.schemas.evaluation import FIRST_SEED, Evaluation, EvaluationTrail
from service.schemas.path import PathScore, PathScoreRequest
from service.schemas.plan import Plan, PlanPage, PlanRequest, PlanResponse
from service.schemas.report import ReportIn, ReportList, ReportsAnswer
from service.schemas.world_upload import Fit, World

from .errors import (
    api_error,
)
from .keepalive import KeepAliveConnection
from .streams import AsyncStepStream, StepStream
from .wire import step_body, step_many_body

M = TypeVar("M", bound=BaseModel)
_JSON = {"content-type": "application/json"}
Point = tuple[float, float]


def _raise_for(response: httpx.Response) -> None:
    if response.status_code < 400:
        return
    try:
        err = response.json()["error"]
        code, message, field = err.get("code", "error"), err.get("message", response.text), err.get("field")
    except (ValueError, KeyError, TypeError):
        code, message, field = "http_error", response.text[:500], None
    raise api_error(response.status_code, code, message, field)


StepEntry = tuple[str, Sequence[float] | np.ndarray]


def _plan_body(domain: str, start: Point, hideouts: Sequence[Point], num_samples: int | None,
               costmap_id: str | None, seed: int | None, return_candidates: bool, planner: str) -> dict[str, Any]:
    return PlanRequest(domain=domain, start=start, hideouts=list(hideouts), num_samples=num_samples,
                       costmap_id=costmap_id, seed=seed, return_candidates=return_candidates, planner=planner
                       ).model_dump(mode="json", exclude_none=True)


def _replan_body(domain: str, plan_id: str, position: Point, waypoint_index: int | None,
                 hideouts: Sequence[Point] | None, seed: int | None, planner: str) -> dict[str, Any]:
    return PlanRequest(domain=domain, start=position, from_plan_id=plan_id, waypoint_index=waypoint_index,
                       hideouts=list(hideouts) if hideouts is not None else None, seed=seed, planner=planner
                       ).model_dump(mode="json", exclude_none=True)


def _switch_body(plan_id: str, waypoint_index: int | None) -> dict[str, Any]:
    return EpisodePlanSwitch(plan_id=plan_id, waypoint_index=waypoint_index).model_dump(mode="json",
                                                                                        exclude_none=True)


def world_upload_body(world_file: Path) -> dict[str, Any]:
    """The JSON of ``POST /v1/worlds``: the world file's text and the rasters it names, base64, by file name."""
    text = world_file.read_text(encoding="utf-8")
    data = tomllib.loads(text)
    named = [data.get("visibility", {}).get("file"), data.get("obstacles", {}).get("mask")]
    named += [data.get(t, {}).get("geojson") for t in ("obstacles", "hideouts", "cameras", "visibility", "spawn")
              if isinstance(data.get(t), dict)]  # sim.domains.world_file.asset_names, without the simulator
    files = {Path(n).name: base64.b64encode((world_file.parent / n).read_bytes()).decode()
             for n in named if isinstance(n, str) and (world_file.parent / n).is_file()}
    return {"world": text, "files": files}


class _Base:
    def __init__(self, base_url: str, api_key: str | None, retries: int, backoff: float) -> None:
        self.base_url = base_url.rstrip("/")
        self.headers = {"X-API-Key": api_key} if api_key else {}
        self.retries = retries
        self.backoff = backoff

    def _settle(self, attempt: int, response: httpx.Response | None, error: Exception | None,
                method: str, keyed: bool = False) -> float | httpx.Response:
        """After one attempt: the delay before the next one, or the successful response; raises the transport error
        or the typed API error otherwise.

        Retried, while retries remain: a 503 (the service did nothing: its store or its connection slots were
        unavailable), after its ``Retry-After`` if that is longer than the backoff; and a transport error of a
        request that is idempotent: by its method, or by the ``Idempotency-Key`` every POST of this client carries
        (``keyed``: the service answers a repeat with the stored answer, and does nothing twice), or one that never
        left (the connection was refused). A keyed retry that meets the 409 of a concurrent step is its own first
        attempt still committing: retried too, it then finds that attempt's answer."""
        if attempt < self.retries and response is not None and response.status_code == 503:
            return max(self._backoff(attempt), _retry_after(response))
        if attempt < self.retries and error is not None and (method.upper() in IDEMPOTENT or keyed
                                                             or _never_sent(error)):
            return self._backoff(attempt)
        if 0 < attempt < self.retries and keyed and response is not None and response.status_code == 409 \
                and b"episode_conflict" in response.content:
            return self._backoff(attempt)
        if error is not None:
            raise error
        assert response is not None
        _raise_for(response)
        return response

    def _backoff(self, attempt: int) -> float:
        """Exponential, with full jitter (so that many clients refused together do not come back together)."""
        return self.backoff * 2**attempt * (0.5 + random.random() / 2)


IDEMPOTENT = frozenset({"GET", "HEAD", "OPTIONS", "PUT", "DELETE"})  # RFC 9110 §9.2.2


def _key_for(method: str, kw: dict[str, Any]) -> bool:
    """A POST gets an Idempotency-Key (the same on every retry of this call) unless the caller set one; says
    whether the request now carries a key."""
    if method.upper() != "POST":
        return False
    headers = dict(kw.get("headers") or {})
    headers.setdefault("Idempotency-Key", uuid.uuid4().hex)
    kw["headers"] = headers
    return True


def _never_sent(error: Exception) -> bool:
    """A transport error raised before the request was written: the server cannot have acted on it."""
    return isinstance(error, httpx.ConnectError | httpx.ConnectTimeout)


def _retry_after(response: httpx.Response) -> float:
    """The 503's Retry-After in seconds (delta-seconds form; a date or garbage counts as none), at most 60."""
    try:
        return min(max(float(response.headers.get("retry-after", "0")), 0.0), 60.0)
    except ValueError:
        return 0.0


class PlannerClient(_Base):
    def __init__(self, base_url: str = "http://127.0.0.1:8000", api_key: str | None = None, timeout: float = 30.0,
                 retries: int = 3, backoff: float = 0.2, transport: httpx.BaseTransport | None = None) -> None:
        super().__init__(base_url, api_key, retries, backoff)
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout, headers=self.headers, transport=transport)
        # the stepping calls on a lighter connection (clients.keepalive), unless a custom transport is to be used
        self._fast = KeepAliveConnection(self.base_url, self.headers, timeout) if transport is None else None

    def __enter__(self) -> PlannerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()
        if self._fast is not None:
            self._fast.close()

    def _post_json(self, path: str, body: bytes) -> httpx.Response:
        """A POST of a JSON body on the keep-alive connection, with the same retries and errors as ``_request``."""
        if self._fast is None:
            return self._request("POST", path, content=body, headers=_JSON)
        key = {"Idempotency-Key": uuid.uuid4().hex}  # one key for every attempt of this call
        for attempt in range(self.retries + 1):
            response, error = None, None
            try:
                status, data = self._fast.post(path, body, key)
                response = httpx.Response(status, content=data)
            except ConnectionRefusedError as exc:  # nothing was sent: as httpx's ConnectError
                error = httpx.ConnectError(f"{type(exc).__name__}: {exc}")
            except (OSError, http.client.HTTPException) as exc:
                error = httpx.TransportError(f"{type(exc).__name__}: {exc}")
            outcome = self._settle(attempt, response, error, "POST", keyed=True)
            if isinstance(outcome, httpx.Response):
                return outcome
            time.sleep(outcome)
        raise AssertionError("unreachable")

    def _request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        keyed = _key_for(method, kw)
        for attempt in range(self.retries + 1):
            response, error = None, None
            try:
                response = self._http.request(method, path, **kw)
            except httpx.TransportError as exc:
                error = exc
            outcome = self._settle(attempt, response, error, method, keyed)
            if isinstance(outcome, httpx.Response):
                return outcome
            time.sleep(outcome)
        raise AssertionError("unreachable")

    def _get(self, model: type[M], method: str, path: str, **kw: Any) -> M:
        return model.model_validate(self._request(method, path, **kw).json())

    # ------------------------------------------------------------------ routes
    def health(self) -> dict[str, Any]:
        return self._request("GET", "/healthz").json()

    def ready(self) -> dict[str, Any]:
        return self._request("GET", "/readyz").json()

    def models(self) -> list[dict[str, Any]]:
        return self._request("GET", "/v1/models").json()

    def plan(self, domain: str, start: Point, hideouts: Sequence[Point], num_samples: int | None = None,
             costmap_id: str | None = None, seed: int | None = None, return_candidates: bool = False,
             planner: str = "auto") -> PlanResponse:
        """``planner``: auto (the service picks, and says which in the answer's ``planner``), diffusion, classical
        (``fallback``, its old name, still works)."""
        body = _plan_body(domain, start, hideouts, num_samples, costmap_id, seed, return_candidates, planner)
        return self._get(PlanResponse, "POST", "/v1/plan", json=body)

    def domains(self) -> list[DomainInfo]:
        """Every served world: extent, frame, obstacles, cameras, hideouts, spawn, pursuers, models."""
        return [DomainInfo.model_validate(d) for d in self._request("GET", "/v1/domains").json()]

    def domain(self, name: str) -> DomainInfo:
        return self._get(DomainInfo, "GET", f"/v1/domains/{_segment(name)}")

    def reload_domain(self, name: str) -> DomainInfo:
        """Serve a refitted bundle's files without a restart (needs the API key when one is set)."""
        return self._get(DomainInfo, "POST", f"/v1/domains/{_segment(name)}/reload")

    def score_path(self, domain: str, waypoints: Sequence[Point], costmap_id: str | None = None) -> PathScore:
        """Any path scored as plans are: valid or its first violation, cost per segment, zones crossed."""
        body = PathScoreRequest(domain=domain, waypoints=list(waypoints), costmap_id=costmap_id)
        return self._get(PathScore, "POST", "/v1/paths/score", json=body.model_dump(mode="json"))

    def get_plan(self, plan_id: str) -> Plan:
        """A stored plan: the request, who answered, the seed, the chosen path and the best-ranked others."""
        return self._get(Plan, "GET", f"/v1/plans/{_segment(plan_id)}")

    def plans(self, domain: str | None = None, limit: int = 20, cursor: str | None = None) -> PlanPage:
        """One page of the stored plans, newest first; pass the page's ``next_cursor`` for the next."""
        return self._get(PlanPage, "GET", "/v1/plans", params=_page(domain, limit, cursor))

    def all_plans(self, domain: str | None = None, limit: int = 100) -> Iterator[Plan]:
        """Every stored plan, newest first, a page at a time."""
        return _walk(lambda cursor: self.plans(domain, limit, cursor))

    def costmaps(self) -> list[CostmapInfo]:
        return [CostmapInfo.model_validate(c) for c in self._request("GET", "/v1/costmaps").json()]

    def costmap(self, costmap_id: str) -> CostmapInfo:
        return self._get(CostmapInfo, "GET", f"/v1/costmaps/{_segment(costmap_id)}")

    def upload_grid(self, costmap_id: str, domain: str, grid: np.ndarray | bytes, content_type: str | None = None,
                    resolution: float | None = None, if_match: str | None = None) -> CostmapInfo:
        """Create a costmap or replace its grid (zones kept): an array (row 0 = the map's north edge, values in
        [0, 1]) is sent as .npy; bytes are sent as they are, PNG unless ``content_type`` says otherwise."""
        if isinstance(grid, np.ndarray):
            buf = io.BytesIO()
            np.save(buf, np.asarray(grid, dtype=np.float64), allow_pickle=False)
            body, kind = buf.getvalue(), "application/octet-stream"
        else:
            body, kind = grid, content_type or "image/png"
        params: dict[str, Any] = {"domain": domain, **({"resolution": resolution} if resolution else {})}
        return self._get(CostmapInfo, "PUT", f"/v1/costmaps/{_segment(costmap_id)}", content=body, params=params,
                         headers={"Content-Type": kind, **_if_match(if_match)})

    def copy_costmap(self, costmap_id: str, new_id: str | None = None) -> CostmapInfo:
        """A scratch copy with the zones (id ``<id>-copy-<8 hex>`` unless ``new_id``), to try zones on."""
        return self._get(CostmapInfo, "POST", f"/v1/costmaps/{_segment(costmap_id)}/copy",
                         json={"id": new_id} if new_id else None)

    def delete_costmap(self, costmap_id: str, if_match: str | None = None) -> None:
        """Not a domain's default (409)."""
        self._request("DELETE", f"/v1/costmaps/{_segment(costmap_id)}", headers=_if_match(if_match))

    def map_image(self, domain: str, size: int = 1024) -> bytes:
        """The world's terrain as a PNG, north up, ``size`` pixels along its longer side."""
        return self._request("GET", f"/v1/domains/{_segment(domain)}/map.png", params={"size": size}).content

    def heat_image(self, costmap_id: str) -> bytes:
        """The effective costmap as a see-through RGBA PNG, one pixel per grid pixel."""
        return self._request("GET", f"/v1/costmaps/{_segment(costmap_id)}/heat.png").content

    def image(self, costmap_id: str, plan_id: str | None = None) -> bytes:
        """The costmap as a PNG, with a plan drawn on it when ``plan_id`` is given."""
        params = {"plan_id": plan_id} if plan_id else None
        return self._request("GET", f"/v1/costmaps/{_segment(costmap_id)}/image.png", params=params).content

    def put_zones(self, costmap_id: str, zones: Sequence[ZoneIn | dict[str, Any]],
                  if_match: str | None = None) -> CostmapInfo:
        body = {"zones": [ZoneIn.model_validate(z).model_dump(mode="json", exclude_none=True) for z in zones]}
        return self._get(CostmapInfo, "PUT", f"/v1/costmaps/{_segment(costmap_id)}/zones", json=body,
                         headers=_if_match(if_match))

    def add_zone(self, costmap_id: str, zone: ZoneIn | dict[str, Any], if_match: str | None = None) -> CostmapInfo:
        body = ZoneIn.model_validate(zone).model_dump(mode="json", exclude_none=True)
        return self._get(CostmapInfo, "POST", f"/v1/costmaps/{_segment(costmap_id)}/zones", json=body,
                         headers=_if_match(if_match))

    def get_zone(self, costmap_id: str, zone_id: str) -> ZoneInfo:
        return self._get(ZoneInfo, "GET", f"/v1/costmaps/{_segment(costmap_id)}/zones/{_segment(zone_id)}")

    def delete_zone(self, costmap_id: str, zone_id: str, if_match: str | None = None) -> CostmapInfo:
        """Remove one zone; ``if_match`` is the zone's own ETag (``ZoneInfo.etag``), not the costmap's."""
        return self._get(CostmapInfo, "DELETE", f"/v1/costmaps/{_segment(costmap_id)}/zones/{_segment(zone_id)}",
                         headers=_if_match(if_match))

    def report(self, costmap_id: str, reports: Sequence[ReportIn | dict[str, Any]],
               if_match: str | None = None) -> ReportsAnswer:
        """Report played episodes to a hazard costmap: each ``{"id", "trail", "detected"}`` or ``{"id",
        "episode_id", "detected"}``. Counted once by id (a retry's ids come back in ``already``)."""
        body = {"reports": [r.model_dump(mode="json", exclude_none=True) if isinstance(r, ReportIn) else dict(r)
                            for r in reports]}
        return self._get(ReportsAnswer, "POST", f"/v1/costmaps/{_segment(costmap_id)}/reports", json=body,
                         headers=_if_match(if_match))

    def reports(self, costmap_id: str) -> ReportList:
        return self._get(ReportList, "GET", f"/v1/costmaps/{_segment(costmap_id)}/reports")

    def delete_report(self, costmap_id: str, report_id: str, if_match: str | None = None) -> CostmapInfo:
        """Remove a report: exactly its counts are taken away."""
        return self._get(CostmapInfo, "DELETE",
                         f"/v1/costmaps/{_segment(costmap_id)}/reports/{_segment(report_id)}",
                         headers=_if_match(if_match))

    def evaluate(self, plan_id: str, episodes: int = 100, first_seed: int = FIRST_SEED, view: str = "global",
                 horizon: int | None = None, deterministic: bool = False, wait: bool = True,
                 poll_s: float = 20.0) -> Evaluation:
        """Play a stored plan in ``episodes`` simulated episodes on the server; with ``wait`` (the default) until
        done, polling at most ``poll_s`` per request. Asked again with the same settings, the service answers from
        the evaluation it already played."""
        body: dict[str, Any] = {"episodes": episodes, "first_seed": first_seed, "view": view,
                                "deterministic": deterministic, "wait_s": poll_s if wait else 0.0}
        if horizon is not None:
            body["horizon"] = horizon
        made = self._get(Evaluation, "POST", f"/v1/plans/{_segment(plan_id)}/evaluations", json=body)
        while wait and made.status == "running":  # long polls: the server answers as soon as it is done
            made = self.evaluation(made.evaluation_id, wait_s=max(poll_s, 1.0))
        return made

    def evaluation(self, evaluation_id: str, wait_s: float = 0.0) -> Evaluation:
        """An evaluation as it stands (its progress in ``episodes_done``), after waiting up to ``wait_s`` for it
        to finish."""
        return self._get(Evaluation, "GET", f"/v1/evaluations/{_segment(evaluation_id)}", params={"wait_s": wait_s})

    def evaluation_trail(self, evaluation_id: str, index: int) -> EvaluationTrail:
        """Episode ``index`` of an evaluation, replayed: everyone's positions at every step and each detection."""
        return self._get(EvaluationTrail, "GET", f"/v1/evaluations/{_segment(evaluation_id)}/episodes/{int(index)}")

    def delete_evaluation(self, evaluation_id: str) -> None:
        """Cancel a running evaluation, or forget a finished one."""
        self._request("DELETE", f"/v1/evaluations/{_segment(evaluation_id)}")

    def upload_world(self, world_file: str | Path) -> World:
        """Upload a world file and the rasters it names (read beside it); the service checks them as
        ``python -m models.fit`` does (a ``ApiError`` 422 names each problem's key and line in ``problems``) and
        stores them: the same files again are the same version."""
        return self._get(World, "POST", "/v1/worlds", json=world_upload_body(Path(world_file)))

    def worlds(self) -> list[World]:
        """Every uploaded world, in its newest version."""
        return [World.model_validate(w) for w in self._request("GET", "/v1/worlds").json()]

    def fits(self, world: str | None = None) -> list[Fit]:
        """The newest fits (of one world)."""
        return [Fit.model_validate(f) for f in self._request("GET", "/v1/fits",
                                                             params={"world": world} if world else None).json()]

    def world(self, name: str, version: str | None = None) -> World:
        return self._get(World, "GET", f"/v1/worlds/{_segment(name)}",
                         params={"version": version} if version else None)

    def fit(self, world: str, budget_minutes: float = 45.0, stages: Sequence[str] | None = None,
            plan: dict[str, Any] | None = None, version: str | None = None, wait: bool = False,
            poll_s: float = 10.0) -> Fit:
        """Start fitting the hierarchy to an uploaded world (or find the same fit, running or done); with ``wait``
        poll until it ends. Once done, every replica serves it under the world's name."""
        body: dict[str, Any] = {"world": world, "budget_minutes": budget_minutes, "plan": plan or {}}
        if stages is not None:
            body["stages"] = list(stages)
        if version is not None:
            body["version"] = version
        made = self._get(Fit, "POST", "/v1/fits", json=body)
        while wait and made.status == "running":
            time.sleep(poll_s)
            made = self.fit_status(made.fit_id)
        return made

    def fit_status(self, fit_id: str) -> Fit:
        """A fit as it stands: its stage, the running step's progress and unit, the ETA, the log's tail."""
        return self._get(Fit, "GET", f"/v1/fits/{_segment(fit_id)}")

    def cancel_fit(self, fit_id: str) -> None:
        """Cancel a running fit, or forget a finished one (its bundle stays served)."""
        self._request("DELETE", f"/v1/fits/{_segment(fit_id)}")

    def create_episode(self, domain: str, view: str = "global", plan_id: str | None = None,
                       waypoints: Sequence[Point] | None = None, seed: int | None = None,
                       deterministic: bool = False) -> Episode:
        body = _episode_body(domain, view, plan_id, waypoints, seed, deterministic)
        return self._get(Episode, "POST", "/v1/episodes", json=body)

    def replan(self, domain: str, plan_id: str, position: Point, waypoint_index: int | None = None,
               hideouts: Sequence[Point] | None = None, seed: int | None = None,
               planner: str = "auto") -> PlanResponse:
        """A plan that goes on from ``position`` against the latest costmap, with the old path's rest scored too."""
        return self._get(PlanResponse, "POST", "/v1/plan",
                         json=_replan_body(domain, plan_id, position, waypoint_index, hideouts, seed, planner))

    def switch_plan(self, episode_id: str, plan_id: str, waypoint_index: int | None = None) -> Episode:
        """Have a served episode follow another plan from now on, without restarting it."""
        return self._get(Episode, "PUT", f"/v1/episodes/{_segment(episode_id)}/plan",
                         json=_switch_body(plan_id, waypoint_index))

    def step(self, episode_id: str, observation: Sequence[float]) -> StepResponse:
        return StepResponse.model_validate_json(self._post_json(f"/v1/episodes/{_segment(episode_id)}/step",
                                                                step_body(observation)).content)

    def step_many(self, steps: Sequence[StepEntry]) -> list[EpisodeStepResult]:
        """Many episodes' steps in one call: (episode_id, observation) pairs -> one result each, in order; an
        entry's error (404, 409, 422) is its result's ``error``, not an exception (``result_of`` raises it)."""
        r = self._post_json("/v1/episodes/step", step_many_body(steps))
        return StepManyResponse.model_validate_json(r.content).results

    def stream(self, open_timeout: float = 10.0, counts: dict[str, int] | None = None) -> StepStream:
        """A WebSocket for a group of episodes (``/v1/episodes/stream``): ``with client.stream() as s:
        s.step(episode_id, observation)``; ``counts``: an earlier stream's, to go on numbering its messages (see
        ``clients.streams``)."""
        return StepStream(self.base_url, self.headers, open_timeout, counts)

    def end_episode(self, episode_id: str) -> None:
        self._request("DELETE", f"/v1/episodes/{_segment(episode_id)}")

    def get_episode(self, episode_id: str) -> Episode:
        return self._get(Episode, "GET", f"/v1/episodes/{_segment(episode_id)}")

    def episodes(self, domain: str | None = None, limit: int = 20, cursor: str | None = None) -> EpisodePage:
        """One page of the served episodes, newest first; pass the page's ``next_cursor`` for the next."""
        return self._get(EpisodePage, "GET", "/v1/episodes", params=_page(domain, limit, cursor))

    def episode_trail(self, episode_id: str, after: int = -1) -> EpisodeTrail:
        """The episode and where its evader was at each step after ``after``."""
        return self._get(EpisodeTrail, "GET", f"/v1/episodes/{_segment(episode_id)}/trail", params={"after": after})

    def all_episodes(self, domain: str | None = None, limit: int = 100) -> Iterator[Episode]:
        return _walk(lambda cursor: self.episodes(domain, limit, cursor))

    def act(self, domain: str, observations: Sequence[Sequence[float]], view: str = "global") -> ActResponse:
        return self._get(ActResponse, "POST", "/v1/policy/act",
                         json={"domain": domain, "view": view, "observations": [list(map(float, o))
                                                                                 for o in observations]})


def _episode_body(domain: str, view: str, plan_id: str | None, waypoints: Sequence[Point] | None,
                  seed: int | None, deterministic: bool) -> dict[str, Any]:
    body: dict[str, Any] = {"domain": domain, "view": view, "deterministic": deterministic}
    if plan_id is not None:
        body["plan_id"] = plan_id
    if waypoints is not None:
        body["waypoints"] = [list(map(float, p)) for p in waypoints]
    if seed is not None:
        body["seed"] = int(seed)
    return body


class AsyncPlannerClient(_Base):
    """The same routes as ``PlannerClient``, awaitable (the ones a load generator or a simulator loop needs)."""

    def __init__(self, base_url: str = "http://127.0.0.1:8000", api_key: str | None = None, timeout: float = 30.0,
                 retries: int = 3, backoff: float = 0.2, transport: httpx.AsyncBaseTransport | None = None) -> None:
        super().__init__(base_url, api_key, retries, backoff)
        self._http = httpx.AsyncClient(base_url=self.base_url, timeout=timeout, headers=self.headers,
                                       transport=transport)

    async def __aenter__(self) -> AsyncPlannerClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def _request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        keyed = _key_for(method, kw)
        for attempt in range(self.retries + 1):
            response, error = None, None
            try:
                response = await self._http.request(method, path, **kw)
            except httpx.TransportError as exc:
                error = exc
            outcome = self._settle(attempt, response, error, method, keyed)
            if isinstance(outcome, httpx.Response):
                return outcome
            await asyncio.sleep(outcome)
        raise AssertionError("unreachable")

    async def plan(self, domain: str, start: Point, hideouts: Sequence[Point], num_samples: int | None = None,
                   costmap_id: str | None = None, seed: int | None = None,
                   return_candidates: bool = False, planner: str = "auto") -> PlanResponse:
        body = _plan_body(domain, start, hideouts, num_samples, costmap_id, seed, return_candidates, planner)
        return PlanResponse.model_validate((await self._request("POST", "/v1/plan", json=body)).json())

    async def create_episode(self, domain: str, view: str = "global", plan_id: str | None = None,
                             waypoints: Sequence[Point] | None = None, seed: int | None = None,
                             deterministic: bool = False) -> Episode:
        body = _episode_body(domain, view, plan_id, waypoints, seed, deterministic)
        return Episode.model_validate((await self._request("POST", "/v1/episodes", json=body)).json())

    async def replan(self, domain: str, plan_id: str, position: Point, waypoint_index: int | None = None,
                     hideouts: Sequence[Point] | None = None, seed: int | None = None,
                     planner: str = "auto") -> PlanResponse:
        body = _replan_body(domain, plan_id, position, waypoint_index, hideouts, seed, planner)
        return PlanResponse.model_validate((await self._request("POST", "/v1/plan", json=body)).json())

    async def switch_plan(self, episode_id: str, plan_id: str, waypoint_index: int | None = None) -> Episode:
        body = _switch_body(plan_id, waypoint_index)
        return Episode.model_validate((await self._request("PUT", f"/v1/episodes/{_segment(episode_id)}/plan",
                                                           json=body)).json())

    async def step(self, episode_id: str, observation: Sequence[float]) -> StepResponse:
        r = await self._request("POST", f"/v1/episodes/{_segment(episode_id)}/step", content=step_body(observation),
                                headers=_JSON)
        return StepResponse.model_validate_json(r.content)

    async def step_many(self, steps: Sequence[StepEntry]) -> list[EpisodeStepResult]:
        r = await self._request("POST", "/v1/episodes/step", content=step_many_body(steps), headers=_JSON)
        return StepManyResponse.model_validate_json(r.content).results

    def stream(self, open_timeout: float = 10.0, counts: dict[str, int] | None = None) -> AsyncStepStream:
        """``async with client.stream() as s: await s.step(episode_id, observation)``"""
        return AsyncStepStream(self.base_url, self.headers, open_timeout, counts)

    async def costmap(self, costmap_id: str) -> CostmapInfo:
        return CostmapInfo.model_validate((await self._request("GET", f"/v1/costmaps/{_segment(costmap_id)}")).json())


def _page(domain: str | None, limit: int, cursor: str | None) -> dict[str, Any]:
    return {"limit": limit, **({"domain": domain} if domain else {}), **({"cursor": cursor} if cursor else {})}


def _walk(page: Any) -> Iterator[Any]:
    cursor = None
    while True:
        got = page(cursor)
        yield from got.items
        cursor = got.next_cursor
        if cursor is None:
            return


def _segment(ident: str) -> str:
    """An id as one path segment: percent-encoded, and refused here when a URL normaliser would rewrite it ("." and
    ".." are dot-segments that httpx, browsers and proxies resolve away, so DELETE .../zones/.. would reach DELETE
    on the costmap itself)."""
    if not ident or ident.strip(".") == "":
        raise ValueError(f"{ident!r} cannot be sent as a path segment: '.' and '..' are resolved away by URL "
                         "normalisers (the service refuses such ids)")
    return quote(ident, safe="")


def _if_match(etag: str | None) -> dict[str, str]:
    return {"If-Match": etag} if etag else {}
