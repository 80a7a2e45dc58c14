"""The service's costmaps: detection-risk grids in [0, 1] (row 0 = top of the map) with zones on top, and the
resource behind ``/v1/costmaps`` (``Costmaps``: the per-worker cache, uploads, zones, the installed defaults).

Effective map = max(base grid, rasterised active zones) (method.md §7). Scoring a path on it (method.md §6) is
``models.path_scoring.path_costs``, the one the benchmarks use; here only impassable zones are checked: they
invalidate any candidate that touches or enters one, by exact geometry (``models.path_validity``). Which "costmap"
module is which: ``docs/architecture.md``.
"""

from __future__ import annotations

import math
import re
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

import cv2
import numpy as np
from starlette.concurrency import run_in_threadpool

from models.costmap_planner import pixel_of
from models.path_validity import OFF, Obstacles

from .batching import MicroBatcher
from .byte_cache import ByteBoundedCache
from .config import Settings
from .errors import HttpError, invalid, not_found
from .grids import decode
from .idempotency import Once
from .records import Costmap, CostmapSummary, Receipt, costmap_etag, zone_etag
from .schemas.costmap import STORED, CostmapInfo, Zone, ZoneIn, ZoneInfo
from .served_models import HAZARD_SOURCE, DefaultGrid, ServedDomain, ServedModels
from .store import Store
from .store.base import ReceiptTakenError
from .validation import check_zone

__all__ = ["Costmap", "Costmaps", "active_zones", "blocked_by", "default_costmap_id", "effective_grid",
           "paper_costmap_id"]


def default_costmap_id(domain: str) -> str:
    return f"{domain}-default"


def paper_costmap_id(domain: str) -> str:
    """Where the paper's costmap (Algorithm 3) is served when the default is the hazard."""
    return f"{domain}-paper"


UPLOADED = "uploaded"  # the source of an uploaded grid (after HAZARD_SOURCE when it is a hazard)


def zone_mask(zone: Zone, rows: int, cols: int, resolution: float, grow: float = 0.0) -> np.ndarray:
    """Pixels whose centre lies inside the zone (world cells, y up); with ``grow`` (cells), every pixel that the
    zone widened by ``grow`` reaches, edges included (what a route on pixel centres must keep off)."""
    xs = (np.arange(cols) + 0.5) * resolution
    ys = (rows - 1 - np.arange(rows) + 0.5) * resolution
    if zone.shape == "circle":
        assert zone.center is not None and zone.radius is not None
        return np.hypot(xs[None, :] - zone.center[0], ys[:, None] - zone.center[1]) <= zone.radius + grow
    assert zone.points is not None
    pts = np.array([(x / resolution, rows - y / resolution) for x, y in zone.points], dtype=np.float64)
    mask = np.zeros((rows, cols), dtype=np.uint8)
    ring = [np.rint(pts * 16).astype(np.int32).reshape(-1, 1, 2)]
    cv2.fillPoly(mask, ring, 1, shift=4)
    if grow > 0:  # the outline too (a polygon thinner than a pixel has no pixel centre inside), then widened
        cv2.polylines(mask, ring, True, 1, thickness=1, shift=4)
        k = 2 * math.ceil(grow / resolution) + 1
        mask = cv2.dilate(mask, np.ones((k, k), np.uint8))
    return mask.astype(bool)


def zone_obstacles(width: float, height: float, zones: list[Zone]) -> Obstacles:
    """Zones as exact shapes with no keep-out (touching one is crossing it): what ``blocked_by`` checks."""
    discs = [(*z.center, z.radius, 0.0) for z in zones if z.shape == "circle"]  # type: ignore[misc]
    polygons = [(z.points, 0.0) for z in zones if z.shape == "polygon"]
    return Obstacles.of(width, height, discs, polygons,  # type: ignore[arg-type]
                        disc_labels=[z.id for z in zones if z.shape == "circle"],
                        polygon_labels=[z.id for z in zones if z.shape == "polygon"])


