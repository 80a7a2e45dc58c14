from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from ..core import Services
from ..deps import get_services, require_write
from ..errors import invalid, not_found
from ..fastlane import HotRoute
from ..schemas.common import ErrorResponse
from ..schemas.episode import (
    ActRequest,
    ActResponse,
    Episode,
    EpisodeCreate,
    EpisodePlanSwitch,
    StepRequest,
    StepResponse,
)
from ..validation import JsonRoute

router = APIRouter(prefix="/v1", tags=["episodes"], route_class=JsonRoute)
_hot = APIRouter(route_class=HotRoute)  # included below, under this router's prefix and tags
ERRORS = {k: {"model": ErrorResponse} for k in (401, 403, 404, 422)}


@router.post("/episodes", response_model=Episode, status_code=201, dependencies=[Depends(require_write)],
             responses=ERRORS)
async def create_episode(body: EpisodeCreate, services: Services = Depends(get_services)) -> Episode:
    """Start a served episode on a plan's chosen path (or explicit waypoints)."""
    return services.episodes.create(body.domain, body.view, body.plan_id, body.waypoints, body.seed,
                                   body.deterministic)


@router.get("/episodes/{episode_id}", response_model=Episode, responses=ERRORS)
async def get_episode(episode_id: str, services: Services = Depends(get_services)) -> Episode:
    return Episode.model_validate(services.episodes.get(episode_id).body())


@_hot.post("/episodes/{episode_id}/step", response_model=StepResponse, dependencies=[Depends(require_write)],
           responses={**ERRORS, 409: {"model": ErrorResponse, "description": "stepped by another request meanwhile"},
                      400: {"model": ErrorResponse}, 413: {"model": ErrorResponse}})
async def step(episode_id: str, body: StepRequest, services: Services = Depends(get_services)) -> StepResponse:
    """The next action for the evader's current observation; the server keeps the waypoint bookkeeping. 409 when
    another request stepped the same episode meanwhile (that step did not count)."""
    # Documentation only: a HotRoute answers with service.fastlane.respond, the fast lane's own code.
    raise NotImplementedError


router.include_router(_hot)


@router.put("/episodes/{episode_id}/plan", response_model=Episode, dependencies=[Depends(require_write)],
            responses={**ERRORS, 409: {"model": ErrorResponse, "description": "stepped or switched meanwhile"}})
async def switch_plan(episode_id: str, body: EpisodePlanSwitch, services: Services = Depends(get_services)) -> Episode:
    """Follow another plan from now on, without restarting the episode (its steps and seed go on)."""
    return services.episodes.switch_plan(episode_id, body.plan_id, body.waypoint_index)


@router.delete("/episodes/{episode_id}", status_code=204, dependencies=[Depends(require_write)], responses=ERRORS)
async def end_episode(episode_id: str, services: Services = Depends(get_services)) -> Response:
    if not services.episodes.end(episode_id):
        raise not_found("episode", episode_id)
    return Response(status_code=204)


@router.post("/policy/act", response_model=ActResponse, dependencies=[Depends(require_write)], responses=ERRORS)
async def act(body: ActRequest, services: Services = Depends(get_services)) -> ActResponse:
    """Stateless and batched: observations that already hold the waypoint entries -> actions."""
    if len(body.observations) > services.settings.step_batch_size:
        raise invalid("too_many_observations", f"at most {services.settings.step_batch_size} observations per call",
                      "observations")
    actions = await services.episodes.act(body.domain, body.view, body.observations, body.seeds, body.steps)
    return ActResponse(actions=actions, policy=services.served.domain(body.domain).policies[body.view].name)
