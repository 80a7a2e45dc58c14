"""The hot routes, ``POST /v1/episodes/{episode_id}/step``, ``POST /v1/episodes/step`` (many episodes at once) and
``POST /v1/plan``, answered straight from ASGI.

A served episode steps every simulator tick (a vector of them through the second route) and a planner asks for a
plan at every reset, so these carry most of the requests. Through FastAPI and Starlette (three middlewares, the
router's scan of every route, the dependency solver, request and response validation) a request cost about 0.4 ms of
CPU: several times a step, and on the event loop's thread, where it competes with the planner's batch thread for the
interpreter. Here a request costs a regular-expression match and ``respond``: the API key, the content type, the
body's schema, then the resource module's call (``Episodes.step``, ``Planning.plan``). The FastAPI routes
(``DRP_FAST_LANE=false``, and the OpenAPI document) are ``HotRoute``s, which run that same ``respond`` behind
FastAPI's stack: one validation, so the two lanes answer byte for byte alike (a property test pins it), and /metrics
counts them under the same route names.
"""

from __future__ import annotations

import functools
import inspect
import logging
import re
import time
from collections.abc import Awaitable, Callable, Coroutine, Iterable
from dataclasses import dataclass
from typing import Any

from fastapi import APIRouter, Request, Response
from fastapi.routing import APIRoute
from pydantic import BaseModel
from starlette.responses import JSONResponse
from starlette.types import Receive, Scope, Send

from .core import Services
from .deps import check_api_key, check_same_origin
from .episodes import answer_json
from .errors import HttpError, body_too_large, error_body, invalid, store_unavailable
from .idempotency import idempotency_key, once_for, replay
from .records import Receipt
from .schemas.episode import StepManyRequest, StepManyResponse, StepRequest, StepResponse
from .schemas.plan import PlanRequest, PlanResponse
from .validation import (
    check_content_encoding,
    check_hex_id,
    check_json_content_type,
    header_values,
    parse_body_off_loop,
)

_JSON = [(b"content-type", b"application/json")]


Answer = bytes | tuple[int, bytes, dict[str, str]]  # a 200's body, or a stored answer replayed


async def _step(services: Services, match: re.Match[str], raw: bytes, headers: list[tuple[bytes, bytes]]) -> Answer:
    check_hex_id(match[1], "episode_id")  # the path before the body: a bad id is named whatever the body holds
    req = await parse_body_off_loop(StepRequest, raw)
    once = once_for(f"POST /v1/episodes/{match[1]}/step", headers, raw)
    answer = await services.episodes.step(match[1], req.observation, req.expected_step, once)
    return replay(answer) if isinstance(answer, Receipt) else answer_json(answer)


async def _step_many(services: Services, _: re.Match[str], raw: bytes, headers: list[tuple[bytes, bytes]]) -> Answer:
    req = await parse_body_off_loop(StepManyRequest, raw)
    limit = services.settings.step_batch_size
    if len(req.steps) > limit:
        raise invalid("too_many_steps", f"at most {limit} steps per call (DRP_STEP_BATCH_SIZE), got {len(req.steps)}",
                      "steps")
    key = idempotency_key(headers)
    results = await services.episodes.step_many([(s.episode_id, s.observation) for s in req.steps],
                                                expected=[s.expected_step for s in req.steps], key=key)
    return answer_json({"results": results})  # StepManyResponse's JSON


async def _plan(services: Services, match: re.Match[str], raw: bytes, headers: list[tuple[bytes, bytes]]) -> Answer:
    once = once_for("POST /v1/plan", headers, raw)
    if once is not None:
        stored = await services.read(services.store.get_receipt, once.scope, once.key)
        if stored is not None:
            return replay(once.check(stored))
    answer = await services.planning.plan(await parse_body_off_loop(PlanRequest, raw), once)
    return replay(answer) if isinstance(answer, Receipt) else answer.model_dump_json().encode()


