"""``/v1/domains``: the worlds this service plans on (built in, or fitted bundles), and reloading a refitted one."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Query, Response

from ..core import Services
from ..deps import get_services, require_write
from ..errors import not_found
from ..pictures import terrain_png
from ..schemas.domain import DomainInfo
from .statuses import WRITE, errors

router = APIRouter(prefix="/v1/domains", tags=["domains"])


@router.get("", response_model=list[DomainInfo])
async def list_domains(services: Services = Depends(get_services)) -> list[DomainInfo]:
    """Every served world: its extent and frame, obstacles, cameras, hideout candidates, spawn region, pursuers,
    and the models trained for it with their versions."""
    return [services.served.describe(name) for name in sorted(services.served.domains)]


@router.get("/{name}", response_model=DomainInfo, responses=errors(404))
async def get_domain(name: str, services: Services = Depends(get_services)) -> DomainInfo:
    if name not in services.served.domains:
        raise not_found("domain", name)
    return services.served.describe(name)


@router.get("/{name}/map.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "the terrain, north up"}, **errors(404, 422)})
async def domain_map(name: str, size: int = Query(1024, ge=64, le=4096, description="pixels along the map's "
                                                 "longer side"),
                     services: Services = Depends(get_services)) -> Response:
    """The world's terrain alone (visibility shading; land or obstacles), north up: the base layer of the
    console, with the costmap's ``heat.png`` and the zones, paths and markers drawn over it."""
    if name not in services.served.domains:
        raise not_found("domain", name)
    png = await asyncio.to_thread(terrain_png, services.served.domain(name), size)
    return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=3600"})


@router.post("/{name}/reload", response_model=DomainInfo, dependencies=[Depends(require_write)],
             responses=errors(*WRITE, 404, 422, 503))
async def reload_domain(name: str, services: Services = Depends(get_services)) -> DomainInfo:
    """Load the world's files again (a bundle refitted by ``python -m models.fit``) and serve the new models from
    now on, without a restart. Plans and steps already in flight finish on the models they started with; a bundle
    that does not load leaves the old models served (422)."""
    if name not in services.served.domains:
        raise not_found("domain", name)
    dom = await asyncio.to_thread(services.served.reload, name)  # seconds of loading, off the event loop
    await asyncio.to_thread(services.costmaps.install_default, dom)  # the new learned default costmap, off the loop
    return services.served.describe(name)
