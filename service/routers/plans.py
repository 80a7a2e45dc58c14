from __future__ import annotations

from fastapi import APIRouter, Depends

from ..core import Services
from ..deps import get_services, require_write
from ..fastlane import HotRoute
from ..schemas.common import ErrorResponse
from ..schemas.plan import PlanRequest, PlanResponse

router = APIRouter(prefix="/v1", tags=["plans"], route_class=HotRoute)


@router.post("/plan", response_model=PlanResponse, dependencies=[Depends(require_write)],
             responses={k: {"model": ErrorResponse} for k in (400, 401, 403, 404, 413, 422)})
async def plan(req: PlanRequest, services: Services = Depends(get_services)) -> PlanResponse:
    """Sample candidate paths in one batched diffusion pass, score them on the costmap (zones included) and return
    the cheapest valid one (and, with ``return_candidates``, all of them ranked)."""
    # Documentation only: a HotRoute answers with service.fastlane.respond, the fast lane's own code.
    raise NotImplementedError
