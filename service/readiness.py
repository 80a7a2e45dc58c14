"""Readiness: what ``GET /readyz`` says of the store.

Every probe asks the store for one small read (``Store.check``): a store that stopped answering shows at once. The
check of every page (``Store.check_pages``; SQLite's ``quick_check``) costs time linear in the file's size (0.2 s
for 50,000 plans: ``benchmarks/store_writes.py``), and a proxy probes each replica every second with one second to
answer (``deploy/haproxy.cfg``). So it runs in a worker thread at most every ``DRP_STORE_PAGE_CHECK_S`` seconds,
started by the first probe after that time, and probes answer from its latest result meanwhile: a damaged page
shows within that time, and no probe waits for the scan. 0 runs it inside every probe.

A probe answers within ``DEADLINE_S`` whatever the store does: the small read runs in a worker thread, one at a
time (a probe that comes while one is out waits on that one), and a read that has not answered by then makes the
probe say so (503), where a PostgreSQL outage had kept every probe waiting for the pool's 30 s.
"""

from __future__ import annotations

import asyncio
import logging
import time

from .store import Store

DEADLINE_S = 0.8  # [O] under HAProxy's 1 s check timeout (deploy/haproxy.cfg), so the proxy hears a 503


class StoreReadiness:
    def __init__(self, store: Store, page_check_s: float) -> None:
        self.store = store
        self.page_check_s = page_check_s
        self._pages: str | None = None  # the store opened, so its start-up check of every page passed
        self._pages_at = time.monotonic()
        self._scan: asyncio.Task[None] | None = None
        self.logged: str | None = None  # the problem /readyz last wrote to the log
        self._read: asyncio.Future[str | None] | None = None  # the small read in flight

    async def problem(self) -> str | None:
        """None if the store is fit to serve, else what is wrong with it; within ``DEADLINE_S``."""
        if self._read is None or self._read.done():
            self._read = asyncio.ensure_future(asyncio.to_thread(self.store.check))
        try:
            now = await asyncio.wait_for(asyncio.shield(self._read), DEADLINE_S)
        except TimeoutError:
            return f"the store did not answer a small read within {DEADLINE_S:g} s"
        if now is not None:
            return now
        if self.page_check_s == 0:
            return await asyncio.to_thread(self.store.check_pages)
        if self._scan is None and time.monotonic() - self._pages_at >= self.page_check_s:
            self._scan = asyncio.get_running_loop().create_task(self._check_pages())
        return self._pages

    async def _check_pages(self) -> None:
        try:
            self._pages = await asyncio.to_thread(self.store.check_pages)
        except Exception as exc:  # the check itself failed: the store is unfit until a later check passes
            logging.getLogger("service").exception("the store's page check failed")
            self._pages = f"the page check failed: {exc}"
        finally:
            self._pages_at = time.monotonic()
            self._scan = None

    async def stop(self) -> None:
        if self._scan is not None:
            self._scan.cancel()
            await asyncio.gather(self._scan, return_exceptions=True)
