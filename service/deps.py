"""Dependencies in one place: the services object and the write guard."""

from __future__ import annotations

import hmac

from fastapi import Header, Request

from .core import Services
from .errors import ApiError


# Both are async on purpose: FastAPI runs a plain ``def`` dependency in its thread pool, a thread hop per request.
async def get_services(request: Request) -> Services:
    return request.app.state.services


async def require_write(request: Request, x_api_key: str | None = Header(None)) -> None:
    """With ``DRP_API_KEY`` set, writes need it: 401 when missing, 403 when wrong."""
    check_api_key(request.app.state.services.settings.api_key, x_api_key)


def check_api_key(expected: str | None, x_api_key: str | None) -> None:
    if not expected:
        return
    if x_api_key is None:
        raise ApiError(401, "api_key_missing", "this write needs the X-API-Key header", "X-API-Key",
                       headers={"WWW-Authenticate": "ApiKey"})
    if not hmac.compare_digest(x_api_key.encode(), expected.encode()):  # bytes: str must be ASCII here
        raise ApiError(403, "api_key_wrong", "the X-API-Key header does not match", "X-API-Key")
