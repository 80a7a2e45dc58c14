from __future__ import annotations

from fastapi import APIRouter, Depends

from ..core import Services
from ..deps import get_services, require_write
from ..schemas.common import ErrorResponse
from ..schemas.plan import PlanRequest, PlanResponse

router = APIRouter(prefix="/v1", tags=["plans"])


@router.post("/plan", response_model=PlanResponse, dependencies=[Depends(require_write)],
             responses={422: {"model": ErrorResponse}, 401: {"model": ErrorResponse}, 403: {"model": ErrorResponse}})
async def plan(req: PlanRequest, services: Services = Depends(get_services)) -> PlanResponse:
    """Sample candidate paths in one batched diffusion pass, score them on the costmap (zones included) and return
    the cheapest valid one (and, with ``return_candidates``, all of them ranked)."""
    return await services.plan(req)
