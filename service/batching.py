"""Micro-batching: concurrent requests queue up and run as one call of a batched function.

A worker task takes the first waiting item, then collects more until ``max_size`` items or ``max_wait_ms`` have
passed, and runs ``fn(items)`` in a single worker thread (the models are used by one thread at a time). With
``enabled=False`` every item runs alone, for comparison.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Generic, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class MicroBatcher(Generic[T, R]):
    def __init__(self, name: str, fn: Callable[[list[T]], list[R]], max_size: int, max_wait_ms: float,
                 enabled: bool = True, on_batch: Callable[[str, int], None] | None = None) -> None:
        self.name = name
        self.fn = fn
        self.max_size = max(1, max_size if enabled else 1)
        self.max_wait = max_wait_ms / 1000.0 if enabled else 0.0
        self.on_batch = on_batch
        self._queue: asyncio.Queue[tuple[T, asyncio.Future[R]]] | None = None
        self._task: asyncio.Task[None] | None = None
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"batch-{name}")

    @property
    def depth(self) -> int:
        return self._queue.qsize() if self._queue is not None else 0

    async def start(self) -> None:
        self._queue = asyncio.Queue()
        self._task = asyncio.create_task(self._run(), name=f"batcher-{self.name}")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._pool.shutdown(wait=False, cancel_futures=True)

    async def submit(self, item: T) -> R:
        assert self._queue is not None, "batcher not started"
        fut: asyncio.Future[R] = asyncio.get_running_loop().create_future()
        await self._queue.put((item, fut))
        return await fut

    async def _run(self) -> None:
        assert self._queue is not None
        loop = asyncio.get_running_loop()
        while True:
            batch = [await self._queue.get()]
            deadline = time.perf_counter() + self.max_wait
            while len(batch) < self.max_size:
                remaining = deadline - time.perf_counter()
                if remaining <= 0:
                    if self._queue.empty():
                        break
                    batch.append(self._queue.get_nowait())
                    continue
                try:
                    batch.append(await asyncio.wait_for(self._queue.get(), remaining))
                except TimeoutError:
                    break
            items = [b[0] for b in batch]
            if self.on_batch is not None:
                self.on_batch(self.name, len(items))
            try:
                results = await loop.run_in_executor(self._pool, self.fn, items)
            except Exception as exc:  # every waiter gets the error, the batcher lives on
                for _, fut in batch:
                    if not fut.done():
                        fut.set_exception(exc)
                continue
            for (_, fut), res in zip(batch, results, strict=True):
                if not fut.done():
                    fut.set_result(res)
