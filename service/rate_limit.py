"""A request rate limit per client: a token bucket per client address, ``DRP_RATE_LIMIT`` requests a second with
bursts of ``DRP_RATE_BURST``; past it a 429 with ``Retry-After``, before the request's body is read.

Why per address and not per API key: the service has one key (``DRP_API_KEY``), so a bucket per key would be one
bucket for every writer together, and a key a request merely claims cannot name a bucket (a client would get a
fresh one with each made-up key). Behind a proxy every request comes from the proxy's address; with
``DRP_TRUST_FORWARDED_FOR`` the client is the address the proxy appended to ``X-Forwarded-For`` (its last entry;
the entries before it are whatever the client sent). Each worker process keeps its own buckets, so a client whose
connections land on several workers gets up to that many times the rate: the limit is a flood guard, not a quota.
Health probes (``/healthz``, ``/readyz``, ``/metrics``) are never limited: an orchestrator must always see the
worker.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from typing import Any

from .errors import HttpError
from .validation import header_values

UNLIMITED_PATHS = frozenset({"/healthz", "/readyz", "/metrics"})
MAX_CLIENTS = 65_536  # buckets kept; the least recently seen client's goes first (it comes back with a full one)


class RateLimiter:
    def __init__(self, rate: float, burst: float, trust_forwarded_for: bool = False,
                 max_clients: int = MAX_CLIENTS) -> None:
        self.rate, self.burst = rate, max(burst, 1.0)
        self.trust_forwarded_for = trust_forwarded_for
        self.max_clients = max_clients
        self._buckets: OrderedDict[str, list[float]] = OrderedDict()  # client -> [tokens, when last counted]

    def wait(self, client: str, now: float | None = None) -> float:
        """Take one request from ``client``'s bucket: 0 when it may go, else the seconds until it could."""
        if self.rate <= 0:
            return 0.0
        now = time.monotonic() if now is None else now
        bucket = self._buckets.get(client)
        if bucket is None:
            if len(self._buckets) >= self.max_clients:
                self._buckets.popitem(last=False)
            bucket = self._buckets[client] = [self.burst, now]
        else:
            self._buckets.move_to_end(client)
        tokens = min(self.burst, bucket[0] + (now - bucket[1]) * self.rate)
        bucket[1] = now
        if tokens >= 1.0:
            bucket[0] = tokens - 1.0
            return 0.0
        bucket[0] = tokens
        return (1.0 - tokens) / self.rate

    def client_of(self, scope: dict[str, Any]) -> str:
        """The client's address: the connection's peer, or behind a trusted proxy the address it forwarded."""
        if self.trust_forwarded_for:
            forwarded = header_values(scope.get("headers") or [], b"x-forwarded-for")
            if forwarded:
                last = forwarded[-1].split(",")[-1].strip()
                if last:
                    return last
        peer = scope.get("client")
        return str(peer[0]) if peer else "unknown"

    def check(self, scope: dict[str, Any]) -> None:
        """Raise the 429 when the request's client is over its rate (health probes never are)."""
        if self.rate <= 0 or scope.get("path") in UNLIMITED_PATHS:
            return
        wait = self.wait(self.client_of(scope))
        if wait > 0:
            raise HttpError(429, "rate_limited", f"more than {self.rate:g} requests a second (bursts of "
                            f"{self.burst:g}) from this client (DRP_RATE_LIMIT, DRP_RATE_BURST); retry after the "
                            "Retry-After seconds", None, headers={"Retry-After": str(max(1, math.ceil(wait)))})
