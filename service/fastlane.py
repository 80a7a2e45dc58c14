"""The two hot routes, ``POST /v1/episodes/{episode_id}/step`` and ``POST /v1/plan``, answered straight from ASGI.

A served episode steps every simulator tick and a planner asks for a plan at every reset, so these two carry most
of the requests. Through FastAPI and Starlette (three middlewares, the router's scan of every route, the
dependency solver, request and response validation) a request cost about 0.4 ms of CPU: several times a step, and
on the event loop's thread, where it competes with the planner's batch thread for the interpreter. Here a request
costs a regular-expression match and the same checks as the documented route: the API key, the body limit, the
body's schema, then the same ``Services`` call. The answers, errors included, are the documented routes' (tests
pin that), and /metrics counts them under the same route names. The FastAPI routes stay, for the OpenAPI document
and for ``DRP_FAST_LANE=false``, which switches this module off for comparison.
"""

from __future__ import annotations

import json
import logging
import re
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from pydantic import ValidationError
from starlette.responses import JSONResponse
from starlette.types import Receive, Scope, Send

from .core import Services
from .deps import check_api_key
from .errors import ApiError, body_too_large, error_body, invalid, validation_error
from .schemas.plan import PlanRequest

NUMBERS = {int, float}
_JSON = [(b"content-type", b"application/json")]


async def _step(services: Services, match: re.Match[str], raw: bytes) -> bytes:
    try:
        body = json.loads(raw)
    except ValueError:
        raise invalid("invalid_request", "body: the body is not valid JSON", None) from None
    obs = body.get("observation") if isinstance(body, dict) else None
    if not isinstance(obs, list) or not set(map(type, obs)) <= NUMBERS:  # bool is not a number here
        raise invalid("invalid_request", "observation: must be a list of numbers", "observation")
    return (await services.step(match[1], obs)).model_dump_json().encode()


async def _plan(services: Services, match: re.Match[str], raw: bytes) -> bytes:
    try:
        req = PlanRequest.model_validate_json(raw)
    except ValidationError as exc:
        raise validation_error(exc.errors()) from None
    return (await services.plan(req)).model_dump_json().encode()


@dataclass(frozen=True)
class FastRoute:
    name: str  # the documented route's path, as /metrics labels it
    pattern: re.Pattern[str]
    handler: Callable[[Services, re.Match[str], bytes], Awaitable[bytes]]


ROUTES = (FastRoute("/v1/episodes/{episode_id}/step", re.compile(r"/v1/episodes/([^/]+)/step"), _step),
          FastRoute("/v1/plan", re.compile(r"/v1/plan"), _plan))


def match(scope: Scope) -> tuple[FastRoute, re.Match[str]] | None:
    if scope["type"] != "http" or scope["method"] != "POST":
        return None
    for route in ROUTES:
        m = route.pattern.fullmatch(scope["path"])
        if m is not None:
            return route, m
    return None


async def serve(services: Services, route: FastRoute, m: re.Match[str], scope: Scope, receive: Receive,
                send: Send) -> None:
    t0 = time.perf_counter()
    headers: dict[str, str] | None = None
    try:
        raw, api_key = await _read(scope, receive, services.settings.max_body_bytes)
        check_api_key(services.settings.api_key, api_key)
        answer, status = await route.handler(services, m, raw), 200
    except ApiError as exc:  # rendered as the app's error handler renders it, byte for byte
        status, headers = exc.status, exc.headers
        answer = JSONResponse(error_body(exc.code, exc.message, exc.field)).body
    except Exception:  # never a bare connection drop: a typed 500, and the trace logged
        logging.getLogger("service").exception("%s failed", route.name)
        status, answer = 500, JSONResponse(error_body("internal", "internal server error", None)).body
    extra = [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status,
                "headers": [*_JSON, (b"content-length", str(len(answer)).encode()), *extra]})
    await send({"type": "http.response.body", "body": answer})
    services.metrics.request(route.name, "POST", status, time.perf_counter() - t0)


async def _read(scope: Scope, receive: Receive, limit: int) -> tuple[bytes, str | None]:
    """The body (413 past ``limit``, declared or streamed) and the X-API-Key header."""
    api_key = None
    for name, value in scope["headers"]:
        if name == b"content-length" and value.isdigit() and int(value) > limit:
            raise body_too_large(limit)
        if name == b"x-api-key":
            api_key = value.decode("latin-1")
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
    return b"".join(chunks), api_key