@dataclass(frozen=True)
class FastRoute:
    """A hot route, declared once: the fast lane matches and answers it from this, and the router documents it
    from this (``HotRoute``: the OpenAPI operation, its body and answer, and /metrics' label)."""

    name: str  # the documented route's path, as /metrics labels it
    handler: Callable[[Services, re.Match[str], bytes, list[tuple[bytes, bytes]]], Awaitable[Answer]]
    operation: str  # the OpenAPI operation id (what a generated client's function is called)
    body: type[BaseModel]
    response: type[BaseModel]
    description: str

    @property
    def pattern(self) -> re.Pattern[str]:
        return _patterns(self.name)

    @property
    def path_parameters(self) -> list[str]:
        return re.findall(r"\{(\w+)\}", self.name)


@functools.cache
def _patterns(name: str) -> re.Pattern[str]:
    return re.compile(re.sub(r"\{\w+\}", "([^/]+)", name))


ROUTES = (
    FastRoute("/v1/episodes/{episode_id}/step", _step, "step", StepRequest, StepResponse,
              "The next action for the evader's current observation; the server keeps the waypoint bookkeeping. 409 "
              "when another request stepped the same episode meanwhile (that step did not count)."),
    FastRoute("/v1/episodes/step", _step_many, "step_many", StepManyRequest, StepManyResponse,
              "Many served episodes' steps in one call, as a vector env steps its copies: each entry is checked and "
              "committed as its own step would be (compare-and-swap on its step count), and gets its own answer or "
              "error (`status` 404, 409 or 422 beside the others' 200s); the call itself fails only for a "
              "malformed body. One store read, one actor pass and one transaction for all: a simulator of many "
              "episodes gets far more steps per second than with one call per step. (Or one WebSocket for all: "
              "`/v1/episodes/stream`.)"),
    FastRoute("/v1/plan", _plan, "plan", PlanRequest, PlanResponse,
              "Sample candidate paths in one batched diffusion pass, score them on the costmap (zones included) and "
              "return the cheapest valid one (and, with ``return_candidates``, all of them ranked). 404: an unknown "
              "`costmap_id` or `from_plan_id`; 422 `no_valid_path` when neither planner finds a valid path."),
)


def match(scope: Scope) -> tuple[FastRoute, re.Match[str]] | None:
    if scope["type"] != "http" or scope["method"] != "POST":
        return None
    for route in ROUTES:
        m = route.pattern.fullmatch(scope["path"])
        if m is not None:
            return route, m
    return None


async def respond(services: Services, route: FastRoute, m: re.Match[str], raw: bytes,
                  headers: Iterable[tuple[bytes, bytes]]) -> tuple[int, bytes, dict[str, str] | None]:
    """Status, body and extra headers of a hot route's answer to a body already read within the limit: what both
    lanes run, so that they cannot disagree."""
    headers = list(headers)
    try:
        site, origin, host = (next(iter(header_values(headers, n)), None) for n in (b"sec-fetch-site", b"origin",
                                                                                      b"host"))
        check_same_origin(site, origin, host, services.settings.allowed_origins)
        check_api_key(services.settings.api_key, header_values(headers, b"x-api-key"))
        check_content_encoding(headers)
        content_type = header_values(headers, b"content-type")
        check_json_content_type(content_type[0] if content_type else None, bool(raw.strip()))
        answer = await route.handler(services, m, raw, headers)
        return (200, answer, None) if isinstance(answer, bytes) else answer
    except HttpError as exc:  # rendered as the app's error handler renders it, byte for byte
        return exc.status, JSONResponse(error_body(exc.code, exc.message, exc.field)).body, exc.headers
    except services.store.errors as exc:  # as the app's store error handler answers
        err = store_unavailable(services.store.location, f"{route.name}: {exc}")
        return err.status, JSONResponse(error_body(err.code, err.message, err.field)).body, err.headers
    except Exception:  # never a bare connection drop: a typed 500, and the trace logged
        logging.getLogger("service").exception("%s failed", route.name)
        return 500, JSONResponse(error_body("internal", "internal server error", None)).body, None


