"""Writes that happen once: the ``Idempotency-Key`` request header (IETF httpapi draft) and a step's
``expected_step``.

A POST that creates or advances something (a plan, an episode, a step, a zone, a copy) may carry a key of 1 to 255
visible ASCII characters; the typed clients send a fresh one on every such request and reuse it on a retry. The
answer is stored as a ``Receipt`` **in the same transaction as the write** (``service.store``), so the write and the
record of its answer exist together or not at all; there is no moment at which a retry could find the effect but
not the answer, or the answer but not the effect.

- The same key and the same request again: the stored answer, byte for byte, with ``Idempotency-Replayed: true``,
  and no second effect.
- The same key with a different request: 422 ``idempotency_key_reused``, naming the header.
- Two requests with one key at once: one write wins; the other answers with the winner's receipt (plans, episodes,
  zones, copies) or, for a step, with the 409 of a concurrent step (retried, it finds the receipt).
- Receipts are kept ``DRP_IDEMPOTENCY_TTL_S`` (a day), in the store: every replica sees them.

A key is unique within its scope: the method and the path (a step's: its episode's). A step's ``expected_step`` (the
episode's step count before it) is a key of its own: a repeat of a step that counted returns the stored answer.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .errors import invalid
from .records import Receipt

if TYPE_CHECKING:
    from .store import Store

HEADER = "Idempotency-Key"
_NAME = HEADER.lower().encode()
_KEY = re.compile(r"[\x21-\x7e]{1,255}")
REPLAYED = ("Idempotency-Replayed", "true")


@dataclass(frozen=True)
class Once:
    """A write's promise to happen once: its scope, its key and the fingerprint of what it asks."""

    scope: str
    key: str
    fingerprint: str

    def receipt(self, status: int, body: bytes, headers: Iterable[tuple[str, str]] = ()) -> Receipt:
        return Receipt(self.scope, self.key, self.fingerprint, status, body, tuple(headers))

    def check(self, stored: Receipt) -> Receipt:
        """A stored receipt of this key, if it answered the same request; 422 if another."""
        if stored.fingerprint != self.fingerprint:
            raise invalid("idempotency_key_reused", f"{HEADER} {self.key!r} was used for another request (another "
                          "body or path) in the last DRP_IDEMPOTENCY_TTL_S; send a new key for a new request", HEADER)
        return stored

    def winner(self, store: Store) -> Receipt:
        """The stored receipt of a duplicate whose write committed first (this write was refused for it)."""
        stored = store.get_receipt(self.scope, self.key)
        assert stored is not None  # a write is refused only for a receipt that is there
        return self.check(stored)


def fingerprint(*parts: bytes | str) -> str:
    digest = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        digest.update(len(data).to_bytes(8, "little"))
        digest.update(data)
    return digest.hexdigest()


def idempotency_key(headers: Iterable[tuple[bytes, bytes]]) -> str | None:
    """The request's key (None without one); 422 naming the header for a malformed or repeated one."""
    found = [v for k, v in headers if k.lower() == _NAME]
    if not found:
        return None
    value = found[0].decode("latin-1")
    if len(found) > 1 or _KEY.fullmatch(value) is None:
        raise invalid("bad_idempotency_key", f"{HEADER} must be one value of 1 to 255 visible ASCII characters "
                      "(a UUID, say)", HEADER)
    return value


def once_for(scope: str, headers: Iterable[tuple[bytes, bytes]], body: bytes) -> Once | None:
    key = idempotency_key(headers)
    return None if key is None else Once(scope, key, fingerprint(scope, body))


def replay(receipt: Receipt) -> tuple[int, bytes, dict[str, str]]:
    """A receipt as the routes send it: status, body, headers (marked when it is an earlier answer sent again)."""
    return receipt.status, receipt.body, {**dict(receipt.headers), **dict([REPLAYED] if receipt.replayed else [])}
