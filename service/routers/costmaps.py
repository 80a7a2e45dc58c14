from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from ..core import Services
from ..deps import get_services, idempotent, receipt_response, require_write, stored_answer
from ..errors import invalid
from ..idempotency import Once
from ..pictures import costmap_png, heat_png
from ..records import Costmap, Receipt
from ..schemas.costmap import CostmapCopy, CostmapInfo, ZoneIn, ZoneInfo, ZoneList
from ..validation import JsonRoute, costmap_id_path, zone_id_path
from .statuses import WRITE, errors

# Every store call runs off the event loop: a plain ``def`` route runs in the thread pool, an ``async`` one hands its
# store calls to it. A store that stops answering (a PostgreSQL outage) then holds a thread for at most the pool's
# acquire time-out (DRP_STORE_ACQUIRE_TIMEOUT_S), never the loop that answers /healthz and every other request.
router = APIRouter(prefix="/v1/costmaps", tags=["costmaps"], route_class=JsonRoute)
FEW_VISITS = 30  # [O] a hazard pixel with fewer pooled steps than this is drawn as unknown (grey)
CHANGE = errors(*WRITE, 404, 412, 413, 422, 503)  # a change of a costmap (If-Match applies)
IF_MATCH = Header(None, description="the ETag of the version this change applies to; 412 if the costmap has "
                  "changed since (leave it out to apply the change to whatever version is current)")
# The grid upload's body, which FastAPI cannot infer from a raw request body: documented here, so /docs can send it.
GRID_BODY = {"requestBody": {"required": True, "description": "the grid, row 0 the map's north (top) edge, values "
                             "in [0, 1], at most DRP_MAX_COSTMAP_CELLS (1,000,000) pixels; the grid must cover the "
                             "map at `resolution` cells per pixel. As image/png: 8- or 16-bit greyscale, 0 = no "
                             "risk, white = 1; as application/octet-stream: a NumPy .npy file of a 2-D float array "
                             "(no pickles); as application/json: {\"grid\": rows of numbers}, or the bare list of rows",
                             # a Media Type Object has no description (OpenAPI 3.1): each format is described in its
                             # schema, and the whole above
                             "content": {
                                 "image/png": {"schema": {"type": "string", "format": "binary",
                                                          "description": "8- or 16-bit greyscale PNG"}},
                                 "application/octet-stream": {"schema": {"type": "string", "format": "binary",
                                                                         "description": "a NumPy .npy file"}},
                                 "application/json": {"schema": {
                                     "type": "object", "required": ["grid"], "properties": {"grid": {
                                         "type": "array", "description": "rows, the north edge first",
                                         "items": {"type": "array", "items": {"type": "number", "minimum": 0,
                                                                              "maximum": 1}}}}},
                                     "example": {"grid": [[0.0, 0.2], [0.5, 1.0]]}}}}}


def _etag(response: Response, cm: Costmap) -> None:
    response.headers["ETag"] = cm.etag


@router.get("", response_model=list[CostmapInfo], responses=errors(503))
def list_costmaps(services: Services = Depends(get_services)) -> list[CostmapInfo]:
    return services.costmaps.list_infos()


IF_NONE_MATCH = Header(None, description="ETags the client holds: 304 with no body when the current one is among "
                       "them (`*` matches any)")
NOT_MODIFIED = {304: {"description": "the ETag in If-None-Match is current: nothing has changed"}}


def not_modified(if_none_match: str | None, etag: str) -> Response | None:
    """304 when If-None-Match names the current ETag (compared weakly, RFC 9110 §13.1.2), else None."""
    if if_none_match is None:
        return None
    held = {t.strip().removeprefix("W/") for t in if_none_match.split(",")}
    return Response(status_code=304, headers={"ETag": etag}) if "*" in held or etag in held else None


@router.get("/{costmap_id}", response_model=CostmapInfo, responses={**errors(404, 422, 503), **NOT_MODIFIED})
def get_costmap(response: Response, costmap_id: str = Depends(costmap_id_path),
                if_none_match: str | None = IF_NONE_MATCH,
                services: Services = Depends(get_services)) -> CostmapInfo | Response:
    cm = services.costmaps.get(costmap_id)
    unchanged = not_modified(if_none_match, cm.etag)
    if unchanged is not None:
        return unchanged
    _etag(response, cm)
    return services.costmaps.info(cm)


