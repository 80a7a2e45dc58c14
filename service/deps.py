"""Dependencies in one place: the services object and the write guard."""

from __future__ import annotations

import hmac

from fastapi import Request, Security
from fastapi.security import APIKeyHeader

from .core import Services
from .errors import HttpError


# Both are async on purpose: FastAPI runs a plain ``def`` dependency in its thread pool, a thread hop per request.
async def get_services(request: Request) -> Services:
    return request.app.state.services


# The OpenAPI document's securitySchemes entry, so that generated clients can carry the key. auto_error=False: the
# check below answers, in the service's error shape, and only when the server runs with a key.
API_KEY = APIKeyHeader(name="X-API-Key", auto_error=False, scheme_name="ApiKey",
                       description="needed by every write when the server runs with DRP_API_KEY; reads never")


async def require_write(request: Request, x_api_key: str | None = Security(API_KEY)) -> None:
    """With ``DRP_API_KEY`` set, writes need it: 401 when missing, 403 when wrong, 400 when sent twice."""
    # ``x_api_key`` documents the header; the check reads every copy of it, as the fast lane does
    check_api_key(request.app.state.services.settings.api_key, request.headers.getlist("x-api-key"))


def check_api_key(expected: str | None, values: list[str]) -> None:
    """``values``: every X-API-Key header of the request, in order."""
    if not expected:
        return
    if len(values) > 1:  # which copy counts would depend on the code that reads it: neither does
        raise HttpError(400, "api_key_repeated", f"the X-API-Key header was sent {len(values)} times; send it once",
                        "X-API-Key")
    x_api_key = values[0] if values else None
    if x_api_key is None:
        raise HttpError(401, "api_key_missing", "this write needs the X-API-Key header", "X-API-Key",
                        headers={"WWW-Authenticate": "ApiKey"})
    if not hmac.compare_digest(x_api_key.encode(), expected.encode()):  # bytes: str must be ASCII here
        raise HttpError(403, "api_key_wrong", "the X-API-Key header does not match", "X-API-Key")