async def serve(services: Services, route: FastRoute, m: re.Match[str], scope: Scope, receive: Receive,
                send: Send) -> None:
    t0 = time.perf_counter()
    try:
        if services.settings.api_key:  # the key before the body: without it, no body is read or waited for
            check_api_key(services.settings.api_key, header_values(scope["headers"], b"x-api-key"))
        raw = await _read(scope, receive, services.settings.max_body_bytes)
    except HttpError as exc:
        answer = JSONResponse(error_body(exc.code, exc.message, exc.field)).body
        status, headers = exc.status, exc.headers
    else:
        status, answer, headers = await respond(services, route, m, raw, scope["headers"])
    extra = [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status,
                "headers": [*_JSON, (b"content-length", str(len(answer)).encode()), *extra]})
    await send({"type": "http.response.body", "body": answer})
    services.telemetry.request(route.name, "POST", status, time.perf_counter() - t0)


async def _read(scope: Scope, receive: Receive, limit: int) -> bytes:
    """The body; 413 past ``limit``, declared or streamed (before anything else is looked at, as the app's
    middleware does)."""
    for name, value in scope["headers"]:
        if name == b"content-length" and value.isdigit() and int(value) > limit:
            raise body_too_large(limit)
    chunks, seen, more = [], 0, True
    while more:
        message = await receive()
        if message["type"] == "http.disconnect":
            raise invalid("invalid_request", "body: the client went away before the body arrived", None)
        chunk = message.get("body", b"")
        seen += len(chunk)
        if seen > limit:
            raise body_too_large(limit)
        chunks.append(chunk)
        more = message.get("more_body", False)
    return b"".join(chunks)


def add_hot_route(router: APIRouter, route: FastRoute, path_parameters: dict[str, Any], **declared: Any) -> None:
    """Document ``route`` on ``router`` (a ``HotRoute``, answered by ``respond``): its endpoint is a signature
    only, the body and the path parameters (``path_parameters``: each one's ``fastapi.Path``), built from the
    declaration; ``declared``: the router's own part (statuses, dependencies)."""
    parameters = [inspect.Parameter("body", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=route.body)]
    parameters += [inspect.Parameter(p, inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=str,
                                     default=path_parameters[p]) for p in route.path_parameters]

    async def endpoint(**_: Any) -> None:  # pragma: no cover  (HotRoute answers; this only carries the signature)
        return None

    endpoint.__signature__ = inspect.Signature(parameters)  # type: ignore[attr-defined]
    endpoint.__name__, endpoint.__doc__ = route.operation, route.description
    # On the router itself (not an included router: FastAPI keeps those apart, and the route would then carry only
    # its own part of the path, which is what /metrics labels requests with).
    router.add_api_route(route.name.removeprefix(router.prefix), endpoint, methods=["POST"],
                         response_model=route.response, route_class_override=HotRoute, **declared)


def route_named(operation: str) -> FastRoute:
    return next(r for r in ROUTES if r.operation == operation)


class HotRoute(APIRoute):
    """The FastAPI route of a hot path: its endpoint's signature documents the request (OpenAPI); the request
    itself is answered by ``respond``, as the fast lane answers it. The app's middleware has already applied the
    body limit, and its handlers render errors raised here."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        async def handler(request: Request) -> Response:
            hit = match(request.scope)
            assert hit is not None, f"{request.scope['path']} is not a hot route"
            raw = await request.body()  # past the limit, the middleware's 413 (first, as in the fast lane)
            status, body, headers = await respond(request.app.state.services, *hit, raw, request.scope["headers"])
            return Response(body, status, headers, media_type="application/json")

        return handler
