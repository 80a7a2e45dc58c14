"""``POST /v1/paths/score``: ``service.path_scores`` over HTTP."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from ..core import Services
from ..deps import get_services
from ..schemas.path import PathScore, PathScoreRequest
from ..validation import JsonRoute
from .statuses import errors

router = APIRouter(prefix="/v1/paths", tags=["paths"], route_class=JsonRoute)


@router.post("/score", response_model=PathScore, responses=errors(404, 413, 422, 503))
async def score_path(req: PathScoreRequest, services: Services = Depends(get_services)) -> PathScore:
    """Score any path as plans are scored: valid or its first violation, length, cost (zones included), each
    segment's share of the cost, and the zones it crosses with the length inside each."""
    return services.path_scores.score(req)
