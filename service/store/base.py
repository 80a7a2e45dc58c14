"""What every store backend offers (``Store``), the errors they raise, and the row conversions they share.

Two backends keep the same records with the same semantics: ``sqlite.SqliteStore`` (one file, the embedded
default) and ``postgres.PostgresStore`` (a shared PostgreSQL, for replicas on several machines). Both commit every
acknowledged write before the response leaves; costmap writes are compare-and-swap on the version and episode
steps compare-and-swap on the step count (and the path version); a micro-batch of plans or steps is one
transaction. ``tests/service/test_store_contract.py`` runs one suite against both.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Protocol

import numpy as np

from ..fast_json import dumps
from ..records import (
    ArchiveRecord,
    Costmap,
    CostmapSummary,
    EpisodeRecord,
    JobRow,
    PlanRecord,
    Purged,
    Receipt,
    ReportRecord,
)
from ..schemas.costmap import STORED, Zone


class StoreError(RuntimeError):
    """The store cannot be used: the message names it and the way out."""


class ReceiptTakenError(Exception):
    """A receipt of this scope and key was stored meanwhile (a duplicate request won): the write was rolled back;
    answer with the stored receipt."""


class VersionConflictError(Exception):
    def __init__(self, current: int) -> None:
        super().__init__(f"current version is {current}")
        self.current = current


class Store(Protocol):
    """The service's persistent state. Every method is safe to call from several threads, and from several
    processes (or machines, for PostgreSQL) sharing the same store."""

    location: str  # the file or the database, for messages (never a password)
    errors: tuple[type[Exception], ...]  # what a failing backend raises: the service answers 503 store_unavailable
    # calls run in this process (tens of µs): the service makes them on the event loop; else each is a network
    # round trip, made from a worker thread
    in_process: bool
    kind: str  # "sqlite" or "postgresql": what /readyz may say of the store (never where it lives)

    def check(self) -> str | None: ...  # None if the store answers now (one small read), else what is wrong
    def check_pages(self) -> str | None: ...  # None if every stored page reads back sound (slow: every page)
    def close(self) -> None: ...
    def get_meta(self, key: str) -> str | None: ...
    def set_meta(self, key: str, value: str) -> None: ...

    # Receipts (service.idempotency): every write below that takes one stores it in the write's own transaction;
    # a receipt whose (scope, key) is taken makes that write not happen (False, or ReceiptTakenError).
    def get_receipt(self, scope: str, key: str) -> Receipt | None: ...
    def get_receipts(self, scope: str, keys: list[str]) -> dict[str, Receipt]: ...

    def get_costmap(self, cid: str) -> Costmap | None: ...
    def costmap_version(self, cid: str) -> int | None: ...
    def copy_costmap(self, source: str, target: str, label: str,
                     receipt: Callable[[Costmap], Receipt] | None = None) -> Costmap | None: ...
    def delete_costmap(self, cid: str, check: Callable[[int], None] | None = None) -> bool: ...
    def list_costmaps(self) -> list[CostmapSummary]: ...
    def update_costmap(self, cid: str, change: Callable[[Costmap | None], Costmap],
                       receipt: Callable[[Costmap], Receipt] | None = None) -> Costmap: ...
    def put_costmap(self, cm: Costmap, expected_version: int | None = None,
                    create_only: bool = False) -> Costmap: ...

    def report_costmap(self, cid: str, add: list[ReportRecord], remove: list[str], change: ReportChange,
                       receipt: Callable[[Costmap], Receipt] | None = None) -> Reported: ...
    def list_reports(self, cid: str) -> list[ReportRecord]: ...
    def put_plans(self, plans: list[PlanRecord], receipts: list[Receipt | None] | None = None) -> list[bool]: ...
    def get_plan(self, pid: str) -> PlanRecord | None: ...
    def list_plans(self, domain: str | None, limit: int, after: tuple[str, str] | None) -> list[PlanRecord]: ...

    def put_episode(self, episode: EpisodeRecord, receipt: Receipt | None = None) -> bool: ...
    def get_episode(self, eid: str) -> EpisodeRecord | None: ...
    def get_episodes(self, eids: list[str]) -> dict[str, EpisodeRecord]: ...
    def list_episodes(self, domain: str | None, limit: int,
                      after: tuple[str, str] | None) -> list[EpisodeRecord]: ...
    def advance_episodes(self, updates: list[tuple[int, EpisodeRecord]], path_read_at: list[int] | None = None,
                         positions: list[tuple[float, float] | None] | None = None,
                         receipts: list[list[Receipt]] | None = None) -> list[bool]: ...
    def episode_positions(self, eid: str, after: int = -1) -> list[tuple[float, float]]: ...
    def delete_episode(self, eid: str) -> bool: ...

    # Jobs (service.evaluations in table "evaluations", service.fit_jobs in "fits"): ``claim_job`` stores a new
    # one, or takes over one that failed, was cancelled, or whose owner stopped updating it before
    # ``stale_before``, and returns what is stored (the caller runs it if the owner is its own); ``update_job``
    # writes only while the owner still holds it running.
    def get_job(self, table: str, job_id: str) -> JobRow | None: ...
    def list_jobs(self, table: str, subject: str | None, limit: int) -> list[JobRow]: ...
    def claim_job(self, table: str, job: JobRow, stale_before: str) -> JobRow: ...
    def update_job(self, table: str, job: JobRow) -> bool: ...
    def delete_job(self, table: str, job_id: str) -> bool: ...

    # Archives (service.archives): stored folders, immutable per (kind, name, version)
    def put_archive(self, rec: ArchiveRecord) -> bool: ...
    def get_archive(self, kind: str, name: str, version: str | None = None) -> ArchiveRecord | None: ...
    def latest_archives(self, kind: str) -> dict[str, tuple[str, dict[str, Any], str]]: ...

    def purge(self, plans_before: datetime, episodes_before: datetime, max_plans: int,
              max_episodes: int, receipts_before: datetime | None = None) -> Purged: ...
    def counts(self) -> dict[str, int]: ...


# ---------------------------------------------------------------------------------------------- shared rows
COSTMAP_COLUMNS = "id, domain, version, source, resolution, rows, cols, grid, zones, updated_at"


def costmap_from_row(row: tuple) -> Costmap:
    """A row of ``COSTMAP_COLUMNS``."""
    cid, domain, version, source, res, rows, cols, grid, zones, updated = row
    return Costmap(cid, domain, np.frombuffer(grid, dtype=np.float64).reshape(rows, cols).copy(), float(res),
                   int(version), source, [Zone.model_validate(z, context=STORED) for z in json.loads(zones)],
                   datetime.fromisoformat(updated))


def summary_from_row(row: tuple) -> CostmapSummary:
    """A row of ``COSTMAP_COLUMNS`` without ``grid``."""
    cid, domain, version, source, res, rows, cols, zones, updated = row
    return CostmapSummary(cid, domain, int(version), source, float(res), int(rows), int(cols),
                          [Zone.model_validate(z, context=STORED) for z in json.loads(zones)],
                          datetime.fromisoformat(updated))


def zones_text(zones: list[Zone]) -> str:
    return json.dumps([z.model_dump(mode="json") for z in zones])


def grid_of(cm: Costmap) -> np.ndarray:
    return np.ascontiguousarray(cm.grid, dtype=np.float64)


TRAIL_CHUNK = 32  # steps per row of episode_trails


def trail_entry(position: tuple[float, float] | None) -> str:
    """What a step appends to its episode's trail: "x,y;" (nothing for a step without a position)."""
    return f"{position[0]:.6g},{position[1]:.6g};" if position is not None else ""


