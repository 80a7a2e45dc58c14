"""The FastAPI application factory."""

from __future__ import annotations

import re
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from . import cors, fastlane, openapi
from .config import Settings
from .core import Services
from .deps import check_api_key
from .errors import (
    BodyTooLargeError,
    HttpError,
    body_too_large,
    error_response,
    http_error_handler,
    starlette_error_handler,
    store_unavailable,
    validation_handler,
)
from .routers import (
    console,
    costmaps,
    domains,
    episodes,
    evaluations,
    health,
    paths,
    plans,
    reports,
    served_models,
    world_uploads,
)
from .telemetry import log_to_stderr, quiet_client_errors
from .validation import check_content_encoding, header_values
from .workers import started_together

WRITES = frozenset({"POST", "PUT", "DELETE", "PATCH"})


class LimitsAndMetrics:
    """Pure ASGI middleware (starlette's BaseHTTPMiddleware costs about a millisecond a request): 413 for bodies
    over the limit, declared or streamed, and request counts and latencies per route."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._keyed: list[tuple[Any, set[str]]] | None = None  # the routes whose writes need the API key

    def _needs_key(self, scope: Scope) -> bool:
        """Does this write need the API key? The OpenAPI document says so of every route that has the write guard
        (``deps.require_write``: its security requirement), so this reads it from there."""
        if self._keyed is None:
            doc = scope["app"].openapi()
            self._keyed = [(re.compile("^" + re.sub(r"\{[^}]+\}", "[^/]+", path) + "$"),
                            {m.upper() for m, op in item.items() if isinstance(op, dict) and op.get("security")})
                           for path, item in doc.get("paths", {}).items()]
        return any(scope["method"] in methods and regex.match(scope["path"]) for regex, methods in self._keyed)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        services: Services = scope["app"].state.services
        if services.settings.api_key and scope["method"] in WRITES and self._needs_key(scope):
            # the key before the body: a client without it never makes the worker read (or wait for) a body
            try:
                check_api_key(services.settings.api_key, header_values(scope.get("headers") or [], b"x-api-key"))
            except HttpError as exc:
                await error_response(exc)(scope, receive, send)
                return
        limit = services.settings.max_body_bytes
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length", b"")
        if declared.isdigit() and int(declared) > limit:
            await error_response(body_too_large(limit))(scope, receive, send)
            return
        try:
            check_content_encoding(scope.get("headers") or [])
        except HttpError as exc:
            await error_response(exc)(scope, receive, send)
            return
        seen = 0

        async def limited_receive() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise BodyTooLargeError
            return message

        status = {"code": 500}

        async def tracking_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        t0 = time.perf_counter()
        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLargeError:
            await error_response(body_too_large(limit))(scope, receive, send)
            status["code"] = 413
        route = scope.get("route")
        name = getattr(route, "path", "unmatched")
        method = scope.get("method", "")
        services.telemetry.request(name, method, status["code"], time.perf_counter() - t0)


async def _store_error_handler(request: Request, exc: Exception) -> JSONResponse:
    """503 with Retry-After instead of a bare 500 (and /readyz says unavailable); the cause goes to the log."""
    err = store_unavailable(request.app.state.services.store.location, f"{request.url.path}: {exc}")
    return error_response(err)


class ServiceApp(FastAPI):
    """FastAPI, with the hot routes answered before the middleware stack (see ``fastlane``)."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        services: Services = self.state.services
        allowed = services.settings.allowed_origins
        origin = cors.allowed_origin(scope, allowed) if allowed and scope["type"] == "http" else None
        if origin is not None:
            if cors.is_preflight(scope):
                await cors.preflight(origin, send)
                return
            send = cors.adding_headers(send, origin)
        if scope["type"] == "http":  # the rate before anything else is read or run, on both lanes
            try:
                services.rate_limit.check(scope)
            except HttpError as exc:
                await error_response(exc)(scope, receive, send)
                services.telemetry.request("rate_limited", scope.get("method", ""), 429, 0.0)
                return
        hit = fastlane.match(scope) if services.settings.fast_lane else None
        if hit is not None:
            await fastlane.serve(services, *hit, scope, receive, send)
            return
        await super().__call__(scope, receive, send)


def create_worker_app() -> FastAPI:
    """The app of one of several worker processes (``python -m service --workers N``), logging as the parent; its
    start-up ends when the other workers' have (``service.workers.started_together``)."""
    log_to_stderr()
    app = create_app()
    starts = app.router.lifespan_context

    @asynccontextmanager
    async def lifespan(a: FastAPI) -> AsyncIterator[Any]:
        async with starts(a) as state:
            await started_together()
            yield state

    app.router.lifespan_context = lifespan
    return app


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    quiet_client_errors()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await app.state.services.start()
        try:
            yield
        finally:
            await app.state.services.stop()

    app = ServiceApp(
        title="Evasive motion planning service", version="0.1.0", lifespan=lifespan, docs_url=None, redoc_url=None,
        redirect_slashes=False,  # a trailing slash is a 404, not a redirect to whatever Host the client sent
        # operation ids are the endpoints' names (plan, get_plan, list_plans, ...): what a generated client's
        # functions are called, instead of FastAPI's plan_v1_plan_post
        generate_unique_id_function=lambda route: route.name,
        description="Diffusion waypoint paths, detection-risk costmaps with danger zones, and a served low-level "
        "policy, on the paper's Prisoner Escape and Narco Interdiction worlds and on any world fitted with "
        "python -m models.fit (GET /v1/domains lists them).\n\n**Conventions.** Points are in cells: x east "
        "(right), y north (up), origin at the map's south-west corner; metres = cells x the domain's cell_size_m; "
        "an uploaded grid's row 0 is the map's north (top) edge; headings are radians counter-clockwise from +x; "
        "a plan has the domain's num_waypoints waypoints (10 on the paper's worlds), start first and hideout last. "
        "GET /v1/domains gives each map's extent.\n\n**Errors** are `{\"error\": {\"code\", \"message\", "
        "\"field\"}}`, `field` naming the request field at fault. With DRP_API_KEY set, every write needs the "
        "X-API-Key header.")
    app.state.services = Services(settings)
    app.add_middleware(LimitsAndMetrics)
    app.add_exception_handler(HttpError, http_error_handler)
    app.add_exception_handler(RequestValidationError, validation_handler)
    app.add_exception_handler(StarletteHTTPException, starlette_error_handler)
    for error in app.state.services.store.errors:  # what the configured backend raises
        app.add_exception_handler(error, _store_error_handler)
    for module in (health, domains, served_models, plans, evaluations, paths, costmaps, reports, episodes,
                   world_uploads):
        app.include_router(module.router)
    app.include_router(console.router)
    app.mount("/console/static", console.static, name="console")
    openapi.install(app)
    return app
