"""``POST /v1/episodes/{episode_id}/step`` answered straight from ASGI, ahead of FastAPI.

A served episode steps every simulator tick, so this route carries most of the requests. Through FastAPI and
Starlette (three middlewares, the router's scan of every route, the dependency solver, pydantic in and out) a step
cost about 0.4 ms of CPU, several times the step itself. Here it costs a regular-expression match and the same
checks as the documented route: the API key, the body limit, the observation's type, then ``Services.step``. The
answers, errors included, are the documented route's (a test pins that), and /metrics counts them under the same
route name. The FastAPI route stays, for the OpenAPI document and for anything that calls the app by other paths.
"""

from __future__ import annotations

import json
import logging
import re
import time

from starlette.types import Receive, Scope, Send

from .core import Services
from .deps import check_api_key
from .errors import ApiError, body_too_large, error_body, invalid

STEP_PATH = re.compile(r"/v1/episodes/([^/]+)/step")
ROUTE = "/v1/episodes/{episode_id}/step"
NUMBERS = {int, float}
_JSON = [(b"content-type", b"application/json")]


def is_step(scope: Scope) -> re.Match[str] | None:
    if scope["type"] != "http" or scope["method"] != "POST":
        return None
    return STEP_PATH.fullmatch(scope["path"])


async def serve_step(services: Services, episode_id: str, scope: Scope, receive: Receive, send: Send) -> None:
    t0 = time.perf_counter()
    headers: dict[str, str] | None = None
    try:
        raw, api_key = await _read(scope, receive, services.settings.max_body_bytes)
        check_api_key(services.settings.api_key, api_key)
        try:
            body = json.loads(raw)
        except ValueError:
            raise invalid("invalid_request", "body: the body is not valid JSON", None) from None
        obs = body.get("observation") if isinstance(body, dict) else None
        if not isinstance(obs, list) or not set(map(type, obs)) <= NUMBERS:  # bool is not a number here
            raise invalid("invalid_request", "observation: must be a list of numbers", "observation")
        answer = (await services.step(episode_id, obs)).model_dump_json().encode()
        status = 200
    except ApiError as exc:
        status, headers = exc.status, exc.headers
        answer = json.dumps(error_body(exc.code, exc.message, exc.field)).encode()
    except Exception:  # never a bare connection drop: the same 500 as the rest of the app, and the trace logged
        logging.getLogger("service").exception("step of episode %s failed", episode_id)
        status, answer = 500, json.dumps(error_body("internal", "internal server error", None)).encode()
    extra = [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status,
                "headers": [*_JSON, (b"content-length", str(len(answer)).encode()), *extra]})
    await send({"type": "http.response.body", "body": answer})
    services.metrics.requests.labels(ROUTE, "POST", str(status)).inc()
    services.metrics.latency.labels(ROUTE, "POST").observe(time.perf_counter() - t0)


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