def trail_positions(trail: str, after: int) -> list[tuple[float, float]]:
    pairs = [p.split(",") for p in trail.split(";")[after + 1:] if p]
    return [(float(x), float(y)) for x, y in pairs]


def listing(domain: str | None, domain_column: str, after: tuple[str, str] | None,
            mark: str) -> tuple[str, list[str]]:
    """The WHERE clause of a newest-first page (``mark``: the backend's parameter placeholder). The clauses are
    fixed text; the values travel as parameters."""
    clauses, args = [], []
    if domain is not None:
        clauses.append(f"{domain_column} = {mark}")
        args.append(domain)
    if after is not None:
        clauses.append(f"(created_at, id) < ({mark}, {mark})")
        args.extend(after)
    return ("WHERE " + " AND ".join(clauses)) if clauses else "", args


# ---------------------------------------------------------------------------------------------- receipts
RECEIPT_COLUMNS = "scope, key, fingerprint, status, body, headers, created_at"


def receipt_row(r: Receipt, now: str) -> tuple:
    return (r.scope, r.key, r.fingerprint, r.status, r.body, json.dumps(r.headers), now)


def receipt_from_row(row: tuple) -> Receipt:
    """A row of (scope, key, fingerprint, status, body, headers)."""
    scope, key, fingerprint, status, body, headers = row
    return Receipt(scope, key, fingerprint, int(status), bytes(body), tuple(tuple(h) for h in json.loads(headers)),
                   replayed=True)


