"""Connection limits uvicorn does not enforce itself: a deadline for a request's headers, a pause limit between
body chunks, a deadline and a minimum average rate for the whole body, a cap on the size of the request line and
headers, a deadline for a connection that opens and never speaks, and a cap on the connections one client address
holds (``DRP_MAX_CONNECTIONS_PER_CLIENT``), so that one host's sockets cannot take every slot of a worker.

uvicorn's keep-alive timer only runs after a response, and any byte a client sends cancels it, so a client that
trickles a header byte every few seconds, or a body byte every 4 s, held its connection (and its slot) forever;
a 20 MB header was buffered whole. ``GuardedHttpToolsProtocol`` is uvicorn's own httptools protocol with three
timers and a byte count added; everything else (parsing, flow control, pipelining, keep-alive) is uvicorn's.

The limits are read from the environment (``Settings``) in each worker process, as the app's own settings are.
"""

from __future__ import annotations

import asyncio
from functools import lru_cache
from typing import Any

import uvicorn.protocols.http.httptools_impl as httptools_impl
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from .config import Settings

_FULL = (b'{"error": {"code": "too_many_connections", "message": "this worker holds DRP_MAX_CONNECTIONS open '
         b'connections; retry after the Retry-After seconds", "field": null}}')


async def connections_full(scope: dict[str, Any], receive: Any, send: Any) -> None:
    """What a worker answers past ``DRP_MAX_CONNECTIONS``: the API's error envelope with Retry-After, where uvicorn
    answers a plain-text "Service Unavailable" (its ``limit_concurrency``)."""
    await send({"type": "http.response.start", "status": 503, "headers": [
        (b"content-type", b"application/json"), (b"content-length", str(len(_FULL)).encode()),
        (b"retry-after", b"1"), (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": _FULL, "more_body": False})


# uvicorn's protocol looks its 503 app up in its module at each refused request: ours answers in its place (the
# only change to uvicorn's behaviour there; the limit and its count stay uvicorn's).
httptools_impl.service_unavailable = connections_full  # type: ignore[assignment]


BODY_GRACE_S = 5.0  # [O] a body's first seconds may be slow (a connection's start); the rate counts from then


@lru_cache(maxsize=1)
def _limits() -> Settings:
    return Settings()


_STATUS = {b"408": (b"Request Timeout", "request_timeout", b""),
           b"429": (b"Too Many Requests", "too_many_connections", b"retry-after: 1\r\n"),
           b"431": (b"Request Header Fields Too Large", "headers_too_large", b"")}


def _response(status: bytes, message: str) -> bytes:
    reason, code, extra = _STATUS[status]
    body = ('{"error": {"code": "%s", "message": "%s", "field": null}}' % (code, message)).encode()  # noqa: UP031
    return b"".join([b"HTTP/1.1 ", status, b" ", reason, b"\r\n", b"content-type: application/json\r\n", extra,
                     b"content-length: ", str(len(body)).encode(), b"\r\nconnection: close\r\n\r\n", body])


_open_by_client: dict[str, int] = {}  # this worker's open connections per peer address


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        s = _limits()
        self._header_timeout, self._body_timeout = s.header_timeout_s, s.body_timeout_s
        # a body must also come at a pace: a byte every few seconds resets the pause timer, but not these
        self._body_deadline, self._body_min_rate = s.body_deadline_s, s.body_min_rate
        self._body_started = 0.0
        self._body_bytes = 0
        self._max_header_bytes = s.max_header_bytes
        self._timer: asyncio.TimerHandle | None = None
        self._in_headers = True  # between the end of the last response (or the connection's start) and headers
        self._raw_header_bytes = 0  # bytes received while the headers are incomplete
        self._header_bytes = 0  # the request line and header fields, as parsed
        self._per_client = s.max_connections_per_client
        self._peer: str | None = None  # counted in _open_by_client while this connection is open

    # ---------------------------------------------------------------- timers
    def _arm(self, seconds: float, message: str) -> None:
        self._disarm()
        self._timer = self.loop.call_later(seconds, self._expire, message)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _expire(self, message: str) -> None:
        self._timer = None
        if self.transport.is_closing():
            return
        if self.cycle is None or not self.cycle.response_started:
            self.transport.write(_response(b"408", message))
        self.transport.close()

    def _refuse_headers(self) -> None:
        self._disarm()
        if not self.transport.is_closing():
            self.transport.write(_response(b"431", f"the request line and headers exceed {self._max_header_bytes} "
                                           "bytes"))
            self.transport.close()

    # ---------------------------------------------------------------- uvicorn's callbacks, extended
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        peer = transport.get_extra_info("peername")
        address = str(peer[0]) if isinstance(peer, tuple) and peer else None
        if self._per_client and address is not None:
            held = _open_by_client.get(address, 0)
            if held >= self._per_client:  # answered at once: no request of it is read
                transport.write(_response(b"429", f"this client holds {held} open connections to this worker, the "
                                          "most DRP_MAX_CONNECTIONS_PER_CLIENT allows; reuse one (keep-alive) or "
                                          "retry after the Retry-After seconds"))
                transport.close()
                return
            _open_by_client[address] = held + 1
            self._peer = address
        self._arm(self._header_timeout, f"no complete request headers within {self._header_timeout:g} s")

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        if self._peer is not None:
            left = _open_by_client.pop(self._peer, 1) - 1
            if left > 0:
                _open_by_client[self._peer] = left
            self._peer = None
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self.transport.is_closing():
            return
        super().data_received(data)
        if self._in_headers:
            self._raw_header_bytes += len(data)
            if self._raw_header_bytes > self._max_header_bytes:
                self._refuse_headers()
        elif self.cycle is not None and self.cycle.more_body and not self.cycle.response_complete:
            self._body_bytes += len(data)
            elapsed = self.loop.time() - self._body_started
            if elapsed > self._body_deadline:
                self._expire(f"the request body took more than {self._body_deadline:g} s (DRP_BODY_DEADLINE_S)")
            elif elapsed > BODY_GRACE_S and self._body_bytes < self._body_min_rate * elapsed:
                self._expire(f"the request body came at {self._body_bytes / elapsed:.0f} bytes/s, under the "
                             f"minimum {self._body_min_rate:g} (DRP_BODY_MIN_RATE)")
            else:
                self._arm(self._body_timeout, f"the request body paused for more than {self._body_timeout:g} s")

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._in_headers, self._raw_header_bytes, self._header_bytes = True, 0, 0

    def on_url(self, url: bytes) -> None:
        self._header_bytes += len(url)
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._header_bytes += len(name) + len(value) + 4
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._in_headers = False
        if self._header_bytes > self._max_header_bytes:
            self._refuse_headers()
            return
        self._disarm()
        super().on_headers_complete()
        self._body_started, self._body_bytes = self.loop.time(), 0
        if self.cycle is not None and self.cycle.more_body:
            self._arm(self._body_timeout, f"the request body paused for more than {self._body_timeout:g} s")

    def on_message_complete(self) -> None:
        self._disarm()
        super().on_message_complete()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._in_headers, self._raw_header_bytes = True, 0
            self._arm(self._header_timeout, f"no complete request headers within {self._header_timeout:g} s")
