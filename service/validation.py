"""Checks shared by every route that takes the input, so that a request gets one answer wherever it arrives:
costmap ids, JSON request bodies (the same parser and schema for the fast lane and FastAPI's routes), the API key
header, zones, and the FastAPI route classes that apply them."""

from __future__ import annotations

import email.message
import functools
import json
import math
import re
from collections.abc import Callable, Coroutine, Iterable
from datetime import UTC, datetime
from typing import Any, TypeVar

import pydantic_core
from fastapi import Path, Request, Response
from fastapi.routing import APIRoute
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from sim.domains import DomainConfig

from .errors import BodyTooLargeError, HttpError, invalid, validation_error
from .schemas.costmap import ZoneIn
from .schemas.types import HEX_ID_PATTERN, PATH_ID_MAX, PATH_ID_PATTERN

M = TypeVar("M", bound=BaseModel)
_PATH_ID = re.compile(PATH_ID_PATTERN)
_HEX_ID = re.compile(HEX_ID_PATTERN)


def check_hex_id(ident: str, field: str) -> str:
    """Plan and episode ids: 32 lower-case hex characters (what the service makes); anything else is a 422 that
    names the field, on every route and in both lanes."""
    if _HEX_ID.fullmatch(ident) is None:
        raise invalid("bad_id", f"{field} must be 32 lower-case hex characters, got {ident[:80]!r}", field)
    return ident


def check_path_id(ident: str, field: str = "costmap_id", what: str = "costmap") -> str:
    """Costmap and zone ids, the ids that are path segments: one rule (``PATH_ID_PATTERN``)."""
    if len(ident) > PATH_ID_MAX or _PATH_ID.fullmatch(ident) is None:  # fullmatch: "$" lets a newline through
        raise invalid("bad_id", f"{what} ids are 1 to 64 ASCII letters, digits, '.', '-' or '_', not dots alone; "
                      f"got {ident[:80]!r}", field)
    return ident


async def costmap_id_path(costmap_id: str = Path(..., description="1 to 64 of A-Z a-z 0-9 . - _")) -> str:
    """The costmap id of a route's path, refused before the route reads or writes anything."""
    return check_path_id(costmap_id)


async def zone_id_path(zone_id: str = Path(..., description="1 to 64 of A-Z a-z 0-9 . - _, not dots alone")) -> str:
    return check_path_id(zone_id, "zone_id", "zone")


async def report_id_path(report_id: str = Path(..., description="1 to 64 of A-Z a-z 0-9 . - _, not dots alone",
                                               )) -> str:
    return check_path_id(report_id, "report_id", "report")


def header_values(headers: Iterable[tuple[bytes, bytes]], name: bytes) -> list[str]:
    """Every value of one header (ASGI names are lower case), decoded as Starlette decodes them."""
    return [v.decode("latin-1") for k, v in headers if k == name]


def check_content_encoding(headers: Iterable[tuple[bytes, bytes]]) -> None:
    """A compressed body is refused as such (415): the service never inflates a request, so a gzip body would
    otherwise read as JSON that is not valid, or a grid that is not one."""
    encodings = [e.strip().lower() for v in header_values(headers, b"content-encoding") for e in v.split(",")]
    if any(e not in ("", "identity") for e in encodings):
        raise HttpError(415, "unsupported_encoding", f"Content-Encoding {', '.join(encodings)!r} is not accepted: "
                        "send the body uncompressed", "Content-Encoding")


def check_json_content_type(content_type: str | None, has_body: bool = True) -> None:
    """A JSON body must say so: ``Content-Type: application/json`` (or ``+json``), on both lanes. A body without
    the header is refused too: a page on another site can send one with ``fetch(..., {mode: "no-cors"})`` (as
    text/plain, or with no type), but cannot send application/json without the browser asking the service first
    (CORS), which it does not answer. A request without a body needs no type."""
    if content_type is None or not content_type.strip():
        if has_body:
            raise invalid("bad_content_type", "a JSON body needs Content-Type: application/json", "Content-Type")
        return
    if not _is_json(content_type):
        raise invalid("bad_content_type", f"content type {content_type!r} is not JSON: send application/json",
                      "Content-Type")


@functools.lru_cache(maxsize=256)  # a client sends the same header every step; parsing it costs ~10 us
def _is_json(content_type: str) -> bool:
    msg = email.message.Message()
    msg["content-type"] = content_type
    subtype = msg.get_content_subtype()
    return msg.get_content_maintype() == "application" and (subtype == "json" or subtype.endswith("+json"))


