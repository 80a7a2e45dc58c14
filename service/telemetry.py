"""Prometheus telemetry of the service: requests and latencies per route, batch sizes, queue depth. (``sim.metrics`` is
something else: the episode statistics of the benchmarks.)"""

from __future__ import annotations

import logging

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest


class Telemetry:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter("drp_requests_total", "HTTP requests", ["route", "method", "status"],
                                registry=self.registry)
        self.latency = Histogram("drp_request_seconds", "request latency", ["route", "method"],
                                 buckets=(0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1, 2.5),
                                 registry=self.registry)
        self.batch_sizes = Histogram("drp_batch_size", "items per micro-batch", ["batcher"],
                                     buckets=(1, 2, 4, 8, 16, 32, 64, 128, 256), registry=self.registry)
        self.queue_depth = Gauge("drp_queue_depth", "items waiting for a micro-batch", ["batcher"],
                                 registry=self.registry)

    def request(self, route: str, method: str, status: int, seconds: float) -> None:
        self.requests.labels(route, method, str(status)).inc()
        self.latency.labels(route, method).observe(seconds)

    def batch(self, name: str, size: int) -> None:
        self.batch_sizes.labels(name).observe(size)

    def render(self) -> bytes:
        return generate_latest(self.registry)


def log_to_stderr() -> None:
    """The ``service`` logger's lines (what a worker loaded, store errors) on stderr beside uvicorn's, once per
    process: uvicorn configures only its own loggers."""
    log = logging.getLogger("service")
    if not log.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s:     %(name)s: %(message)s"))  # uvicorn's look
        log.addHandler(handler)
        log.setLevel(logging.INFO)


class OneLineClientErrors(logging.Filter):
    """A client's malformed WebSocket frame (text that is not UTF-8) is the client's fault, and uvicorn logs each
    with a full traceback of its own decoder: a client could fill the log at the rate it sends frames. This keeps
    the line and drops the traceback."""

    MESSAGES = frozenset({"Invalid UTF-8 sequence received from client."})

    def filter(self, record: logging.LogRecord) -> bool:
        if record.msg in self.MESSAGES and record.exc_info:
            record.exc_info, record.exc_text = None, None
            record.levelno, record.levelname = logging.WARNING, "WARNING"
        return True


def quiet_client_errors() -> None:
    """Install ``OneLineClientErrors`` on uvicorn's error logger, once per process."""
    log = logging.getLogger("uvicorn.error")
    if not any(isinstance(f, OneLineClientErrors) for f in log.filters):
        log.addFilter(OneLineClientErrors())
