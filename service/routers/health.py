from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import Response

from ..core import Services
from ..deps import get_services
from ..schemas.common import Health, Ready

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Ready)
async def readyz(services: Services = Depends(get_services)) -> Ready:
    return Ready(ready=services.store.ping(), models=sorted(services.domains),
                 store=str(services.settings.db_path))


@router.get("/metrics", response_class=Response)
async def metrics(services: Services = Depends(get_services)) -> Response:
    m = services.metrics
    m.queue_depth.labels("plan").set(services.plan_batcher.depth)
    m.queue_depth.labels("step").set(services.step_batcher.depth)
    return Response(m.render(), media_type="text/plain; version=0.0.4")
