from __future__ import annotations

import io
import json
import math

import cv2
import numpy as np
from fastapi import APIRouter, Depends, Header, Query, Request, Response

from sim.render import Canvas

from ..core import Services
from ..costmaps import Costmap
from ..deps import get_services, require_write
from ..errors import invalid, not_found
from ..schemas.common import ErrorResponse
from ..schemas.costmap import CostmapInfo, ZoneIn, ZoneList

router = APIRouter(prefix="/v1/costmaps", tags=["costmaps"])
ERRORS = {k: {"model": ErrorResponse} for k in (401, 403, 404, 412, 413, 422)}


def _etag(response: Response, cm: Costmap) -> None:
    response.headers["ETag"] = cm.etag


@router.get("", response_model=list[CostmapInfo])
async def list_costmaps(services: Services = Depends(get_services)) -> list[CostmapInfo]:
    return services.list_costmaps()


@router.get("/{costmap_id}", response_model=CostmapInfo, responses=ERRORS)
async def get_costmap(costmap_id: str, response: Response, services: Services = Depends(get_services)) -> CostmapInfo:
    cm = services.costmap(costmap_id)
    _etag(response, cm)
    return services.info(cm)


def _decode_grid(body: bytes, content_type: str) -> np.ndarray:
    ct = content_type.split(";")[0].strip().lower()
    if ct == "image/png":
        img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise invalid("bad_grid", "the body is not a readable PNG", "body")
        if img.ndim == 3:
            img = img[..., 0]
        return img.astype(np.float64) / (65535.0 if img.dtype == np.uint16 else 255.0)
    if ct in ("application/octet-stream", "application/x-npy"):
        try:
            arr = np.load(io.BytesIO(body), allow_pickle=False)
        except (ValueError, OSError):
            raise invalid("bad_grid", "the body is not a .npy array (pickled arrays are refused)", "body") from None
        return np.asarray(arr, dtype=np.float64)
    if ct == "application/json":
        try:
            data = json.loads(body)
            grid = data["grid"] if isinstance(data, dict) else data
            return np.asarray(grid, dtype=np.float64)
        except (ValueError, KeyError, TypeError):
            raise invalid("bad_grid", "JSON must be a 2-D list of numbers or {\"grid\": [[...]]}", "grid") from None
    raise invalid("bad_content_type", f"content type {ct!r} is not supported: use image/png, application/x-npy "
                  "(or application/octet-stream) or application/json", "Content-Type")


@router.put("/{costmap_id}", response_model=CostmapInfo, dependencies=[Depends(require_write)], responses=ERRORS)
async def put_costmap(costmap_id: str, request: Request, response: Response,
                      domain: str = Query(..., description="the domain the grid covers"),
                      resolution: float | None = Query(None, gt=0, description="cells per pixel (default: fits the "
                                                       "map)"),
                      if_match: str | None = Header(None), services: Services = Depends(get_services)) -> CostmapInfo:
    """Upload a whole grid (row 0 = top of the map, values in [0, 1]) as PNG, .npy or JSON. Zones are kept."""
    if not costmap_id.replace("-", "").replace("_", "").isalnum() or len(costmap_id) > 64:
        raise invalid("bad_id", "costmap ids are up to 64 letters, digits, '-' or '_'", "costmap_id")
    dom = services.domain(domain)
    grid = _decode_grid(await request.body(), request.headers.get("content-type", ""))
    if grid.ndim != 2 or min(grid.shape) < 1:
        raise invalid("bad_grid", f"the grid must be 2-D, got shape {grid.shape}", "grid")
    if grid.size > services.settings.max_costmap_cells:
        raise invalid("grid_too_large", f"{grid.size} cells exceed the limit {services.settings.max_costmap_cells}",
                      "grid")
    if not np.isfinite(grid).all() or grid.min() < 0 or grid.max() > 1:
        raise invalid("bad_grid", "grid values must be finite and in [0, 1]", "grid")
    cfg = dom.config
    res = resolution or float(math.ceil(max(cfg.width / grid.shape[1], cfg.height / grid.shape[0])))
    if math.ceil(cfg.width / res) != grid.shape[1] or math.ceil(cfg.height / res) != grid.shape[0]:
        raise invalid("bad_grid", f"a {grid.shape[0]} x {grid.shape[1]} grid at {res:g} cells per pixel does not "
                      f"cover the {cfg.width} x {cfg.height} map", "grid")
    stored = services.put_grid(costmap_id, domain, grid, res, if_match)  # the stored zones are kept
    _etag(response, stored)
    return services.info(stored)


@router.put("/{costmap_id}/zones", response_model=CostmapInfo, dependencies=[Depends(require_write)],
            responses=ERRORS)
async def put_zones(costmap_id: str, body: ZoneList, response: Response, if_match: str | None = Header(None),
              services: Services = Depends(get_services)) -> CostmapInfo:
    """Replace the zone list."""
    cm = services.set_zones(costmap_id, body.zones, if_match)
    _etag(response, cm)
    return services.info(cm)


@router.post("/{costmap_id}/zones", response_model=CostmapInfo, status_code=201,
             dependencies=[Depends(require_write)], responses=ERRORS)
async def add_zone(costmap_id: str, zone: ZoneIn, response: Response, if_match: str | None = Header(None),
             services: Services = Depends(get_services)) -> CostmapInfo:
    """Add one zone (its id is generated unless given)."""
    cm, made = services.add_zone(costmap_id, zone, if_match)
    _etag(response, cm)
    response.headers["Location"] = f"/v1/costmaps/{costmap_id}/zones/{made.id}"
    return services.info(cm)


@router.delete("/{costmap_id}/zones/{zone_id}", response_model=CostmapInfo, dependencies=[Depends(require_write)],
               responses=ERRORS)
async def delete_zone(costmap_id: str, zone_id: str, response: Response, if_match: str | None = Header(None),
                services: Services = Depends(get_services)) -> CostmapInfo:
    cm = services.delete_zone(costmap_id, zone_id, if_match)
    _etag(response, cm)
    return services.info(cm)


@router.get("/{costmap_id}/image.png", response_class=Response, responses={404: {"model": ErrorResponse}})
def costmap_image(costmap_id: str, plan_id: str | None = Query(None, description="draw this plan's path"),
                  services: Services = Depends(get_services)) -> Response:
    """The costmap (zones included) over the terrain; with ``plan_id``, the plan's chosen path in cyan."""
    cm = services.costmap(costmap_id)
    dom = services.domain(cm.domain)
    grid, _ = services.effective(cm)
    canvas = Canvas(dom.world)
    canvas.overlay(grid)
    if plan_id is not None:
        plan = services.store.get_plan(plan_id)
        if plan is None:
            raise not_found("plan", plan_id)
        pts = np.array([canvas.px(x, y) for x, y in plan["best"]["waypoints"]], dtype=np.int32)
        cv2.polylines(canvas.image, [pts.reshape(-1, 1, 2)], False, (0, 220, 230), 2, cv2.LINE_AA)
    _, png = cv2.imencode(".png", canvas.image[..., ::-1])
    return Response(png.tobytes(), media_type="image/png")
