"""Learning from what users report: ``/v1/costmaps/{id}/reports``.

A report is one played episode: the evader's position at every step (sent, or a served episode's stored trail) and
whether each step was detected. Counted per pixel, it adds its steps and detected steps to the counts the shipped
hazard was estimated from (``models.hazard.RawCounts``), and the costmap's grid is estimated again from the sum,
with the hazard's own pooling: a new version, a new ETag. Beside reports, the shipped counts weigh at most
``models.hazard.REPORT_TRUST`` pooled steps a pixel: reports describe the world as it is now (new cameras), and a
build of thousands of episodes would outvote hundreds of them. The reports are kept with their counts, so that deleting
one subtracts exactly what it added, and a report sent again under its id counts once (the store writes the report
and the grid in one transaction: ``Store.report_costmap``). Zones stay the user's layer on top.
"""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
from starlette.concurrency import run_in_threadpool

from models.hazard import REPORT_TRUST, RawCounts, pixel_index

from .config import Settings
from .costmaps import Costmaps, IfMatch
from .errors import HttpError, invalid, not_found
from .records import Costmap, ReportRecord
from .schemas.report import ReportIn, ReportInfo, ReportList, ReportsAnswer, ReportsIn
from .served_models import HAZARD_SOURCE, ServedModels
from .store import Store


