from __future__ import annotations

import logging

from fastapi import APIRouter, Depends
from fastapi.responses import Response

from ..core import Services
from ..deps import get_services
from ..schemas.common import Health, Ready

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Ready, responses={503: {"model": Ready}})
async def readyz(response: Response, services: Services = Depends(get_services)) -> Ready:
    """A small read of the store on every probe, and the latest check of its every page (``service.readiness``),
    so a damaged page shows here before a request hits it."""
    problem = await services.readiness.problem()
    if problem != services.readiness.logged:  # each change once, not every probe of an outage
        services.readiness.logged = problem
        if problem is not None:
            logging.getLogger("service").warning("not ready: the store %s: %s", services.store.location, problem)
    # unauthenticated, so it names the store's kind and never its file, host, port or user (the log does)
    problems = [*services.served.problems, *(["the store cannot be used (the service's log has the cause)"]
                                              if problem else [])]
    if problem is not None:
        response.status_code = 503
    status = "unavailable" if problem else "degraded" if problems else "ok"
    return Ready(ready=problem is None, status=status, models=sorted(services.served.domains),
                 store=services.store.kind, problems=problems)


@router.get("/metrics", response_class=Response,
            responses={200: {"content": {"text/plain; version=0.0.4": {}},
                             "description": "Prometheus text exposition format"}})
async def metrics(services: Services = Depends(get_services)) -> Response:
    """Request counts and latencies per route, batch sizes, queue depths (of the worker that answers)."""
    m = services.telemetry
    m.queue_depth.labels("plan").set(services.planning.batcher.depth)
    m.queue_depth.labels("step").set(services.episodes.batcher.depth)
    return Response(m.render(), media_type="text/plain; version=0.0.4")
