"""Dependencies in one place: the services object, the write guard and the Idempotency-Key."""

from __future__ import annotations

import hmac

from fastapi import Request, Response, Security
from fastapi.security import APIKeyHeader

from .core import Services
from .errors import HttpError
from .idempotency import Once, once_for, replay
from .records import Receipt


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
    check_same_origin(request.headers.get("sec-fetch-site"), request.headers.get("origin"),
                      request.headers.get("host"), request.app.state.services.settings.allowed_origins)
    check_api_key(request.app.state.services.settings.api_key, request.headers.getlist("x-api-key"))


def check_same_origin(fetch_site: str | None, origin: str | None, host: str | None,
                      allowed: frozenset[str] = frozenset()) -> None:
    """A write a browser sends from a page on another origin is refused (403 ``cross_origin``) unless that origin
    is one of ``DRP_CORS_ORIGINS`` (``allowed``): without an API key, a page anywhere could otherwise step someone's
    episode or copy a costmap with ``fetch(..., {mode: "no-cors"})``, whose answer it never needs to read. Browsers
    say where a request comes from (``Sec-Fetch-Site``; older ones only ``Origin``); programs such as curl or the
    typed client send neither and pass."""
    if origin is not None and origin.rstrip("/").lower() in allowed:
        return
    if fetch_site is not None:
        if fetch_site.strip().lower() not in ("same-origin", "none"):
            raise HttpError(403, "cross_origin", f"a write from a page on another site (Sec-Fetch-Site: "
                            f"{fetch_site[:40]}) is refused: its origin is not in DRP_CORS_ORIGINS", "Origin")
        return
    if origin is not None and origin != "null" and host is not None:
        if origin.split("://", 1)[-1].rstrip("/").lower() != host.strip().lower():
            raise HttpError(403, "cross_origin", f"a write from the origin {origin[:100]} is refused (this is "
                            f"{host[:100]}): it is not in DRP_CORS_ORIGINS", "Origin")
    elif origin == "null":  # a sandboxed frame or a file: page
        raise HttpError(403, "cross_origin", "a write from an opaque origin is refused", "Origin")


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


async def idempotent(request: Request) -> Once | None:
    """The request's ``Idempotency-Key`` as a promise to happen once (None without one; 422 for a malformed key):
    scoped to the method and the path, fingerprinted by the body (``service.idempotency``)."""
    return once_for(f"{request.method} {request.url.path}", request.headers.raw, await request.body())


def receipt_response(receipt: Receipt) -> Response:
    """A receipt as the route's answer: its status, body and headers (marked when it is a replay)."""
    status, body, headers = replay(receipt)
    return Response(body, status, headers, media_type="application/json")


async def stored_answer(services: Services, once: Once | None) -> Response | None:
    """The stored answer of this key, if the request was answered before (422 if it was another request)."""
    if once is None:
        return None
    stored = await services.read(services.store.get_receipt, once.scope, once.key)
    return None if stored is None else receipt_response(once.check(stored))
