"""Typed API errors: every 4xx answers {"error": {"code", "message", "field"}}."""

from __future__ import annotations

import logging

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException


class HttpError(Exception):
    """Raised anywhere in the service to answer with this status and typed body. (``clients.ApiError`` is the
    client's side of it: what an answer like this becomes in the caller.)"""

    def __init__(self, status: int, code: str, message: str, field: str | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.code, self.message, self.field, self.headers = status, code, message, field, headers
        self.problems: list[dict] | None = None  # every problem, where a request has several (a world file's)


def invalid(code: str, message: str, field: str | None = None) -> HttpError:
    return HttpError(422, code, message, field)


def not_found(what: str, ident: str, field: str | None = None) -> HttpError:
    """404; ``field`` where the id came in the body or the query (a path's own id needs no naming)."""
    return HttpError(404, "not_found", f"{what} {ident!r} does not exist", field)


def error_body(code: str, message: str, field: str | None) -> dict[str, dict[str, str | None]]:
    return {"error": {"code": code, "message": message, "field": field}}


STORE_RETRY_AFTER_S = 1


def store_unavailable(path: object, exc: Exception) -> HttpError:
    """A store that cannot be used (a damaged SQLite page, a full disk, PostgreSQL down): the service's fault, not
    the client's. The answer names no file, host, port or user (a client has no use for the infrastructure's
    layout, an attacker has); the log keeps the cause."""
    logging.getLogger("service").error("store %s cannot be used: %s", path, exc)
    return HttpError(503, "store_unavailable", "the store cannot be used right now; retry later (the service's "
                     "log has the cause)", headers={"Retry-After": str(STORE_RETRY_AFTER_S)})


class BodyTooLargeError(Exception):
    """Raised by the app's middleware while a body streams in past the limit (a chunked body declares no
    length); whoever reads the body turns it into the 413."""


def body_too_large(limit: int) -> HttpError:
    return HttpError(413, "body_too_large", f"request bodies are limited to {limit} bytes")


def error_response(exc: HttpError) -> JSONResponse:
    body: dict = error_body(exc.code, exc.message, exc.field)
    if exc.problems is not None:
        body["error"]["problems"] = exc.problems
    return JSONResponse(body, status_code=exc.status, headers=exc.headers)


async def http_error_handler(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, HttpError)
    return error_response(exc)


async def starlette_error_handler(_: Request, exc: Exception) -> JSONResponse:
    """Starlette's own errors (unknown route, wrong method) in the same typed shape as ours."""
    assert isinstance(exc, StarletteHTTPException)
    code = {404: "not_found", 405: "method_not_allowed", 413: "body_too_large"}.get(exc.status_code,
                                                                                   f"http_{exc.status_code}")
    return JSONResponse(error_body(code, str(exc.detail), None), status_code=exc.status_code,
                        headers=getattr(exc, "headers", None))


def validation_error(errors: list) -> HttpError:
    """A schema violation as our 422: the first error, its location as a dotted field (the body itself left out)."""
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    loc = list(first.get("loc", ()))
    if loc and loc[0] in _PARTS:  # FastAPI's part of the request: the field is what a client knows by name
        loc = loc[1:]
    msg = first.get("msg")
    if first.get("type") == "extra_forbidden":  # a typo (num_sample) must not pass with the default in force
        msg = "unknown field (GET /openapi.json or /docs lists this request's fields)"
    if first.get("type") == "json_invalid":  # a broken body has no field; its location is a byte offset
        loc, msg = [], f"the body is not valid JSON ({first.get('ctx', {}).get('error') or msg})"
    field = ".".join(str(p) for p in loc) or None
    return invalid("invalid_request", f"{field or 'body'}: {msg}", field)


_PARTS = ("body", "query", "path", "header", "cookie")


async def validation_handler(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    err = validation_error(list(exc.errors()))
    return JSONResponse(error_body(err.code, err.message, err.field), status_code=err.status)