def insert_receipt(db: Connection, mark: str, r: Receipt, now: str) -> bool:
    """Store a receipt in the caller's transaction; False (nothing stored) when its (scope, key) is taken."""
    return db.execute(_sql(f"INSERT INTO receipts ({RECEIPT_COLUMNS}) VALUES (?,?,?,?,?,?,?) "
                           "ON CONFLICT (scope, key) DO NOTHING", mark), receipt_row(r, now)).rowcount == 1


def store_receipt(db: Connection, mark: str, receipt: Callable[[Costmap], Receipt] | None, result: Costmap) -> None:
    """A costmap write's receipt, made from what the write stored; ``ReceiptTakenError`` (the caller's transaction
    rolls back) when a duplicate request stored its receipt first."""
    if receipt is not None and not insert_receipt(db, mark, receipt(result), datetime.now(UTC).isoformat()):
        raise ReceiptTakenError


# ---------------------------------------------------------------------------------------------- costmap writes
# Both backends run the same costmap writes, inside the caller's transaction and lock (SQLite: the writers' flock;
# PostgreSQL: the costmap's advisory lock). ``db`` is the open connection (sqlite3's and psycopg's both have
# ``execute(sql, args)``); ``mark`` is the backend's parameter placeholder, "?" or "%s".
class Connection(Protocol):
    def execute(self, sql: Any, args: Any = ..., /) -> Any: ...


def _sql(text: str, mark: str) -> str:
    """A statement written with "?" placeholders, in the backend's (none of these statements holds a "?" or "%")."""
    return text if mark == "?" else text.replace("?", mark)


def _read_costmap(db: Connection, mark: str, cid: str) -> Costmap | None:
    row = db.execute(_sql(f"SELECT {COSTMAP_COLUMNS} FROM costmaps WHERE id = ?", mark), (cid,)).fetchone()
    return costmap_from_row(row) if row else None


def first_version(db: Connection, mark: str, cid: str) -> int:
    """1, or one past the last version of a deleted costmap of that id: versions of an id never repeat, so an
    ETag (or another worker's cached copy) of the deleted one never matches its successor."""
    row = db.execute(_sql("SELECT value FROM meta WHERE key = ?", mark),
                     (f"deleted_costmap_version:{cid}",)).fetchone()
    return int(row[0]) + 1 if row else 1


def put_costmap_row(db: Connection, mark: str, cm: Costmap, expected_version: int | None, create_only: bool,
                    now: datetime, zones: str, grid: np.ndarray) -> Costmap:
    """Insert, or replace when ``expected_version`` matches (None: unconditional); ``create_only`` never replaces.
    Returns what is stored. ``zones`` and ``grid``: the costmap's, encoded (``zones_text``, ``grid_of``)."""
    cur = db.execute(_sql("SELECT version FROM costmaps WHERE id = ?", mark), (cm.id,)).fetchone()
    if cur is None:
        version = first_version(db, mark, cm.id)
        db.execute(_sql(f"INSERT INTO costmaps ({COSTMAP_COLUMNS}) VALUES (?,?,?,?,?,?,?,?,?,?)", mark),
                   (cm.id, cm.domain, version, cm.source, cm.resolution, *grid.shape, grid.tobytes(), zones,
                    now.isoformat()))
    else:
        if create_only:
            return _read_costmap(db, mark, cm.id)  # type: ignore[return-value]  # the row exists: cur was read
        if expected_version is not None and cur[0] != expected_version:
            raise VersionConflictError(int(cur[0]))
        version = int(cur[0]) + 1
        db.execute(_sql("UPDATE costmaps SET domain=?, version=?, source=?, resolution=?, rows=?, cols=?, grid=?, "
                        "zones=?, updated_at=? WHERE id=? AND version=?", mark),
                   (cm.domain, version, cm.source, cm.resolution, *grid.shape, grid.tobytes(), zones,
                    now.isoformat(), cm.id, cur[0]))
    return Costmap(cm.id, cm.domain, grid, cm.resolution, version, cm.source, cm.zones, now)


