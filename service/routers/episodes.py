from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Response, WebSocket
from starlette.concurrency import run_in_threadpool

from ..core import Services
from ..deps import get_services, idempotent, receipt_response, require_write, stored_answer
from ..errors import invalid, not_found
from ..fastlane import add_hot_route, route_named
from ..idempotency import Once
from ..pages import PAGE_CURSOR, PAGE_DOMAIN, PAGE_LIMIT
from ..records import Receipt
from ..schemas.episode import (
    ActRequest,
    ActResponse,
    Episode,
    EpisodeCreate,
    EpisodePage,
    EpisodePlanSwitch,
    EpisodeTrail,
)
from ..schemas.types import HEX_ID_PATTERN
from ..streams import serve_step_stream
from ..validation import JsonRoute
from .statuses import WRITE, errors

router = APIRouter(prefix="/v1", tags=["episodes"], route_class=JsonRoute)
EPISODE_ID = Path(pattern=HEX_ID_PATTERN, description="32 hex characters")
CONFLICT = {409: "stepped, switched or ended by another request meanwhile (that request won)"}


@router.post("/episodes", response_model=Episode, status_code=201, dependencies=[Depends(require_write)],
             responses=errors(*WRITE, 404, 413, 422, 503))
async def create_episode(body: EpisodeCreate, response: Response, once: Once | None = Depends(idempotent),
                         services: Services = Depends(get_services)) -> Episode | Response:
    """Start a served episode on a plan's chosen path (or explicit waypoints). 404: an unknown `plan_id`; 422
    `plan_domain`: a plan of another domain. With an `Idempotency-Key`, a retry gets this answer again."""
    stored = await stored_answer(services, once)
    if stored is not None:
        return stored
    made = await run_in_threadpool(services.episodes.create, body.domain, body.view, body.plan_id, body.waypoints,
                                   body.seed, body.deterministic, once)  # off the loop: the store may be slow
    if isinstance(made, Receipt):  # with a key: its receipt (or a duplicate's that committed first)
        return receipt_response(made)
    response.headers["Location"] = f"/v1/episodes/{made.episode_id}"
    return made


@router.get("/episodes", response_model=EpisodePage, responses=errors(422, 503))
async def list_episodes(domain: str | None = PAGE_DOMAIN,
                        limit: int = PAGE_LIMIT, cursor: str | None = PAGE_CURSOR,
                        services: Services = Depends(get_services)) -> EpisodePage:
    """The served episodes, newest first (an episode is kept DRP_EPISODE_TTL_S, a day by default, after its last
    step)."""
    return await services.read(services.episodes.page, domain, limit, cursor)


@router.get("/episodes/{episode_id}/trail", response_model=EpisodeTrail, responses=errors(404, 422, 503))
async def episode_trail(episode_id: str = EPISODE_ID,
                        after: int = Query(-1, ge=-1, le=2**31, description="only the steps after this one (for "
                                           "polling: the last step seen)"),
                        services: Services = Depends(get_services)) -> EpisodeTrail:
    """The episode and where its evader was at every step so far: what the console draws as it plays."""
    return await services.read(services.episodes.trail, episode_id, after)


@router.get("/episodes/{episode_id}", response_model=Episode, responses=errors(404, 422, 503))
async def get_episode(episode_id: str = EPISODE_ID, services: Services = Depends(get_services)) -> Episode:
    return await services.read(lambda: services.episodes.describe(services.episodes.get(episode_id)))


# The two step routes: declared in service.fastlane, which answers them on both lanes
add_hot_route(router, route_named("step"), {"episode_id": EPISODE_ID}, dependencies=[Depends(require_write)],
              responses=errors(*WRITE, 404, 413, 422, 503, why=CONFLICT))
add_hot_route(router, route_named("step_many"), {}, dependencies=[Depends(require_write)],
              responses=errors(*WRITE, 413, 422, 503))


@router.websocket("/episodes/stream")
async def step_stream(websocket: WebSocket) -> None:
    """One WebSocket for a group of episodes: one message per observation, one per action, in order
    (``service.streams``)."""
    await serve_step_stream(websocket, websocket.app.state.services)


@router.put("/episodes/{episode_id}/plan", response_model=Episode, dependencies=[Depends(require_write)],
            responses=errors(*WRITE, 404, 413, 422, 503, why=CONFLICT))
def switch_plan(body: EpisodePlanSwitch, episode_id: str = EPISODE_ID,
                      services: Services = Depends(get_services)) -> Episode:
    """Follow another plan from now on, without restarting the episode (its steps and seed go on)."""
    return services.episodes.switch_plan(episode_id, body.plan_id, body.waypoint_index)


@router.delete("/episodes/{episode_id}", status_code=204, dependencies=[Depends(require_write)],
               responses=errors(*WRITE, 404, 422, 503))
def end_episode(episode_id: str = EPISODE_ID, services: Services = Depends(get_services)) -> Response:
    if not services.episodes.end(episode_id):
        raise not_found("episode", episode_id)
    return Response(status_code=204)


@router.post("/policy/act", response_model=ActResponse, dependencies=[Depends(require_write)],
             responses=errors(*WRITE, 404, 413, 422))
async def act(body: ActRequest, services: Services = Depends(get_services)) -> ActResponse:
    """Stateless and batched: observations that already hold the waypoint entries -> actions."""
    if len(body.observations) > services.settings.step_batch_size:
        raise invalid("too_many_observations", f"at most {services.settings.step_batch_size} observations per call",
                      "observations")
    actions = await services.episodes.act(body.domain, body.view, body.observations, body.seeds, body.steps)
    return ActResponse(actions=actions, policy=services.served.domain(body.domain).policies[body.view].name)
