"""The ``Services`` container: one per app, built from its ``Settings``, wiring the resource modules together.

Each resource module owns its store calls and, where it has one, its micro-batcher: ``planning`` (``/v1/plan``),
``costmaps`` (``/v1/costmaps``), ``episodes`` (``/v1/episodes``, ``/v1/policy/act``), ``retention`` (the sweep),
over ``served_models`` (what each domain loads). The routers and ``fastlane`` only translate HTTP to their methods.
"""

from __future__ import annotations

import asyncio
import gc
import logging
from collections.abc import Callable
from typing import Any, TypeVar

import torch
from starlette.concurrency import run_in_threadpool

from .bundle_sync import BundleSync
from .config import Settings
from .costmaps import Costmaps
from .episodes import Episodes
from .evaluations import Evaluations
from .fit_jobs import FitJobs
from .path_scores import PathScores
from .planning import Planning
from .rate_limit import RateLimiter
from .readiness import StoreReadiness
from .reports import Reports
from .retention import Retention
from .served_models import ServedModels
from .store import open_store
from .telemetry import Telemetry
from .world_uploads import WorldUploads

T = TypeVar("T")
# [O] Reads of stored pages at once per worker, each in a worker thread: on the event loop, 32 clients listing pages
# delayed /readyz by 2-3 s (past HAProxy's one second: a probe took both replicas out); in unbounded threads, their
# contention for the GIL still delayed it by most of a second (ad hoc, SQLite, 300 plans of 100 a page).
READ_SLOTS = 2


class Services:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        torch.set_num_threads(settings.torch_threads)
        self.telemetry = Telemetry()
        self.store = open_store(settings)  # first: a store that cannot be used stops the start before any load
        self.served = ServedModels(settings.domains, settings.bundles_dir, settings.planner_precision)
        self.costmaps = Costmaps(settings, self.store, self.served)
        for dom in self.served.domains.values():
            self.costmaps.install_default(dom)
        self.path_scores = PathScores(self.served, self.costmaps)
        self.reports = Reports(settings, self.store, self.served, self.costmaps)
        self.planning = Planning(settings, self.store, self.served, self.costmaps, self.telemetry)
        self.episodes = Episodes(settings, self.store, self.served, self.planning, self.telemetry)
        self.evaluations = Evaluations(settings, self.store, self.served, self.planning)
        self.retention = Retention(settings, self.store)
        self.world_uploads = WorldUploads(settings, self.store, self.served)
        self.bundles = BundleSync(settings, self.store, self.served, self.costmaps)
        self.bundles.sync()  # the bundles fitted through the API, served from the first request on
        self.fit_jobs = FitJobs(settings, self.store, self.world_uploads, self.bundles)
        self.readiness = StoreReadiness(self.store, settings.store_page_check_s)
        self._read_slots = asyncio.Semaphore(READ_SLOTS)
        self.rate_limit = RateLimiter(settings.rate_limit, settings.rate_burst, settings.trust_forwarded_for)

    async def read(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)``, a read of stored items and their parsing, in a worker thread once one of the READ_SLOTS
        is free: the event loop keeps answering meanwhile."""
        async with self._read_slots:
            return await run_in_threadpool(fn, *args)

    def report(self) -> list[str]:
        """What this worker serves, for the start-up log: the models with their versions, the store, the settings
        that change answers or capacity (never the API key itself)."""
        s = self.settings
        lines = []
        for name in sorted(self.served.domains):
            models = ", ".join(f"{m.kind} {m.name} {m.version}{'' if m.trained else ' (stand-in)'}"
                               for m in self.served.models_of(name, self.served.domains[name]))
            lines.append(f"domain {name}: {models}")
        lines += [f"problem: {p}" for p in self.served.problems]
        counts = self.store.counts()
        lines.append(f"store {self.store.location}: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
        lines.append(f"settings: api key {'required for writes' if s.api_key else 'off (writes are open)'}, "
                     f"workers {s.workers}, batching {'on' if s.batching else 'off'} (plans {s.plan_batch_size}, "
                     f"steps {s.step_batch_size}), fast lane {'on' if s.fast_lane else 'off'}, samples "
                     f"{s.default_samples} (max {s.max_samples}), max hideouts {s.max_hideouts}, max zones "
                     f"{s.max_zones}, body limit {s.max_body_bytes} B, plan ttl {s.plan_ttl_s:g} s, episode ttl "
                     f"{s.episode_ttl_s:g} s, torch threads {s.torch_threads}")
        return lines

    async def start(self) -> None:
        log = logging.getLogger("service")
        for line in self.report():
            log.info(line)
        await self.planning.batcher.start()
        await self.episodes.batcher.start()
        await self.episodes.reads.start()
        await self.costmaps.versions.start()
        self.retention.start()
        self.bundles.start()
        if self.settings.max_running_fits > 0:
            self.fit_jobs.start_sweeping()
        # The loaded models leave ~300,000 long-lived objects; a full collection walks them all (about 100 ms, a
        # stall every few seconds under load). Frozen, they are skipped: the collector sees only what requests make.
        gc.collect()
        gc.freeze()

    async def stop(self) -> None:
        await self.retention.stop()
        await self.readiness.stop()
        await self.planning.batcher.stop()
        await self.episodes.batcher.stop()
        await self.episodes.reads.stop()
        await self.costmaps.versions.stop()
        await run_in_threadpool(self.evaluations.close)
        await run_in_threadpool(self.fit_jobs.close)
        await run_in_threadpool(self.bundles.stop)
        self.store.close()
        gc.unfreeze()  # an app dropped inside a longer-lived process (tests) must stay collectable
