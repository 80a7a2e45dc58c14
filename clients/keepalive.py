"""One persistent HTTP/1.1 connection on the standard library's ``http.client``, for the client's stepping calls.

A stepping loop sends thousands of small requests a second; httpx spends about a millisecond of Python on each
(its request and response models, h11's state machine, the pool), ``http.client`` a fraction of that. The
connection carries the same headers (the API key) and sends headers and body in one write, so Nagle's algorithm
never holds the body back. ``PlannerClient`` uses it for ``step`` and ``step_many`` and keeps httpx for the rest
(and for everything when a custom httpx transport is given).
"""

from __future__ import annotations

import http.client
import threading
import urllib.parse


class KeepAliveConnection:
    def __init__(self, base_url: str, headers: dict[str, str], timeout: float) -> None:
        url = urllib.parse.urlsplit(base_url)
        self._https = url.scheme == "https"
        self._host, self._port, self._prefix = url.hostname or "127.0.0.1", url.port, url.path.rstrip("/")
        self._headers = {**headers, "Content-Type": "application/json", "Connection": "keep-alive"}
        self._timeout = timeout
        self._conn: http.client.HTTPConnection | None = None
        self._lock = threading.Lock()  # one request at a time on the one connection

    def post(self, path: str, body: bytes, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
        """Status and body. A connection the server closed while idle (keep-alive timeout) is reopened once (the
        request carries its Idempotency-Key in ``headers``, so a resend never counts twice); any other failure is
        raised (``OSError`` or ``http.client.HTTPException``) for the caller's retries."""
        with self._lock:
            for attempt in (0, 1):
                reused = self._conn is not None
                if self._conn is None:
                    cls = http.client.HTTPSConnection if self._https else http.client.HTTPConnection
                    self._conn = cls(self._host, self._port, timeout=self._timeout)
                try:
                    self._conn.request("POST", self._prefix + path, body, {**self._headers, **(headers or {})})
                    response = self._conn.getresponse()
                    data = response.read()
                    if response.getheader("connection", "").lower() == "close":
                        self._close()
                    return response.status, data
                except (OSError, http.client.HTTPException):
                    self._close()
                    if attempt or not reused:
                        raise
            raise AssertionError("unreachable")

    def _close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def close(self) -> None:
        with self._lock:
            self._close()
