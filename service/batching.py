"""Micro-batching: concurrent requests queue up and run as one call of a batched function.

Items wait in a list. A batch starts when ``max_size`` items wait, when the oldest has waited ``max_wait_ms``, or,
while a batch runs, as soon as it ends: whatever arrived meanwhile is the next batch, so under load the batch size
follows the load. ``max_wait_ms=0`` waits for no timer at all: the batch is what the event loop read in the same
iteration (every request parsed from the sockets that were ready together). Timers are worth avoiding: the event
loop's clock counts whole milliseconds, so even a 0.2 ms wait costs about one.

``fn(items)`` runs in one worker thread (the models are used by one thread at a time), or with ``inline=True`` on
the event loop itself, which saves two thread switches per batch where ``fn`` takes only tens of microseconds.
With ``enabled=False`` every item runs alone, for comparison. No ``asyncio.Queue`` and no per-item timeout: a
waiting item costs one future and one list slot.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Hashable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Generic, TypeVar

import numpy as np

T = TypeVar("T")
R = TypeVar("R")


class MicroBatcher(Generic[T, R]):
    def __init__(self, name: str, fn: Callable[[list[T]], list[R]], max_size: int, max_wait_ms: float,
                 enabled: bool = True, on_batch: Callable[[str, int], None] | None = None,
                 inline: bool = False, gather_ms: float = 0.0,
                 thread_setup: Callable[[], None] | None = None) -> None:
        self.name = name
        self.fn = fn
        self.max_size = max(1, max_size if enabled else 1)
        self.max_wait = max(0.0, max_wait_ms / 1000.0) if enabled else 0.0
        self.on_batch = on_batch
        self.inline = inline
        self.gather = max(0.0, gather_ms / 1000.0) if enabled else 0.0
        self._gather_until = 0.0  # after a batch: until then, wait for the clients it answered to come back
        self._expect = 0  # ... that is, for this many items
        self._pending: list[tuple[T, asyncio.Future[R]]] = []
        self._oldest = 0.0  # perf_counter() when the oldest pending item arrived
        self._timer: asyncio.Handle | None = None
        self._running = False
        self._loop: asyncio.AbstractEventLoop | None = None
        # thread_setup runs once in the batch thread: per-thread state such as torch's OpenMP thread count, which a
        # new thread does not inherit (it would start as many spinning OpenMP threads as there are cores)
        self._pool = None if inline else ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"batch-{name}",
                                                            initializer=thread_setup)

    @property
    def depth(self) -> int:
        return len(self._pending)

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()

    async def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        for _, fut in self._pending:
            if not fut.done():
                fut.set_exception(RuntimeError(f"the {self.name} batcher stopped"))
        self._pending.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    async def submit(self, item: T) -> R:
        loop = self._loop
        assert loop is not None, "batcher not started"
        fut: asyncio.Future[R] = loop.create_future()
        if not self._pending:
            self._oldest = time.perf_counter()
        self._pending.append((item, fut))
        self._schedule()
        return await fut

    def _schedule(self, after_batch: bool = False) -> None:
        """Start a batch now if one is due (items that waited out a running batch are), else make sure a timer
        will start it."""
        if self._running or not self._pending:
            return
        n = len(self._pending)
        if self._timer is not None:
            if n < self.max_size and not (self._gather_until and n >= self._expect):
                return
            self._timer.cancel()
            self._timer = None
        assert self._loop is not None
        now = time.perf_counter()
        if n < min(self._expect, self.max_size) and now < self._gather_until:
            self._timer = self._loop.call_later(self._gather_until - now, self._on_timer)
            return
        waited = now - self._oldest
        if after_batch or n >= self.max_size or 0 < self.max_wait <= waited or self._gather_until:
            self._gather_until = 0.0
            self._start_batch()
        elif self.max_wait == 0:  # after the callbacks already queued: the requests read in this loop iteration
            self._timer = self._loop.call_soon(self._on_timer)
        else:
            self._timer = self._loop.call_later(self.max_wait - waited, self._on_timer)

    def _on_timer(self) -> None:
        self._timer = None
        self._gather_until = 0.0
        if not self._running and self._pending:
            self._start_batch()

    def _start_batch(self) -> None:
        batch, self._pending = self._pending[:self.max_size], self._pending[self.max_size:]
        if self._pending:
            self._oldest = time.perf_counter()
        items = [b[0] for b in batch]
        if self.on_batch is not None:
            self.on_batch(self.name, len(items))
        if self.inline:
            try:
                self._finish(batch, self.fn(items), None)
            except Exception as exc:  # every waiter gets the error, the batcher lives on
                self._finish(batch, None, exc)
            self._schedule()
            return
        assert self._loop is not None and self._pool is not None
        self._running = True
        self._loop.run_in_executor(self._pool, self.fn, items).add_done_callback(
            lambda done: self._after_thread(batch, done))

    def _after_thread(self, batch: list[tuple[T, asyncio.Future[R]]], done: asyncio.Future[list[R]]) -> None:
        self._running = False
        if self.gather:  # the clients answered now will mostly be back within a few milliseconds
            self._expect = len(batch) + len(self._pending)
            self._gather_until = time.perf_counter() + self.gather
        exc = done.exception() if not done.cancelled() else RuntimeError(f"the {self.name} batch was cancelled")
        self._finish(batch, None if exc else done.result(), exc)
        self._schedule(after_batch=True)

    @staticmethod
    def _finish(batch: list[tuple[T, asyncio.Future[R]]], results: list[R] | None,
                exc: BaseException | None) -> None:
        if results is not None and len(results) != len(batch):
            exc, results = RuntimeError(f"batch function returned {len(results)} results for {len(batch)} items"), \
                None
        for k, (_, fut) in enumerate(batch):
            if fut.done():  # the waiter went away (client disconnected)
                continue
            if results is None:
                fut.set_exception(exc or RuntimeError("batch failed"))
            else:
                fut.set_result(results[k])


def groups(keys: Iterable[Hashable]) -> dict[Any, list[int]]:
    """Positions by key, keys in first-seen order: the jobs of a micro-batch that share one model pass."""
    out: dict[Any, list[int]] = {}
    for k, key in enumerate(keys):
        out.setdefault(key, []).append(k)
    return out


def split_rows(rows: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    """The rows of one concatenated pass, back to the jobs that sent ``sizes`` rows each (views, no copies; plain
    slices: ``np.split`` cost 30 µs for a batch of one)."""
    out, at = [], 0
    for size in sizes:
        out.append(rows[at:at + size])
        at += size
    return out