def active_zones(zones: list[Zone], now: datetime | None = None) -> list[Zone]:
    now = now or datetime.now(UTC)
    return [z for z in zones if z.expires_at is None or _aware(z.expires_at) > now]


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def effective_grid(cm: Costmap, now: datetime | None = None) -> tuple[np.ndarray, list[Zone]]:
    grid = cm.grid.copy()
    live = active_zones(cm.zones, now)
    rows, cols = grid.shape
    for z in live:
        m = zone_mask(z, rows, cols, cm.resolution)
        grid[m] = np.maximum(grid[m], 1.0 if z.impassable else z.cost)
    return grid, live


def blocked_by(paths: np.ndarray, width: float, height: float, hard: list[Zone]) -> np.ndarray:
    """Per path: does it touch or enter one of the zones ``hard`` (the impassable ones, where it is a check),
    exactly (segment against disc or polygon). (The cost itself is ``models.path_scoring.path_costs``, the scoring
    the benchmark and the costmap study use too.)"""
    if not hard:
        return np.zeros(len(paths), dtype=bool)
    margin, kind, _ = zone_obstacles(width, height, hard).segment_margins(paths)
    return ((margin <= 0) & (kind != OFF)).any(axis=1)  # off the map is the domain's rule to report, not a zone's


def zones_cut(start: np.ndarray, hideouts: np.ndarray, hard: list[Zone], obstacles: np.ndarray,
              resolution: float) -> tuple[Zone | None, list[int]]:
    """The impassable zone the start lies in (or None), and the hideouts no route reaches from the start around
    the impassable zones and the obstacles (``obstacles``: the grid's obstacle pixels), on the costmap's pixels."""
    rows, cols = obstacles.shape
    blocked = obstacles.copy()
    r, c = pixel_of(start, rows, cols, resolution)
    for z in hard:
        m = zone_mask(z, rows, cols, resolution)
        if m[r, c]:
            return z, []
        blocked |= m
    _, labels = cv2.connectedComponents((~blocked).astype(np.uint8), connectivity=8)

    def near(p: np.ndarray) -> set[int]:
        # a point next to an obstacle may sit on a pixel the coarse grid marks blocked: look one pixel around it
        i, j = pixel_of(p, rows, cols, resolution)
        return set(labels[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2].ravel().tolist()) - {0}

    mine = near(start)
    return None, [k for k, h in enumerate(hideouts) if not near(h) & mine]


def decode_grid(body: bytes, content_type: str, max_cells: int) -> np.ndarray:
    """The uploaded grid, its size checked before it is decoded (``service.grids``) and its values after."""
    grid = decode(body, content_type, max_cells)
    if grid.ndim != 2 or min(grid.shape) < 1:
        raise invalid("bad_grid", f"the grid must be 2-D, got shape {grid.shape}", "grid")
    if not np.isfinite(grid).all() or grid.min() < 0 or grid.max() > 1:
        raise invalid("bad_grid", "grid values must be finite and in [0, 1]", "grid")
    return grid


@dataclass(frozen=True)
class IfMatch:
    """An If-Match header, compared as RFC 9110 says: ``*`` matches any stored version (not a costmap that does not
    exist); otherwise a comma-separated list of entity tags, compared strongly, so a weak tag (``W/"..."``) never
    matches, nor does a tag of another costmap."""

    cid: str
    header: str
    anything: bool
    versions: frozenset[int]

    @classmethod
    def parse(cls, cid: str, header: str | None) -> IfMatch | None:
        if header is None:
            return None
        if header.strip() == "*":
            return cls(cid, header, True, frozenset())
        tags = [t.strip() for t in header.split(",")]  # costmap ids hold no comma, so neither do their tags
        parsed = [re.fullmatch(r'(W/)?"(.+)-v(\d{1,18})"', t) for t in tags]
        if not tags or any(m is None for m in parsed):
            raise HttpError(412, "etag_mismatch", f"If-Match {header[:200]} is not a list of ETags of costmap "
                            f"{cid!r}", "If-Match")
        return cls(cid, header, False, frozenset(int(m[3]) for m in parsed if m and not m[1] and m[2] == cid))

    def check(self, current: int | None) -> None:
        """Raise the 412 unless the stored version (None: no costmap) satisfies the header."""
        if current is not None and (self.anything or current in self.versions):
            return
        now = costmap_etag(self.cid, current) if current is not None else "(none: the costmap does not exist)"
        raise HttpError(412, "etag_mismatch", f"If-Match {self.header[:200]} does not match the current ETag {now}"
                        + (" (weak tags never match: If-Match compares strongly)" if "W/" in self.header else ""),
                        "If-Match")