def parse_body(model: type[M], raw: bytes) -> M:
    """The body as ``model``: pydantic's own JSON parser (nesting is bounded, so a deep body is a 422, not a
    RecursionError) and the schema's strict types, in one pass."""
    try:
        return model.model_validate_json(raw)
    except ValidationError as exc:
        raise validation_error(exc.errors()) from None


# A body past this is parsed in a worker thread: an 8 MiB one took the event loop 0.4-1.3 s, during which the
# worker answered nothing else (its /healthz included). pydantic's parser holds the GIL, but the interpreter hands
# it back to the loop's thread every few milliseconds.
OFF_LOOP_BYTES = 64 * 1024


async def parse_body_off_loop(model: type[M], raw: bytes) -> M:
    """``parse_body``, in a worker thread when the body is large."""
    if len(raw) <= OFF_LOOP_BYTES:
        return parse_body(model, raw)
    return await run_in_threadpool(parse_body, model, raw)


def check_zone(cfg: DomainConfig, z: ZoneIn, where: str, now: datetime | None = None) -> None:
    """What the schema cannot know: the zone lies on the domain's map, and its expiry is a moment still to come."""
    pts = [("center", z.center)] if z.shape == "circle" else [(f"points.{i}", p) for i, p in enumerate(z.points or [])]
    for name, p in pts:
        assert p is not None  # the schema asks for the shape's points
        x, y = p
        if not (math.isfinite(x) and math.isfinite(y)):
            raise invalid("not_finite", "zone coordinates must be finite", f"{where}.{name}")
        if not (0 <= x <= cfg.width and 0 <= y <= cfg.height):
            raise invalid("off_map", f"{where}.{name} ({x:g}, {y:g}) lies outside the {cfg.width} x {cfg.height} "
                          "map", f"{where}.{name}")
    reach = math.hypot(cfg.width, cfg.height)  # a circle this wide from any point on the map covers all of it
    if z.shape == "circle" and z.radius is not None and z.radius > reach:
        raise invalid("too_large", f"{where}.radius {z.radius:g} exceeds the map's diagonal ({reach:,.0f} cells), "
                      "which already covers the whole map from anywhere on it", f"{where}.radius")
    if z.expires_at is not None:
        if z.expires_at.tzinfo is None or z.expires_at.utcoffset() is None:
            raise invalid("no_time_zone", "expires_at needs a time zone (e.g. 2030-01-01T00:00:00Z): without one "
                          "it means a different moment on every machine", f"{where}.expires_at")
        now = now or datetime.now(UTC)
        if z.expires_at <= now:
            raise invalid("already_expired", f"expires_at {z.expires_at.isoformat()} has passed (now "
                          f"{now.isoformat(timespec='seconds')})", f"{where}.expires_at")


class JsonRequest(Request):
    """A request whose JSON body is read by pydantic's parser: Python's json module raises RecursionError on a
    deeply nested body, which FastAPI answers with an untyped 400. A body that streams past the limit is the
    413 here too: FastAPI would turn any error while reading it into a 400."""

    async def body(self) -> bytes:
        try:
            return await super().body()
        except BodyTooLargeError:
            raise StarletteHTTPException(413, "request bodies are limited to "
                                         f"{self.app.state.services.settings.max_body_bytes} bytes") from None

    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            try:
                self._json = pydantic_core.from_json(await self.body())
            except ValueError as exc:  # FastAPI turns exactly this type into its 422 (our invalid_request)
                raise json.JSONDecodeError(str(exc), "", 0) from None
        return self._json


class JsonRoute(APIRoute):
    """The routes with JSON bodies that FastAPI parses (all but the two hot ones, see ``HotRoute``): a body
    that says it is not JSON is refused as the hot routes refuse it (FastAPI would hand its bytes to the schema,
    and answer that a string is not an object)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        takes_json = self.body_field is not None

        async def route_handler(request: Request) -> Response:
            wrapped = JsonRequest(request.scope, request.receive)
            if takes_json:
                content_type = request.headers.get("content-type")
                # the body is read here only when the type is missing (it is cached for the handler)
                has_body = True if content_type else bool((await wrapped.body()).strip())
                check_json_content_type(content_type, has_body)
            return await handler(wrapped)

        return route_handler

