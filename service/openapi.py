"""The OpenAPI document and the pages that show it (``/docs``, ``/redoc``), served without any outside host.

Swagger UI's and ReDoc's scripts come from the ``fastapi-offline`` package's files, served under ``/docs-assets``,
so the documentation works on a machine without internet access (FastAPI's defaults load them from a CDN, and
ReDoc's fonts from Google).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import fastapi_offline
from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse, Response
from fastapi.staticfiles import StaticFiles

from .rate_limit import UNLIMITED_PATHS

ASSETS = Path(fastapi_offline.__file__).parent / "static"
ASSETS_URL = "/docs-assets"
# ReDoc's sidebar shows its maker's logo from a CDN: the one outside host the page would ask (for a picture only)
REDOC_LOGO = "https://cdn.redoc.ly/redoc/logo-mini.svg"
BLANK_IMAGE = "data:image/gif;base64,R0lGODlhAQABAIAAAAAAAP///yH5BAEAAAAALAAAAAABAAEAAAIBRAA7"  # 1 x 1, clear
_BOUNDS = ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "multipleOf")


def integer_bounds(node: Any) -> Any:
    """FastAPI's OpenAPI model types every bound as a float, so a seed's ``< 2**63`` came out as
    ``9.223372036854776e+18``; whole-number bounds are written back as integers (2**63 is exact in a float, and
    every integer bound the schemas set is a power of two or small)."""
    if isinstance(node, dict):
        for key in _BOUNDS:  # a whole-number bound is written as one on any schema: 200, not 200.0
            if isinstance(node.get(key), float) and node[key].is_integer():
                node[key] = int(node[key])
        for value in node.values():
            integer_bounds(value)
    elif isinstance(node, list):
        for value in node:
            integer_bounds(value)
    return node


# The writes that take an Idempotency-Key (service.idempotency): (path, method) as the document names them
KEYED = {("/v1/plan", "post"), ("/v1/episodes", "post"), ("/v1/episodes/{episode_id}/step", "post"),
         ("/v1/episodes/step", "post"), ("/v1/costmaps/{costmap_id}/zones", "post"),
         ("/v1/costmaps/{costmap_id}/copy", "post")}
IDEMPOTENCY_KEY = {"name": "Idempotency-Key", "in": "header", "required": False, "schema": {
    "type": "string", "pattern": "^[!-~]{1,255}$"}, "description": "1 to 255 visible ASCII characters (a UUID): a "
    "retry with the same key and body gets the stored answer (with `Idempotency-Replayed: true`) and changes "
    "nothing; the same key with another body is a 422 naming this header. Kept DRP_IDEMPOTENCY_TTL_S (a day). The "
    "typed clients send one on every POST."}
ANY_ROUTE = {
    405: "another method than this path's (the `Allow` header lists them)",
    503: "the service cannot take the request now: its store is unavailable, or this worker's connections are full "
         "(DRP_MAX_CONNECTIONS); `Retry-After` says when to try again",
}
WITH_BODY = {415: "the body is compressed (Content-Encoding): the service never inflates a request"}
LIMITED = {429: "this client made more than DRP_RATE_LIMIT requests a second (`rate_limited`), or holds "
                "DRP_MAX_CONNECTIONS_PER_CLIENT connections (`too_many_connections`); `Retry-After` says when to "
                "try again"}


def declare_everything(doc: dict[str, Any]) -> dict[str, Any]:
    """What every route can answer but its own declaration does not say: 405 and 503 on any route, 429 on any but
    the health probes, 415 on a write with a body, the Idempotency-Key header on the writes that take it; each error
    in the service's envelope."""
    error = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}
    for path, item in doc.get("paths", {}).items():
        for method, op in item.items():
            if method not in ("get", "put", "post", "delete", "patch"):
                continue
            extra = {**ANY_ROUTE, **(WITH_BODY if "requestBody" in op else {}),
                     **({} if path in UNLIMITED_PATHS else LIMITED)}
            for code, meaning in extra.items():
                op.setdefault("responses", {}).setdefault(str(code), {"description": meaning, "content": error})
            if (path, method) in KEYED:
                op.setdefault("parameters", []).append(IDEMPOTENCY_KEY)
    return doc


def install(app: FastAPI) -> None:
    """``app.openapi`` with integer bounds, and the offline ``/docs`` and ``/redoc`` (the app is made with
    ``docs_url=None, redoc_url=None``)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = declare_everything(integer_bounds(get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes,
                tags=app.openapi_tags, servers=app.servers)))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    redoc_js = (ASSETS / "redoc.standalone.js").read_text(encoding="utf-8").replace(REDOC_LOGO, BLANK_IMAGE)

    @app.get(f"{ASSETS_URL}/redoc.standalone.js", include_in_schema=False)
    async def redoc_script() -> Response:  # before the mount, which would serve the file as it is
        return Response(redoc_js, media_type="text/javascript")

    app.mount(ASSETS_URL, StaticFiles(directory=ASSETS), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    async def swagger() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url=app.openapi_url or "/openapi.json", title=f"{app.title} - docs",
                                   swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
                                   swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
                                   swagger_favicon_url=f"{ASSETS_URL}/favicon.png",
                                   # no badge from validator.swagger.io: nothing outside is asked
                                   swagger_ui_parameters={"validatorUrl": None})

    @app.get("/redoc", include_in_schema=False)
    async def redoc() -> HTMLResponse:
        return get_redoc_html(openapi_url=app.openapi_url or "/openapi.json", title=f"{app.title} - ReDoc",
                              redoc_js_url=f"{ASSETS_URL}/redoc.standalone.js",
                              redoc_favicon_url=f"{ASSETS_URL}/favicon.png", with_google_fonts=False)
