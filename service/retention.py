"""Retention: plans and episodes past their time to live, or beyond the caps, are deleted by a periodic sweep."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from datetime import UTC, datetime, timedelta

from .config import Settings
from .records import Purged
from .store import Store


class Retention:
    def __init__(self, settings: Settings, store: Store) -> None:
        self.settings = settings
        self.store = store
        self._sweeper: asyncio.Task[None] | None = None

    def purge(self, now: datetime | None = None) -> Purged:
        """Drop plans and episodes past their time to live or beyond the caps (DRP_PLAN_TTL_S, DRP_EPISODE_TTL_S,
        DRP_MAX_PLANS, DRP_MAX_EPISODES)."""
        now = now or datetime.now(UTC)
        s = self.settings
        return self.store.purge(now - timedelta(seconds=s.plan_ttl_s), now - timedelta(seconds=s.episode_ttl_s),
                                s.max_plans, s.max_episodes, now - timedelta(seconds=s.idempotency_ttl_s))

    async def _sweep(self) -> None:
        while True:
            try:
                await asyncio.to_thread(self.purge)
            except Exception:  # a failed sweep must not end the loop; the next one retries
                logging.getLogger("service").exception("retention sweep failed")
            await asyncio.sleep(self.settings.retention_sweep_s)

    def start(self) -> None:
        self._sweeper = asyncio.get_running_loop().create_task(self._sweep())

    async def stop(self) -> None:
        if self._sweeper is None:
            return
        self._sweeper.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._sweeper