@router.put("/{costmap_id}", response_model=CostmapInfo, dependencies=[Depends(require_write)],
            responses={**errors(*WRITE, 404, 412, 413, 422, 503, why={409: "the costmap belongs to another domain"}),
                       201: {"model": CostmapInfo, "description": "created"}},
            openapi_extra=GRID_BODY)
async def put_costmap(request: Request, response: Response, costmap_id: str = Depends(costmap_id_path),
                      domain: str = Query(..., description="the domain the grid covers", examples=["prisoner_escape"]),
                      # bounded: at 5e-324 the map's width in pixels overflowed to infinity (a 500)
                      resolution: float | None = Query(None, ge=1e-3, le=1e6, allow_inf_nan=False,
                                                       description="cells per pixel, 0.001 to 1,000,000 (default: "
                                                       "the smallest whole number that fits the map)"),
                      measure: Literal["risk", "hazard"] = Query(
                          "risk", description="how plans read the grid: risk (a cost in [0, 1], the paper's "
                          "reading: its sum at 100 points along a path times the length) or hazard (detected "
                          "steps per step: plans rank by expected detections, docs/planning.md)"),
                      if_match: str | None = IF_MATCH, services: Services = Depends(get_services)) -> CostmapInfo:
    """Upload a whole grid (row 0 = the north edge of the map, values in [0, 1]) as PNG, .npy or JSON, creating
    the costmap (201) or replacing its grid (200). Its zones are kept; its domain cannot change (409)."""
    stored, created = await services.costmaps.upload(costmap_id, domain, await request.body(),
                                                     request.headers.get("content-type", ""), resolution, if_match,
                                                     measure)
    if created:
        response.status_code = 201
        response.headers["Location"] = f"/v1/costmaps/{costmap_id}"
    _etag(response, stored)
    return services.costmaps.info(stored)


@router.put("/{costmap_id}/zones", response_model=CostmapInfo, dependencies=[Depends(require_write)],
            responses=CHANGE)
def put_zones(body: ZoneList, response: Response, costmap_id: str = Depends(costmap_id_path),
                    if_match: str | None = IF_MATCH, services: Services = Depends(get_services)) -> CostmapInfo:
    """Replace the zone list: ``{"zones": [...]}`` or the bare list ``[...]`` (``[]`` clears it)."""
    cm = services.costmaps.set_zones(costmap_id, body.zones, if_match)
    _etag(response, cm)
    return services.costmaps.info(cm)


@router.post("/{costmap_id}/zones", response_model=CostmapInfo, status_code=201,
             dependencies=[Depends(require_write)],
             responses={**CHANGE, **errors(409, why={409: "`duplicate_zone_id`: a zone of that id exists already"})})
async def add_zone(zone: ZoneIn, response: Response, costmap_id: str = Depends(costmap_id_path),
                   if_match: str | None = IF_MATCH, once: Once | None = Depends(idempotent),
                   services: Services = Depends(get_services)) -> CostmapInfo | Response:
    """Add one zone (its id is generated unless given). With an `Idempotency-Key`, a retry gets this answer again
    and adds nothing."""
    stored = await stored_answer(services, once)
    if stored is not None:
        return stored
    added = await run_in_threadpool(services.costmaps.add_zone, costmap_id, zone, if_match, once)
    if isinstance(added, Receipt):  # with a key: its receipt (or a duplicate's that committed first)
        return receipt_response(added)
    cm, made = added
    _etag(response, cm)
    response.headers["Location"] = f"/v1/costmaps/{costmap_id}/zones/{made.id}"
    return services.costmaps.info(cm)


@router.get("/{costmap_id}/zones/{zone_id}", response_model=ZoneInfo,
            responses={**errors(404, 422, 503), **NOT_MODIFIED})
def get_zone(response: Response, costmap_id: str = Depends(costmap_id_path),
             zone_id: str = Depends(zone_id_path), if_none_match: str | None = IF_NONE_MATCH,
             services: Services = Depends(get_services)) -> ZoneInfo | Response:
    """One zone (what a zone's ``Location`` names), with its own ETag."""
    zone = services.costmaps.get_zone(costmap_id, zone_id)
    unchanged = not_modified(if_none_match, zone.etag)
    if unchanged is not None:
        return unchanged
    response.headers["ETag"] = zone.etag
    return zone


@router.delete("/{costmap_id}/zones/{zone_id}", response_model=CostmapInfo, dependencies=[Depends(require_write)],
               responses=CHANGE)
