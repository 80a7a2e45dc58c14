from __future__ import annotations

import cv2
import numpy as np
from fastapi import APIRouter, Depends, Header, Query, Request, Response

from sim.render import Canvas

from ..core import Services
from ..deps import get_services, require_write
from ..records import Costmap
from ..schemas.common import ErrorResponse
from ..schemas.costmap import CostmapInfo, ZoneIn, ZoneList
from ..validation import JsonRoute, costmap_id_path

router = APIRouter(prefix="/v1/costmaps", tags=["costmaps"], route_class=JsonRoute)
ERRORS = {k: {"model": ErrorResponse} for k in (401, 403, 404, 412, 413, 422)}


def _etag(response: Response, cm: Costmap) -> None:
    response.headers["ETag"] = cm.etag


@router.get("", response_model=list[CostmapInfo])
async def list_costmaps(services: Services = Depends(get_services)) -> list[CostmapInfo]:
    return services.costmaps.list_infos()


@router.get("/{costmap_id}", response_model=CostmapInfo, responses=ERRORS)
async def get_costmap(response: Response, costmap_id: str = Depends(costmap_id_path),
                      services: Services = Depends(get_services)) -> CostmapInfo:
    cm = services.costmaps.get(costmap_id)
    _etag(response, cm)
    return services.costmaps.info(cm)


@router.put("/{costmap_id}", response_model=CostmapInfo, dependencies=[Depends(require_write)], responses=ERRORS)
async def put_costmap(request: Request, response: Response, costmap_id: str = Depends(costmap_id_path),
                      domain: str = Query(..., description="the domain the grid covers"),
                      resolution: float | None = Query(None, gt=0, allow_inf_nan=False,
                                                       description="cells per pixel (default: fits the map)"),
                      if_match: str | None = Header(None), services: Services = Depends(get_services)) -> CostmapInfo:
    """Upload a whole grid (row 0 = top of the map, values in [0, 1]) as PNG, .npy or JSON. Zones are kept."""
    stored = await services.costmaps.upload(costmap_id, domain, await request.body(),
                                            request.headers.get("content-type", ""), resolution, if_match)
    _etag(response, stored)
    return services.costmaps.info(stored)


@router.put("/{costmap_id}/zones", response_model=CostmapInfo, dependencies=[Depends(require_write)],
            responses=ERRORS)
async def put_zones(body: ZoneList, response: Response, costmap_id: str = Depends(costmap_id_path),
                    if_match: str | None = Header(None), services: Services = Depends(get_services)) -> CostmapInfo:
    """Replace the zone list."""
    cm = services.costmaps.set_zones(costmap_id, body.zones, if_match)
    _etag(response, cm)
    return services.costmaps.info(cm)


@router.post("/{costmap_id}/zones", response_model=CostmapInfo, status_code=201,
             dependencies=[Depends(require_write)], responses=ERRORS)
async def add_zone(zone: ZoneIn, response: Response, costmap_id: str = Depends(costmap_id_path),
                   if_match: str | None = Header(None), services: Services = Depends(get_services)) -> CostmapInfo:
    """Add one zone (its id is generated unless given)."""
    cm, made = services.costmaps.add_zone(costmap_id, zone, if_match)
    _etag(response, cm)
    response.headers["Location"] = f"/v1/costmaps/{costmap_id}/zones/{made.id}"
    return services.costmaps.info(cm)


@router.delete("/{costmap_id}/zones/{zone_id}", response_model=CostmapInfo, dependencies=[Depends(require_write)],
               responses=ERRORS)
async def delete_zone(zone_id: str, response: Response, costmap_id: str = Depends(costmap_id_path),
                      if_match: str | None = Header(None), services: Services = Depends(get_services),
                      ) -> CostmapInfo:
    cm = services.costmaps.delete_zone(costmap_id, zone_id, if_match)
    _etag(response, cm)
    return services.costmaps.info(cm)


@router.get("/{costmap_id}/image.png", response_class=Response, responses={404: {"model": ErrorResponse}})
def costmap_image(costmap_id: str = Depends(costmap_id_path),
                  plan_id: str | None = Query(None, description="draw this plan's path"),
                  services: Services = Depends(get_services)) -> Response:
    """The costmap (zones included) over the terrain; with ``plan_id``, the plan's chosen path in cyan."""
    cm = services.costmaps.get(costmap_id)
    dom = services.served.domain(cm.domain)
    grid, _ = services.costmaps.effective(cm)
    canvas = Canvas(dom.world)
    canvas.overlay(grid)
    if plan_id is not None:
        plan = services.planning.get(plan_id)
        pts = np.array([canvas.px(x, y) for x, y in plan.best.waypoints], dtype=np.int32)
        cv2.polylines(canvas.image, [pts.reshape(-1, 1, 2)], False, (0, 220, 230), 2, cv2.LINE_AA)
    _, png = cv2.imencode(".png", canvas.image[..., ::-1])
    return Response(png.tobytes(), media_type="image/png")
