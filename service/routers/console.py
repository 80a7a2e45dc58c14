"""``GET /console``: the operator console, a page and one ES module from ``service/console/`` (no CDN, no build
step). It uses the public API only."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

FILES = Path(__file__).resolve().parents[1] / "console"

router = APIRouter(tags=["console"])


@router.get("/console", include_in_schema=False)
async def console() -> FileResponse:
    return FileResponse(FILES / "index.html", media_type="text/html")


static = StaticFiles(directory=FILES)  # mounted at /console/static by the app