def delete_zone(response: Response, costmap_id: str = Depends(costmap_id_path),
                      zone_id: str = Depends(zone_id_path),
                      if_match: str | None = Header(None, description="the zone's own ETag (`zones[].etag`, or "
                                                    "the ETag of GET .../zones/{zone_id}); 412 for anything "
                                                    "else, the costmap's ETag included"),
                      services: Services = Depends(get_services)) -> CostmapInfo:
    """Remove one zone; the answer is the costmap, with its new ETag."""
    cm = services.costmaps.delete_zone(costmap_id, zone_id, if_match)
    _etag(response, cm)
    return services.costmaps.info(cm)


@router.delete("/{costmap_id}", status_code=204, dependencies=[Depends(require_write)],
               responses=errors(*WRITE, 404, 412, 422, 503, why={409: "a domain's default costmap cannot be deleted"}))
def delete_costmap(costmap_id: str = Depends(costmap_id_path), if_match: str | None = IF_MATCH,
                         services: Services = Depends(get_services)) -> Response:
    """Delete a costmap and its zones (plans made on it keep their paths). Not a domain's default (409)."""
    services.costmaps.delete(costmap_id, if_match)
    return Response(status_code=204)


@router.post("/{costmap_id}/copy", response_model=CostmapInfo, status_code=201,
             dependencies=[Depends(require_write)],
             responses=errors(*WRITE, 404, 413, 422, 503, why={409: "the copy's id exists already"}))
async def copy_costmap(response: Response, body: CostmapCopy | None = None,
                       costmap_id: str = Depends(costmap_id_path), once: Once | None = Depends(idempotent),
                       services: Services = Depends(get_services)) -> CostmapInfo | Response:
    """A scratch copy of the costmap with its zones, to try zones on without touching the shared one (plan with
    its id as `costmap_id`; delete it when done). The body may be left out. With an `Idempotency-Key`, a retry
    gets this answer again, not a 409."""
    stored = await stored_answer(services, once)
    if stored is not None:
        return stored
    made = await run_in_threadpool(services.costmaps.copy, costmap_id, body.id if body else None, once)
    if isinstance(made, Receipt):  # with a key: its receipt (or a duplicate's that committed first)
        return receipt_response(made)
    _etag(response, made)
    response.headers["Location"] = f"/v1/costmaps/{made.id}"
    return services.costmaps.info(made)


@router.get("/{costmap_id}/heat.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "an RGBA PNG, one pixel per grid pixel, row 0 the north edge"},
                       **errors(404, 422, 503)})
def costmap_heat(costmap_id: str = Depends(costmap_id_path), services: Services = Depends(get_services)) -> Response:
    """The effective costmap (zones included) as a see-through heat layer to lay over the terrain
    (``GET /v1/domains/{name}/map.png``): the colour map of ``image.png``, clear where the value is below 0.01; on
    a hazard, grey where fewer than 30 steps (rollouts' and reports', pooled) stand behind a pixel; clear on
    obstacles and land, which the terrain shows."""
    cm = services.costmaps.get(costmap_id)
    grid, _ = services.costmaps.effective(cm)
    visits = services.reports.visits(cm)
    unknown = visits < FEW_VISITS if visits is not None else None
    obstacles = services.served.domain(cm.domain).obstacle_pixels(grid.shape, cm.resolution)
    return Response(heat_png(grid, unknown, obstacles), media_type="image/png", headers={"ETag": cm.etag})


@router.get("/{costmap_id}/image.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "a PNG picture"}, **errors(404, 422, 503)})
def costmap_image(costmap_id: str = Depends(costmap_id_path),
                  plan_id: str | None = Query(None, description="draw this plan: its start, hideouts, candidates "
                                              "and the chosen path (a plan of the costmap's domain)"),
                  services: Services = Depends(get_services)) -> Response:
    """The costmap (zones included) over the terrain, with a colour bar and a legend, its live zones outlined and
    labelled; with ``plan_id``, the plan's start, hideouts, best-ranked candidates and chosen path."""
    cm = services.costmaps.get(costmap_id)
    plan = None
    if plan_id is not None:
        plan = services.planning.get(plan_id)
        if plan.domain != cm.domain:
            raise invalid("plan_domain", f"plan {plan_id!r} is for {plan.domain!r}, costmap {cm.id!r} for "
                          f"{cm.domain!r}", "plan_id")
    grid, live = services.costmaps.effective(cm)
    shown = Costmap(cm.id, cm.domain, cm.grid, cm.resolution, cm.version, cm.source, live, cm.updated_at)
    png = costmap_png(services.served.domain(cm.domain), shown, grid, plan)
    return Response(png, media_type="image/png")