def update_costmap_row(db: Connection, mark: str, cid: str, change: Callable[[Costmap | None], Costmap]) -> Costmap:
    """One read-modify-write: ``change`` gets the stored costmap (None if there is none) and returns what to store;
    it may raise to refuse the write, and nothing is written then."""
    current = _read_costmap(db, mark, cid)
    new = change(current)
    return put_costmap_row(db, mark, new, current.version if current else None, False, datetime.now(UTC),
                           zones_text(new.zones), grid_of(new))


def copy_costmap_row(db: Connection, mark: str, source: str, target: str, label: str) -> Costmap | None:
    """A new costmap ``target`` with ``source``'s grid and zones, at its first version, in one statement (the grid
    is copied inside the database, never decoded). None if ``target`` exists; KeyError if ``source`` does not."""
    if db.execute(_sql("SELECT 1 FROM costmaps WHERE id = ?", mark), (target,)).fetchone() is not None:
        return None
    copied = db.execute(_sql(f"INSERT INTO costmaps ({COSTMAP_COLUMNS}) SELECT ?, domain, ?, ?, resolution, rows, "
                             "cols, grid, zones, ? FROM costmaps WHERE id = ?", mark),
                        (target, first_version(db, mark, target), label, datetime.now(UTC).isoformat(),
                         source)).rowcount
    if copied == 0:
        raise KeyError(source)
    db.execute(_sql("INSERT INTO costmap_reports (costmap_id, report_id, body, created_at) SELECT ?, report_id, "
                    "body, created_at FROM costmap_reports WHERE costmap_id = ?", mark), (target, source))
    return _read_costmap(db, mark, target)


def delete_costmap_row(db: Connection, mark: str, cid: str, check: Callable[[int], None] | None) -> bool:
    """False if there is none. ``check`` (If-Match) sees the stored version and raises to refuse the delete. The
    deleted version is recorded, so that the id's next costmap starts past it (``first_version``)."""
    row = db.execute(_sql("SELECT version FROM costmaps WHERE id = ?", mark), (cid,)).fetchone()
    if row is None:
        return False
    if check is not None:
        check(int(row[0]))
    db.execute(_sql("DELETE FROM costmaps WHERE id = ?", mark), (cid,))
    db.execute(_sql("DELETE FROM costmap_reports WHERE costmap_id = ?", mark), (cid,))
    db.execute(_sql("INSERT INTO meta VALUES (?, ?) ON CONFLICT (key) DO UPDATE SET value = excluded.value", mark),
               (f"deleted_costmap_version:{cid}", str(row[0])))
    return True


# ---------------------------------------------------------------------------------------------- reports
ReportChange = Callable[[Costmap, list[ReportRecord]], Costmap]


@dataclass(frozen=True)
class Reported:
    """What a write of reports did: the costmap as stored, which of the reports sent were new (a report id seen
    before is not counted twice), the reports it removed, and how many the costmap holds now."""

    costmap: Costmap
    added: list[bool]
    removed: list[ReportRecord]
    held: int


def list_report_rows(db: Connection, mark: str, cid: str) -> list[ReportRecord]:
    rows = db.execute(_sql("SELECT body FROM costmap_reports WHERE costmap_id = ? ORDER BY created_at, report_id",
                           mark), (cid,)).fetchall()
    return [ReportRecord.from_body(json.loads(r[0])) for r in rows]


def report_costmap_row(db: Connection, mark: str, cid: str, add: list[ReportRecord], remove: list[str],
                       change: ReportChange) -> Reported:
    """In one transaction: store the new reports (a taken id is left as it is), remove ``remove``, and, when either
    changed something, write ``change(costmap, every report now held)`` as the costmap's next version. KeyError if
    the costmap does not exist; ``change`` may raise to refuse the whole write."""
    current = _read_costmap(db, mark, cid)
    if current is None:
        raise KeyError(cid)
    added = [db.execute(_sql("INSERT INTO costmap_reports (costmap_id, report_id, body, created_at) VALUES "
                             "(?, ?, ?, ?) ON CONFLICT (costmap_id, report_id) DO NOTHING", mark),
                        (cid, r.report_id, json.dumps(r.body()), r.created_at)).rowcount == 1 for r in add]
    removed = []
    for rid in remove:
        row = db.execute(_sql("SELECT body FROM costmap_reports WHERE costmap_id = ? AND report_id = ?", mark),
                         (cid, rid)).fetchone()
        if row is not None:
            db.execute(_sql("DELETE FROM costmap_reports WHERE costmap_id = ? AND report_id = ?", mark), (cid, rid))
            removed.append(ReportRecord.from_body(json.loads(row[0])))
    if not any(added) and not removed:
        held = db.execute(_sql("SELECT count(*) FROM costmap_reports WHERE costmap_id = ?", mark), (cid,)).fetchone()
        return Reported(current, added, removed, int(held[0]))
    reports = list_report_rows(db, mark, cid)
    new = change(current, reports)
    stored = put_costmap_row(db, mark, new, current.version, False, datetime.now(UTC), zones_text(new.zones),
                             grid_of(new))
    return Reported(stored, added, removed, len(reports))