class Reports:
    def __init__(self, settings: Settings, store: Store, served: ServedModels, costmaps: Costmaps) -> None:
        self.settings = settings
        self.store = store
        self.served = served
        self.costmaps = costmaps

    def base_counts(self, cm: Costmap) -> RawCounts:
        """The counts a costmap's grid was estimated from: the shipped hazard's, for a hazard costmap of its shape
        (the default and its copies); any other costmap takes no reports (409)."""
        dom = self.served.domain(cm.domain)
        hazard = dom.hazard
        if (not cm.source.startswith(HAZARD_SOURCE) or hazard is None or hazard.counts is None
                or cm.grid.shape != hazard.rate.shape or cm.resolution != hazard.resolution):
            raise HttpError(409, "not_a_hazard", f"costmap {cm.id!r} is not a hazard estimated from counts (its "
                            f"source: {cm.source[:120]!r}); reports update {cm.domain}-default and its copies", None)
        return hazard.counts

    def visits(self, cm: Costmap) -> np.ndarray | None:
        """The pooled steps behind each pixel of a hazard costmap, its reports included (None for any other)."""
        try:
            base = self.base_counts(cm)
        except HttpError:
            return None
        return self.estimate(base, self.store.list_reports(cm.id))[1]

    @classmethod
    def estimate(cls, base: RawCounts, reports: list[ReportRecord]) -> tuple[np.ndarray, np.ndarray]:
        """(rate, pooled visits) from the shipped counts and the reports: with none, exactly what shipped; with
        some, the shipped counts weigh at most ``REPORT_TRUST`` pooled steps a pixel beside them."""
        if not reports:
            return base.rate()
        return base.rate(*cls.summed(base, reports), trust=REPORT_TRUST)

    @staticmethod
    def summed(base: RawCounts, reports: list[ReportRecord]) -> tuple[np.ndarray, np.ndarray]:
        """The steps and detected steps per pixel of ``reports``, on ``base``'s grid."""
        visits = np.zeros(base.visits.size)
        detected = np.zeros(base.visits.size)
        for r in reports:
            if r.pixels:
                px = np.asarray(r.pixels, dtype=np.int64)
                np.add.at(visits, px[:, 0], px[:, 1])
                np.add.at(detected, px[:, 0], px[:, 2])
        return visits.reshape(base.visits.shape), detected.reshape(base.visits.shape)

    def record(self, cm: Costmap, k: int, report: ReportIn) -> ReportRecord:
        """A report checked and counted: every field it names is one the 422 can point at."""
        where = f"reports.{k}"
        if report.trail is not None:
            trail, source = np.asarray(report.trail, dtype=np.float64).reshape(-1, 2), "trail"
        else:
            assert report.episode_id is not None  # the schema asks for one of the two
            if self.store.get_episode(report.episode_id) is None:
                raise not_found("episode", report.episode_id, f"{where}.episode_id")
            trail = np.asarray(self.store.episode_positions(report.episode_id), dtype=np.float64).reshape(-1, 2)
            source = f"episode:{report.episode_id}"
        n = len(trail)
        if n > self.settings.max_report_steps:
            raise invalid("too_many_steps", f"{n} steps exceed the limit {self.settings.max_report_steps}",
                          f"{where}.trail")
        if len(report.detected) != n:
            raise invalid("length_mismatch", f"detected has {len(report.detected)} entries for {n} steps of the "
                          f"{'trail' if source == 'trail' else 'stored trail'}", f"{where}.detected")
        cfg = self.served.domain(cm.domain).config
        off = np.flatnonzero((trail[:, 0] < 0) | (trail[:, 0] > cfg.width) | (trail[:, 1] < 0) |
                             (trail[:, 1] > cfg.height))
        if off.size:
            x, y = trail[off[0]]
            raise invalid("off_map", f"({x:g}, {y:g}) lies outside the {cfg.width} x {cfg.height} map",
                          f"{where}.trail.{off[0]}")
        seen = np.asarray(report.detected, dtype=np.float64)
        where_px = pixel_index(trail, cm.grid.shape, cm.resolution) if n else np.zeros(0, np.int64)
        pixels, inverse = np.unique(where_px, return_inverse=True)
        steps = np.bincount(inverse, minlength=len(pixels)).astype(np.int64)
        detected = np.bincount(inverse, weights=seen, minlength=len(pixels)).astype(np.int64)
        return ReportRecord(report_id=report.id, source=source, steps=n, detections=int(seen.sum()),
                            pixels=list(zip(pixels.tolist(), steps.tolist(), detected.tolist(), strict=True)),
                            created_at=datetime.now(UTC).isoformat())

    def regrid(self, base: RawCounts, if_match: str | None, cid: str):
        """The change the store applies with the reports: the grid estimated again from the shipped counts plus
        every report the costmap holds (checked against If-Match and the cap inside the write)."""
        cap = self.settings.max_reports
        precondition = IfMatch.parse(cid, if_match)

        def change(current: Costmap, reports: list[ReportRecord]) -> Costmap:
            if precondition is not None:
                precondition.check(current.version)
            if len(reports) > cap:
                raise HttpError(409, "too_many_reports", f"costmap {cid!r} would hold {len(reports)} reports; the "
                                f"limit is {cap} (DRP_MAX_REPORTS): delete some first", "reports")
            grid, _ = self.estimate(base, reports)
            return Costmap(current.id, current.domain, grid, current.resolution, source=current.source,
                           zones=current.zones)

        return change

    async def add(self, cid: str, body: ReportsIn, if_match: str | None) -> ReportsAnswer:
        """``POST /v1/costmaps/{id}/reports``: count the reports not counted before, in one write."""
        if len(body.reports) > self.settings.max_reports_per_call:
            raise invalid("too_many_reports", f"{len(body.reports)} reports exceed the limit "
                          f"{self.settings.max_reports_per_call} per call", "reports")
        ids: dict[str, int] = {}
        for k, r in enumerate(body.reports):
            if r.id in ids:
                raise invalid("duplicate_report_id", f"report id {r.id!r} appears twice (reports.{ids[r.id]} and "
                              f"reports.{k})", f"reports.{k}.id")
            ids[r.id] = k
        cm = self.costmaps.get(cid)
        base = self.base_counts(cm)
        records = await run_in_threadpool(lambda: [self.record(cm, k, r) for k, r in enumerate(body.reports)])
        try:
            done = await run_in_threadpool(self.store.report_costmap, cid, records, [],
                                           self.regrid(base, if_match, cid))
        except KeyError:
            raise not_found("costmap", cid) from None
        return ReportsAnswer(costmap=self.costmaps.info(done.costmap),
                             added=[r.report_id for r, new in zip(records, done.added, strict=True) if new],
                             already=[r.report_id for r, new in zip(records, done.added, strict=True) if not new],
                             reports=done.held)

    def list(self, cid: str) -> ReportList:
        self.costmaps.get(cid)  # 404 for a costmap that does not exist
        reports = self.store.list_reports(cid)
        return ReportList(items=[ReportInfo(id=r.report_id, source=r.source, steps=r.steps, detections=r.detections,
                                            pixels=len(r.pixels), created_at=r.created_at) for r in reports],
                          steps=sum(r.steps for r in reports), detections=sum(r.detections for r in reports))

    def delete(self, cid: str, report_id: str, if_match: str | None) -> Costmap:
        """``DELETE /v1/costmaps/{id}/reports/{report_id}``: its counts subtracted, the grid estimated again."""
        base = self.base_counts(self.costmaps.get(cid))
        try:
            done = self.store.report_costmap(cid, [], [report_id], self.regrid(base, if_match, cid))
        except KeyError:
            raise not_found("costmap", cid) from None
        if not done.removed:
            raise not_found("report", report_id)
        return done.costmap
