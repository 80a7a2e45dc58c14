"""The error statuses each route declares in the OpenAPI document, with what each means, in one place: a client
generated from the document (openapi-python-client, say) then knows every answer it can get."""

from __future__ import annotations

from typing import Any

from ..schemas.common import ErrorResponse

MEANING = {
    400: "a header was sent twice (X-API-Key)",
    401: "this write needs the X-API-Key header (the server runs with DRP_API_KEY)",
    403: "the X-API-Key header does not match",
    404: "the resource in the path (or a referenced id) does not exist",
    409: "the request conflicts with the resource's current state (see the error's code)",
    412: "If-Match does not match the current ETag",
    413: "the body is larger than DRP_MAX_BODY_BYTES (8 MiB by default)",
    422: "the request is invalid; `error.field` names the field",
    429: "too many at once (see the error's code); Retry-After says when to ask again",
    503: "the store cannot be used (see GET /readyz)",
}
WRITE = (400, 401, 403)  # what the API key can answer on every write


def errors(*codes: int, why: dict[int, str] | None = None) -> dict[int | str, dict[str, Any]]:
    """The ``responses`` of a route: each status with the typed error body and its meaning (``why``: this route's
    own meaning of a status, e.g. what a 409 conflicts with)."""
    why = why or {}
    return {code: {"model": ErrorResponse, "description": why.get(code, MEANING[code])}
            for code in sorted({*codes, *why})}