# ---------------------------------------------------------------------------------------------- jobs
# Evaluations and fits are jobs with one row layout, each in its own table (they are purged by different rules).
JOB_TABLES = {"evaluations": "plan_id", "fits": "world"}  # table: its subject's column
JOB_COLUMNS = "id, {subject}, status, owner, body, created_at, updated_at"


def _job_columns(table: str) -> str:
    return JOB_COLUMNS.format(subject=JOB_TABLES[table])  # fixed names, never input


def job_from_row(row: tuple) -> JobRow:
    return JobRow(row[0], row[1], row[2], row[3], json.loads(row[4]), row[5], row[6])


def get_job_row(db: Connection, mark: str, table: str, job_id: str) -> JobRow | None:
    row = db.execute(_sql(f"SELECT {_job_columns(table)} FROM {table} WHERE id = ?", mark), (job_id,)).fetchone()
    return None if row is None else job_from_row(row)


def list_job_rows(db: Connection, mark: str, table: str, subject: str | None, limit: int) -> list[JobRow]:
    where = f"WHERE {JOB_TABLES[table]} = ? " if subject is not None else ""
    args: tuple = (subject, limit) if subject is not None else (limit,)
    return [job_from_row(r) for r in db.execute(_sql(f"SELECT {_job_columns(table)} FROM {table} {where}"
                                                     "ORDER BY created_at DESC, id LIMIT ?", mark), args).fetchall()]


def claim_job_row(db: Connection, mark: str, table: str, job: JobRow, stale_before: str) -> JobRow:
    """Insert ``job``, or put it in the place of a failed or cancelled job of its id or of a running one last
    updated before ``stale_before`` (its owner stopped: killed, or its machine gone); one statement, so of two
    workers claiming at once exactly one wins. Returns the stored job, whoever owns it."""
    db.execute(_sql(f"INSERT INTO {table} ({_job_columns(table)}) VALUES (?, ?, ?, ?, ?, ?, ?) "
                    "ON CONFLICT (id) DO UPDATE SET status = excluded.status, owner = excluded.owner, "
                    "body = excluded.body, created_at = excluded.created_at, updated_at = excluded.updated_at "
                    f"WHERE {table}.status IN ('failed', 'cancelled') OR ({table}.status = 'running' AND "
                    f"{table}.updated_at < ?)", mark),
               (job.job_id, job.subject, job.status, job.owner, json.dumps(job.body), job.created_at,
                job.updated_at, stale_before))
    stored = get_job_row(db, mark, table, job.job_id)
    assert stored is not None, "inserted or kept in the statement above"
    return stored


def update_job_row(db: Connection, mark: str, table: str, job: JobRow) -> bool:
    """Write ``job``'s status and body if its owner still holds it running (False: deleted, or taken over)."""
    return db.execute(_sql(f"UPDATE {table} SET status = ?, body = ?, updated_at = ? WHERE id = ? AND owner = ? "
                           "AND status = 'running'", mark),
                      (job.status, json.dumps(job.body), job.updated_at, job.job_id, job.owner)).rowcount == 1


# ---------------------------------------------------------------------------------------------- archives
ARCHIVE_COLUMNS = "kind, name, version, archive, info, created_at"


def archive_from_row(row: tuple) -> ArchiveRecord:
    return ArchiveRecord(row[0], row[1], row[2], bytes(row[3]), json.loads(row[4]), row[5])


def put_archive_row(db: Connection, mark: str, rec: ArchiveRecord) -> bool:
    """Store one version of a folder; the same (kind, name, version) again is a no-op (a version is its sha256,
    so it is the same bytes). True when it was new."""
    return db.execute(_sql(f"INSERT INTO archives ({ARCHIVE_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?) "
                           "ON CONFLICT (kind, name, version) DO NOTHING", mark),
                      (rec.kind, rec.name, rec.version, rec.archive, json.dumps(rec.info), rec.created_at)
                      ).rowcount == 1


