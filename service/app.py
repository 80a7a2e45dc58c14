"""The FastAPI application factory."""

from __future__ import annotations

import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.middleware.base import BaseHTTPMiddleware, RequestResponseEndpoint

from .config import Settings
from .core import Services
from .errors import ApiError, api_error_handler, validation_handler
from .routers import costmaps, episodes, health, models, plans


class LimitsAndMetrics(BaseHTTPMiddleware):
    """413 for bodies over the limit (declared or streamed), and request counts and latencies per route."""

    async def dispatch(self, request: Request, call_next: RequestResponseEndpoint) -> Response:
        services: Services = request.app.state.services
        limit = services.settings.max_body_bytes
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            return _too_large(limit)
        if request.method in ("POST", "PUT", "PATCH"):
            body = await request.body()  # starlette caches it for the route
            if len(body) > limit:
                return _too_large(limit)
        t0 = time.perf_counter()
        response = await call_next(request)
        route = request.scope.get("route")
        name = getattr(route, "path", "unmatched")
        services.metrics.requests.labels(name, request.method, str(response.status_code)).inc()
        services.metrics.latency.labels(name, request.method).observe(time.perf_counter() - t0)
        return response


def _too_large(limit: int) -> JSONResponse:
    return JSONResponse({"error": {"code": "body_too_large", "message": f"request bodies are limited to {limit} bytes",
                                   "field": None}}, status_code=413)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await app.state.services.start()
        try:
            yield
        finally:
            await app.state.services.stop()

    app = FastAPI(title="Evasive motion planning service", version="0.1.0", lifespan=lifespan,
                  description="Diffusion waypoint paths, detection-risk costmaps with danger zones, and a served "
                              "low-level policy for the Prisoner Escape and Narco Interdiction domains.")
    app.state.services = Services(settings)
    app.add_middleware(LimitsAndMetrics)
    app.add_exception_handler(ApiError, api_error_handler)
    app.add_exception_handler(RequestValidationError, validation_handler)
    for module in (health, models, plans, costmaps, episodes):
        app.include_router(module.router)
    return app
