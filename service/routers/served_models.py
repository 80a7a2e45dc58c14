"""``GET /v1/models``: what ``service.served_models`` loaded, with its manifests' summaries."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from ..core import Services
from ..deps import get_services
from ..schemas.common import ModelInfo

router = APIRouter(prefix="/v1", tags=["models"])


@router.get("/models", response_model=list[ModelInfo])
async def list_models(services: Services = Depends(get_services)) -> list[ModelInfo]:
    return services.served.catalog()