def get_archive_row(db: Connection, mark: str, kind: str, name: str, version: str | None) -> ArchiveRecord | None:
    """One version, or with ``version`` None the newest."""
    if version is not None:
        row = db.execute(_sql(f"SELECT {ARCHIVE_COLUMNS} FROM archives WHERE kind = ? AND name = ? AND version = ?",
                              mark), (kind, name, version)).fetchone()
    else:
        row = db.execute(_sql(f"SELECT {ARCHIVE_COLUMNS} FROM archives WHERE kind = ? AND name = ? "
                              "ORDER BY created_at DESC, version LIMIT 1", mark), (kind, name)).fetchone()
    return None if row is None else archive_from_row(row)


def latest_archive_rows(db: Connection, mark: str, kind: str) -> dict[str, tuple[str, dict[str, Any], str]]:
    """The newest version of every name of a kind: name -> (version, info, created_at), without the bytes."""
    rows = db.execute(_sql("SELECT name, version, info, created_at FROM archives WHERE kind = ? "
                           "ORDER BY name, created_at, version", mark), (kind,)).fetchall()
    return {name: (version, json.loads(info), created) for name, version, info, created in rows}


# ---------------------------------------------------------------------------------------------- episodes
# An episode row keeps what a step changes as columns (EPISODE_STATE) and the rest, which only a switch of plan
# changes (and with it the path version), as the JSON body. A step then reads four integers and writes them back:
# no JSON either way, once this worker has parsed the body of that (episode, path version).
EPISODE_STATE = "steps, waypoint_index, finished, path_version"


class EpisodeBodies:
    """Parsed episode bodies by (id, path version), least recently used out first. A body never changes under
    one path version (a switch of plan writes a new body with the next version), so an entry is never stale,
    whichever process wrote the row."""

    def __init__(self, size: int = 8192) -> None:
        self._size = size
        self._by_key: OrderedDict[tuple[str, int], EpisodeRecord] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, eid: str, path_version: int) -> EpisodeRecord | None:
        with self._lock:
            hit = self._by_key.get((eid, path_version))
            if hit is not None:
                self._by_key.move_to_end((eid, path_version))
            return hit

    def parse(self, body: str, path_version: int) -> EpisodeRecord:
        record = EpisodeRecord.from_body(json.loads(body))
        with self._lock:
            self._by_key[(record.episode_id, path_version)] = record
            while len(self._by_key) > self._size:
                self._by_key.popitem(last=False)
        return record

    def read(self, state_rows: list[tuple], bodies: Callable[[list[str]], list[tuple]]) -> dict[str, EpisodeRecord]:
        """Episodes from rows of (id, EPISODE_STATE); ``bodies(ids)`` fetches (id, EPISODE_STATE, body) rows for
        the ids whose body this worker has not parsed yet (their state is then taken from that same read)."""
        found, missing = {}, []
        for eid, steps, index, finished, version in state_rows:
            static = self.get(eid, version)
            if static is None:
                missing.append(eid)
            else:
                found[eid] = static.with_state(steps, index, finished, version)
        if missing:
            for eid, steps, index, finished, version, body in bodies(missing):
                found[eid] = self.parse(body, version).with_state(steps, index, finished, version)
        return found


def step_rows(updates: list[tuple[int, EpisodeRecord]], path_read_at: list[int] | None,
              positions: list[tuple[float, float] | None] | None) -> list[tuple]:
    """advance_episodes' rows: (steps, waypoint_index, finished, path_version, body or None, id, steps read,
    path version read, trail entry, trail chunk); the body only where the path version changes (a switch of
    plan). A step's position goes to chunk (steps read) // TRAIL_CHUNK of the episode's trail: appending to a row
    of at most TRAIL_CHUNK entries costs the same at every step, where one growing text rewrote kilobytes (and
    SQLite's overflow pages) by the end of an episode."""
    versions = path_read_at if path_read_at is not None else [ep.path_version for _, ep in updates]
    where = positions if positions is not None else [None] * len(updates)
    return [(ep.steps, ep.waypoint_index, ep.finished, ep.path_version,
             dumps(ep.body()) if ep.path_version != v else None, ep.episode_id, read_at, v, trail_entry(p),
             read_at // TRAIL_CHUNK)
            for (read_at, ep), v, p in zip(updates, versions, where, strict=True)]
