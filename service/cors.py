"""CORS for the origins named in ``DRP_CORS_ORIGINS``, on both lanes (the fast lane answers before any middleware,
so Starlette's CORSMiddleware would miss the hot routes): a preflight from such an origin gets a 204 that allows
the API's methods and headers, and every other answer to it carries ``Access-Control-Allow-Origin``. Other origins
get no CORS headers, and their writes are refused (``deps.check_same_origin``)."""

from __future__ import annotations

from typing import Any

from starlette.types import Message, Scope, Send

from .validation import header_values

ALLOW_METHODS = b"GET, POST, PUT, DELETE"
ALLOW_HEADERS = b"content-type, x-api-key, idempotency-key, if-match, if-none-match"
EXPOSE_HEADERS = b"etag, location, retry-after, idempotency-replayed"
MAX_AGE = b"600"  # seconds a browser may keep a preflight's answer


def allowed_origin(scope: Scope, allowed: frozenset[str]) -> str | None:
    """The request's Origin when it is one of ``allowed``, else None."""
    origins = header_values(scope.get("headers") or [], b"origin")
    if len(origins) != 1:
        return None
    return origins[0] if origins[0].rstrip("/").lower() in allowed else None


def is_preflight(scope: Scope) -> bool:
    return scope["method"] == "OPTIONS" and bool(header_values(scope.get("headers") or [],
                                                               b"access-control-request-method"))


async def preflight(origin: str, send: Send) -> None:
    await send({"type": "http.response.start", "status": 204, "headers": [
        (b"access-control-allow-origin", origin.encode("latin-1")), (b"vary", b"Origin"),
        (b"access-control-allow-methods", ALLOW_METHODS), (b"access-control-allow-headers", ALLOW_HEADERS),
        (b"access-control-max-age", MAX_AGE), (b"content-length", b"0")]})
    await send({"type": "http.response.body", "body": b""})


def adding_headers(send: Send, origin: str) -> Send:
    """``send``, with the CORS headers added to the response's start."""
    extra = [(b"access-control-allow-origin", origin.encode("latin-1")), (b"vary", b"Origin"),
             (b"access-control-expose-headers", EXPOSE_HEADERS)]

    async def sending(message: Message) -> Any:
        if message["type"] == "http.response.start":
            message = {**message, "headers": [*message.get("headers", []), *extra]}
        await send(message)

    return sending