class Costmaps:
    """Costmaps and their zones. The store is the truth; other worker processes may write it too. Costmaps are
    cached by version (one cheap version read per use), least recently used first out past DRP_COSTMAP_CACHE_MB,
    and so are their effective grids (zones rasterised)."""

    def __init__(self, settings: Settings, store: Store, served: ServedModels) -> None:
        self.settings = settings
        self.store = store
        self.served = served
        self._by_id = ByteBoundedCache[Costmap](settings.costmap_cache_mb * 2**20)
        self._effective = ByteBoundedCache[tuple[int, tuple[str, ...], np.ndarray, list[Zone]]](
            settings.costmap_cache_mb * 2**20)
        # The plan route's version reads: every plan request read in one event-loop iteration asks in one batch,
        # one read per costmap named, and off the event loop where a read is a network round trip (PostgreSQL: a
        # read per request on the loop held it for about a fifth of its time under 32 clients)
        self.versions: MicroBatcher[str, int | None] = MicroBatcher(
            "costmap_version", self._versions, 256, 0.0, settings.batching, inline=store.in_process)

    def _versions(self, cids: list[str]) -> list[int | None]:
        found = {cid: self.store.costmap_version(cid) for cid in dict.fromkeys(cids)}
        return [found[cid] for cid in cids]

    async def current(self, cid: str) -> Costmap:
        """``get`` for the plan route: the same copy, its version read through ``versions``."""
        return self._copy(cid, await self.versions.submit(cid))

    def install_default(self, dom: ServedDomain) -> None:
        """The domain's default costmap (the shipped hazard, else the paper's learned costmap, else obstacle-only),
        and beside a hazard default the paper's costmap as ``<domain>-paper``. The store records which grid it
        installed under each id; a restart replaces the grid (a new version, operators' zones kept) only when the
        shipped one changed since, so an operator's upload survives restarts."""
        self._install(default_costmap_id(dom.config.name), dom.config.name, dom.default_costmap)
        if dom.paper_costmap is not None:
            self._install(paper_costmap_id(dom.config.name), dom.config.name, dom.paper_costmap)

    def _install(self, cid: str, domain: str, shipped: DefaultGrid) -> None:
        grid, resolution, source = shipped.grid, shipped.resolution, shipped.source
        key = f"installed_default:{cid}"
        installed = self.store.get_meta(key)
        stored = self.store.get_costmap(cid)
        if installed is None and stored is not None:
            # a store from before this record: what it holds is the installed default unless an operator uploaded
            installed = source if stored.source.endswith(UPLOADED) else stored.source
        if stored is None:
            self.store.put_costmap(Costmap(cid, domain, grid, resolution, source=source), create_only=True)
        elif installed != source:
            self.store.update_costmap(cid, lambda cur: Costmap(cid, domain, grid, resolution, source=source,
                                                               zones=cur.zones if cur else []))
        if installed != source or self.store.get_meta(key) is None:
            self.store.set_meta(key, source)

    def get(self, cid: str) -> Costmap:
        """A copy the caller may change (write changes with ``update_costmap``)."""
        return self._copy(cid, self.store.costmap_version(cid))

    def _copy(self, cid: str, version: int | None) -> Costmap:
        """The cached costmap if it is at ``version`` (the store's, just read), else the store's; a copy."""
        cm = self._by_id.get(cid)
        if cm is None or cm.version != version:
            cm = self.store.get_costmap(cid)
            if cm is None:
                raise not_found("costmap", cid)
            self._by_id.put(cid, cm, cm.grid.nbytes)
        return Costmap(cm.id, cm.domain, cm.grid, cm.resolution, cm.version, cm.source, list(cm.zones),
                       cm.updated_at)

    def effective(self, cm: Costmap) -> tuple[np.ndarray, list[Zone]]:
        """The costmap with its live zones rasterised, recomputed only when the version or the live set changes."""
        live_ids = tuple(z.id for z in active_zones(cm.zones))
        hit = self._effective.get(cm.id)
        if hit is None or hit[0] != cm.version or hit[1] != live_ids:
            grid, live = effective_grid(cm)
            hit = (cm.version, live_ids, grid, live)
            self._effective.put(cm.id, hit, grid.nbytes)
        return hit[2], hit[3]

    def info(self, cm: Costmap | CostmapSummary) -> CostmapInfo:
        live = {z.id for z in active_zones(cm.zones)}
        zones = [ZoneInfo.model_validate({**z.model_dump(), "active": z.id in live, "etag": zone_etag(cm.id, z)},
                                         context=STORED) for z in cm.zones]
        rows, cols = (cm.grid.shape if isinstance(cm, Costmap) else (cm.rows, cm.cols))
        return CostmapInfo(id=cm.id, domain=cm.domain, version=cm.version, etag=cm.etag, source=cm.source,
                           rows=rows, cols=cols, resolution=cm.resolution, zones=zones, updated_at=cm.updated_at,
                           default=cm.id == default_costmap_id(cm.domain),
                           measure="hazard" if cm.source.startswith(HAZARD_SOURCE) else "risk")

    def list_infos(self) -> list[CostmapInfo]:
        return [self.info(cm) for cm in self.store.list_costmaps()]

    def update_costmap(self, cid: str, change: Callable[[Costmap | None], Costmap], if_match: str | None,
                       receipt: Callable[[Costmap], Receipt] | None = None) -> Costmap:
        """One read-modify-write against the stored version, under every worker's write lock, so concurrent
        writers never lose each other's changes, If-Match or not. If-Match is checked against the stored version
        inside that write (``IfMatch``): 412 when it fails. ``change`` sees the stored costmap and may raise an
        HttpError."""
        precondition = IfMatch.parse(cid, if_match)

        def checked(cur: Costmap | None) -> Costmap:
            if precondition is not None:
                precondition.check(cur.version if cur else None)
            return change(cur)

        stored = self.store.update_costmap(cid, checked, receipt)
        self._by_id.put(stored.id, stored, stored.grid.nbytes)
        return stored

    def write_once(self, once: Once, location: Callable[[Costmap], str],
             write: Callable[[Callable[[Costmap], Receipt]], Costmap]) -> Receipt:
        """A costmap write that happens once: ``write`` gets the receipt maker it must store with the write (a 201
        with ``CostmapInfo``, its ETag and ``Location``, made inside the write from what it stored). Returns that
        receipt, or the receipt of a duplicate that committed first."""
        made: list[Receipt] = []

        def receipt(cm: Costmap) -> Receipt:
            made.append(once.receipt(201, self.info(cm).model_dump_json().encode(),
                                     [("ETag", cm.etag), ("Location", location(cm))]))
            return made[-1]

        try:
            write(receipt)
        except ReceiptTakenError:
            return once.winner(self.store)
        return made[-1]

    def copy(self, source: str, target: str | None, once: Once | None = None) -> Costmap | Receipt:
        """``POST /v1/costmaps/{id}/copy``: a scratch copy with the zones, to try zones on without touching the
        shared costmap. 409 if ``target`` exists. With ``once``: its receipt, stored with the copy (``write_once``)."""
        target = target or f"{source}-copy-{uuid.uuid4().hex[:8]}"[-64:]

        def copy(receipt: Callable[[Costmap], Receipt] | None) -> Costmap:
            try:
                original = self.store.get_costmap(source)
                hazard = original is not None and original.source.startswith(HAZARD_SOURCE)
                made = self.store.copy_costmap(source, target, (HAZARD_SOURCE if hazard else "") +
                                               f"copy of {source}", receipt)
            except KeyError:
                raise not_found("costmap", source) from None
            if made is None:
                raise HttpError(409, "costmap_exists", f"costmap {target!r} exists already: choose another id, or "
                                "delete it first", "id")
            return made

        return copy(None) if once is None else self.write_once(once, lambda cm: f"/v1/costmaps/{cm.id}", copy)

    def delete(self, cid: str, if_match: str | None) -> None:
        """``DELETE /v1/costmaps/{id}``; a domain's default is refused (409): plans default to it."""
        cm = self.get(cid)
        if cid == default_costmap_id(cm.domain):
            raise HttpError(409, "default_costmap", f"{cid!r} is {cm.domain}'s default costmap and cannot be "
                            "deleted (upload a grid to replace it, or delete its zones)", None)
        precondition = IfMatch.parse(cid, if_match)
        if not self.store.delete_costmap(cid, precondition.check if precondition else None):
            raise not_found("costmap", cid)

    def put_grid(self, cid: str, domain: str, grid: np.ndarray, resolution: float,
                 if_match: str | None, measure: str = "risk") -> tuple[Costmap, bool]:
        """Upload a whole grid: the stored zones are kept (or none for a new costmap). A costmap keeps its domain
        (409 otherwise: its zones, and the plans that default to it, belong to that map). Also says whether the
        costmap is new."""
        created = False

        def change(cur: Costmap | None) -> Costmap:
            nonlocal created
            if cur is not None and cur.domain != domain:
                raise HttpError(409, "costmap_domain", f"costmap {cid!r} covers {cur.domain!r}, not {domain!r}: "
                                "upload a grid of that domain, or use another id", "domain")
            created = cur is None
            source = (HAZARD_SOURCE if measure == "hazard" else "") + UPLOADED
            return Costmap(cid, domain, grid, resolution, source=source, zones=cur.zones if cur else [])

        return self.update_costmap(cid, change, if_match), created

    async def upload(self, cid: str, domain: str, body: bytes, content_type: str, resolution: float | None,
                     if_match: str | None, measure: str = "risk") -> tuple[Costmap, bool]:
        """``PUT /v1/costmaps/{id}``: the body decoded and checked, its resolution fitted to the domain's map."""
        cfg = self.served.domain(domain).config
        # A worker thread: decoding a large grid takes up to a second of CPU that must not stall the event loop.
        grid = await run_in_threadpool(decode_grid, body, content_type, self.settings.max_costmap_cells)
        res = resolution or float(math.ceil(max(cfg.width / grid.shape[1], cfg.height / grid.shape[0])))
        if math.ceil(cfg.width / res) != grid.shape[1] or math.ceil(cfg.height / res) != grid.shape[0]:
            raise invalid("bad_grid", f"a {grid.shape[0]} x {grid.shape[1]} grid at {res:g} cells per pixel does not "
                          f"cover the {cfg.width} x {cfg.height} map", "grid")
        # the stored zones are kept
        return await run_in_threadpool(self.put_grid, cid, domain, grid, res, if_match, measure)

    def zone(self, dom: ServedDomain, z: ZoneIn, index: int | None = None) -> Zone:
        where = "zone" if index is None else f"zones.{index}"
        if z.shape == "polygon" and z.points is not None and len(z.points) > self.settings.max_polygon_vertices:
            raise invalid("too_many_vertices", f"polygon has {len(z.points)} vertices; the limit is "
                          f"{self.settings.max_polygon_vertices}", f"{where}.points")
        check_zone(dom.config, z, where)
        return Zone.model_validate({**z.model_dump(), "id": z.id or uuid.uuid4().hex[:12], "active": True})

    @staticmethod
    def _existing(cid: str, cur: Costmap | None) -> Costmap:
        if cur is None:  # deleted by another worker between our read and the write
            raise not_found("costmap", cid)
        return cur

    def _bounded_zones(self, zones: list[Zone], where: str) -> list[Zone]:
        """At most DRP_MAX_ZONES live zones; expired ones stay listed (``active: false``) until they would push
        the list past the limit, then the longest expired go first. Expired zones never block a live one."""
        limit = self.settings.max_zones
        live = {z.id for z in active_zones(zones)}
        if len(live) > limit:
            raise invalid("too_many_zones", f"{len(live)} live zones exceed the limit {limit}", where)
        expired = sorted((z for z in zones if z.id not in live), key=lambda z: _aware(z.expires_at))
        drop = {z.id for z in expired[:max(0, len(zones) - limit)]}
        return [z for z in zones if z.id not in drop]

    def set_zones(self, cid: str, zones: list[ZoneIn], if_match: str | None) -> Costmap:
        dom = self.served.domain(self.get(cid).domain)
        made = [self.zone(dom, z, i) for i, z in enumerate(zones)]
        ids = [z.id for z in made]
        if len(set(ids)) != len(ids):
            raise invalid("duplicate_zone_id", "zone ids must be unique within a costmap", "zones")
        kept = self._bounded_zones(made, "zones")

        def change(cur: Costmap | None) -> Costmap:
            cm = self._existing(cid, cur)
            cm.zones = kept
            return cm

        return self.update_costmap(cid, change, if_match)

    def add_zone(self, cid: str, zone: ZoneIn, if_match: str | None,
                 once: Once | None = None) -> tuple[Costmap, Zone] | Receipt:
        """One zone more; with ``once``, its receipt, stored with it (``write_once``)."""
        made = self.zone(self.served.domain(self.get(cid).domain), zone)

        def change(cur: Costmap | None) -> Costmap:
            cm = self._existing(cid, cur)
            if any(z.id == made.id for z in cm.zones):
                raise HttpError(409, "duplicate_zone_id", f"zone {made.id!r} already exists", "id")
            cm.zones = self._bounded_zones([*cm.zones, made], "zone")
            return cm

        if once is None:
            return self.update_costmap(cid, change, if_match), made
        return self.write_once(once, lambda _: f"/v1/costmaps/{cid}/zones/{made.id}",
                         lambda receipt: self.update_costmap(cid, change, if_match, receipt))

    def get_zone(self, cid: str, zone_id: str) -> ZoneInfo:
        cm = self.get(cid)
        for z in self.info(cm).zones:
            if z.id == zone_id:
                return z
        raise not_found("zone", zone_id)

    def delete_zone(self, cid: str, zone_id: str, if_match: str | None) -> Costmap:
        """Remove one zone. If-Match takes the zone's own ETag (``zones[].etag``), never the costmap's: a zone
        delete that reached the costmap's own route (a URL normaliser's doing) can then never match."""

        def change(cur: Costmap | None) -> Costmap:
            cm = self._existing(cid, cur)
            zone = next((z for z in cm.zones if z.id == zone_id), None)
            if zone is None:
                raise not_found("zone", zone_id)
            if if_match is not None and if_match.strip() != "*":
                tag = zone_etag(cid, zone)
                if tag not in (t.strip() for t in if_match.split(",")):
                    hint = (" (that is the costmap's ETag: a zone's delete takes the zone's own, zones[].etag)"
                            if re.search(r'-v\d+"', if_match) else "")
                    raise HttpError(412, "etag_mismatch", f"If-Match {if_match[:200]} does not match the zone's "
                                    f"ETag {tag}{hint}", "If-Match")
            cm.zones = [z for z in cm.zones if z.id != zone_id]
            return cm

        return self.update_costmap(cid, change, None)
