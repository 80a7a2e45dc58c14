"""``POST /v1/plan`` (a hot route, see ``service.fastlane``) and the stored plans, ``GET /v1/plans``."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path

from ..core import Services
from ..deps import get_services, require_write
from ..fastlane import add_hot_route, route_named
from ..pages import PAGE_CURSOR, PAGE_DOMAIN, PAGE_LIMIT
from ..schemas.plan import Plan, PlanPage
from ..schemas.types import HEX_ID_PATTERN
from .statuses import WRITE, errors

router = APIRouter(prefix="/v1", tags=["plans"])


# POST /v1/plan: declared in service.fastlane, which answers it on both lanes
add_hot_route(router, route_named("plan"), {}, dependencies=[Depends(require_write)],
              responses=errors(*WRITE, 404, 413, 422, 503))


# The reads of stored plans and episodes run off the event loop (``Services.read``): a page parses and checks up to
# 100 stored bodies, and on the loop 32 clients listing pages delayed /readyz past HAProxy's one second, which took
# every replica out (a probe of the API: 335 of 1,297 requests got the proxy's 503).
@router.get("/plans", response_model=PlanPage, responses=errors(422, 503))
async def list_plans(domain: str | None = PAGE_DOMAIN,
                     limit: int = PAGE_LIMIT, cursor: str | None = PAGE_CURSOR,
                     services: Services = Depends(get_services)) -> PlanPage:
    """The stored plans, newest first (plans are kept for DRP_PLAN_TTL_S, 7 days by default)."""
    return await services.read(services.planning.page, domain, limit, cursor)


@router.get("/plans/{plan_id}", response_model=Plan, responses=errors(404, 422, 503))
async def get_plan(plan_id: str = Path(pattern=HEX_ID_PATTERN, description="32 hex characters"),
                   services: Services = Depends(get_services)) -> Plan:
    """A stored plan: the request, who answered and why, the seed, the chosen path and the best-ranked others."""
    return await services.read(lambda: services.planning.describe(services.planning.get(plan_id)))
