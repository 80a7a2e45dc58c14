"""Pagination of the listings (``GET /v1/plans``, ``GET /v1/episodes``): newest first, by keyset.

A cursor is the (created_at, id) of the last item of the page before, opaque to clients (base64 of JSON). Keyset
rather than offset: a page stays correct while plans are added or purged in between, and each costs one index
range read however deep the listing goes.
"""

from __future__ import annotations

import base64
import binascii
import json
import re
from collections.abc import Callable
from typing import TypeVar

from fastapi import Query

from sim.domains.world_file import NAME_PATTERN

from .errors import invalid

Cursor = tuple[str, str]
T = TypeVar("T")

PAGE_LIMIT = Query(20, ge=1, le=100, description="items per page (1 to 100)")
PAGE_DOMAIN = Query(None, pattern=NAME_PATTERN, max_length=63, description="only this domain's items")
PAGE_CURSOR = Query(None, max_length=200, description="the `next_cursor` of the page before; omit for the first")


def make_cursor(created_at: str, ident: str) -> str:
    return base64.urlsafe_b64encode(json.dumps([created_at, ident]).encode()).decode().rstrip("=")


# What make_cursor writes: an ISO 8601 time and a 32-hex id. Anything else is refused before it reaches the store,
# where a lone surrogate could not be encoded (a 500) and a NUL is refused by PostgreSQL (a false store outage).
_CREATED_AT = re.compile(r"[0-9:.+TZ-]{0,40}")  # empty in rows older than the column
_IDENT = re.compile(r"[0-9a-f]{32}")


def read_cursor(cursor: str | None) -> Cursor | None:
    if cursor is None:
        return None
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4))
        pair = json.loads(raw)
        if (isinstance(pair, list) and len(pair) == 2 and all(isinstance(v, str) for v in pair)
                and _CREATED_AT.fullmatch(pair[0]) and _IDENT.fullmatch(pair[1])):
            return pair[0], pair[1]
    except (binascii.Error, ValueError, TypeError):
        pass
    raise invalid("bad_cursor", "cursor: not a cursor this service made (pass a page's next_cursor as it is)",
                  "cursor")


def one_page(fetch: Callable[[int, Cursor | None], list[T]], limit: int, cursor: str | None,
             key: Callable[[T], Cursor]) -> tuple[list[T], str | None]:
    """A page of at most ``limit`` items from ``fetch(count, after)`` (newest first) and the next page's cursor: one
    item more is fetched to tell whether there is a next page."""
    items = fetch(limit + 1, read_cursor(cursor))
    more = len(items) > limit
    items = items[:limit]
    return items, make_cursor(*key(items[-1])) if more else None
