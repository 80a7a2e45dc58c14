"""Uploaded worlds and their fits: ``/v1/worlds`` and ``/v1/fits``."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Response
from starlette.concurrency import run_in_threadpool

from ..core import Services
from ..deps import get_services, require_write
from ..schemas.types import HEX_ID_PATTERN
from ..schemas.world_upload import Fit, FitRequest, World, WorldUpload
from ..validation import JsonRoute
from .statuses import WRITE, errors

router = APIRouter(prefix="/v1", tags=["worlds"], route_class=JsonRoute)
FIT_ID = Path(pattern=HEX_ID_PATTERN, description="32 hex characters")
WORLD_NAME = Path(pattern=r"^[a-z][a-z0-9_]{1,62}$", description="the world file's name")


@router.post("/worlds", response_model=World, status_code=201, dependencies=[Depends(require_write)],
             responses={**errors(*WRITE, 409, 413, 422, 503), 200: {"model": World, "description": "this very "
                        "version was stored before"}})
async def upload_world(body: WorldUpload, response: Response, services: Services = Depends(get_services)) -> World:
    """Check a world file and its rasters exactly as `python -m models.fit` does and store them: a new version,
    or (200) the one these same files made before. A bad file is a 422 naming every problem's key and line
    (`error.problems`)."""
    world, new = await run_in_threadpool(services.world_uploads.upload, body)
    if not new:
        response.status_code = 200
    response.headers["Location"] = f"/v1/worlds/{world.name}"
    return world


@router.get("/worlds", response_model=list[World], responses=errors(503))
async def list_worlds(services: Services = Depends(get_services)) -> list[World]:
    """Every uploaded world, in its newest version."""
    return await run_in_threadpool(services.world_uploads.list)


@router.get("/worlds/{name}", response_model=World, responses=errors(404, 422, 503))
async def get_world(name: str = WORLD_NAME,
                    version: str | None = Query(None, pattern=r"^[0-9a-f]{64}$", description="default: the newest"),
                    services: Services = Depends(get_services)) -> World:
    return await run_in_threadpool(services.world_uploads.get, name, version)


@router.post("/fits", response_model=Fit, status_code=202, dependencies=[Depends(require_write)],
             responses={**errors(*WRITE, 404, 413, 422, 429, 503), 200: {"model": Fit, "description": "this fit "
                        "was done before"}})
async def start_fit(body: FitRequest, response: Response, services: Services = Depends(get_services)) -> Fit:
    """Fit the whole hierarchy to a stored world (`python -m models.fit` as a job): 202 while it runs (poll the
    Location), 200 when the same fit is already done. The same world version and settings are the same fit. When
    it is done every replica serves the new bundle under the world's name."""
    jobs = services.fit_jobs
    rec = await run_in_threadpool(jobs.start, body)
    if rec.status == "done":
        response.status_code = 200
    response.headers["Location"] = f"/v1/fits/{rec.fit_id}"
    return jobs.describe(rec)


@router.get("/fits", response_model=list[Fit], responses=errors(422, 503))
async def list_fits(world: str | None = Query(None, pattern=r"^[a-z][a-z0-9_]{1,62}$"),
                    services: Services = Depends(get_services)) -> list[Fit]:
    """The newest fits (of one world, with `world`)."""
    jobs = services.fit_jobs
    return [jobs.describe(r) for r in await run_in_threadpool(jobs.list, world)]


@router.get("/fits/{fit_id}", response_model=Fit, responses=errors(404, 422, 503))
async def get_fit(fit_id: str = FIT_ID, services: Services = Depends(get_services)) -> Fit:
    """A fit: its stage, the running step's progress in its own unit, the ETA, the log's tail; once done, the
    bundle version every replica serves."""
    jobs = services.fit_jobs
    return jobs.describe(await run_in_threadpool(jobs.get, fit_id))


@router.delete("/fits/{fit_id}", status_code=204, dependencies=[Depends(require_write)],
               responses=errors(*WRITE, 404, 422, 503))
async def delete_fit(fit_id: str = FIT_ID, services: Services = Depends(get_services)) -> Response:
    """Cancel a running fit (its process group is ended within fit_update_s), or forget a finished one (its
    published bundle stays served)."""
    await run_in_threadpool(services.fit_jobs.delete, fit_id)
    return Response(status_code=204)
