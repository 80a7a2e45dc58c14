"""The SQLite store, the embedded default: one file (WAL, synchronous=NORMAL) with costmaps and their zones, plans
and episodes.

Every acknowledged write is committed before the response leaves, so a restart, even after kill -9, keeps it.
Costmap writes are compare-and-swap on the version, which is what the API's If-Match/ETag exposes; episode steps
are compare-and-swap on the step count, so two steps of one episode at once cannot both count.

Several worker processes may share the file. Their write transactions take an exclusive ``flock`` on a lock file
beside it first: a writer that has to wait is woken the moment the other commits, where SQLite's own busy handler
would poll with sleeps of 1, 2, 5, 10 ... ms. Readers never wait (WAL).
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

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
from .base import (
    COSTMAP_COLUMNS,
    EPISODE_STATE,
    JOB_TABLES,
    EpisodeBodies,
    ReportChange,
    Reported,
    StoreError,
    claim_job_row,
    copy_costmap_row,
    costmap_from_row,
    delete_costmap_row,
    get_archive_row,
    get_job_row,
    grid_of,
    insert_receipt,
    latest_archive_rows,
    list_job_rows,
    list_report_rows,
    listing,
    put_archive_row,
    put_costmap_row,
    receipt_from_row,
    report_costmap_row,
    step_rows,
    store_receipt,
    summary_from_row,
    trail_positions,
    update_costmap_row,
    update_job_row,
    zones_text,
)

try:
    import fcntl
except ImportError:  # not POSIX (Windows): SQLite's busy handler alone serialises the writers there
    fcntl = None  # type: ignore[assignment]

SCHEMA = """
CREATE TABLE IF NOT EXISTS costmaps (
    id TEXT PRIMARY KEY, domain TEXT NOT NULL, version INTEGER NOT NULL, source TEXT NOT NULL,
    resolution REAL NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL, grid BLOB NOT NULL,
    zones TEXT NOT NULL, updated_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS plans (id TEXT PRIMARY KEY, domain TEXT NOT NULL, body TEXT NOT NULL,
    created_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS episodes (id TEXT PRIMARY KEY, body TEXT NOT NULL, updated_at TEXT NOT NULL,
    created_at TEXT NOT NULL DEFAULT '', domain TEXT NOT NULL DEFAULT '',
    steps INTEGER NOT NULL DEFAULT 0, waypoint_index INTEGER NOT NULL DEFAULT 1,
    finished INTEGER NOT NULL DEFAULT 0, path_version INTEGER NOT NULL DEFAULT 0);
DROP INDEX IF EXISTS plans_created;  -- plans_listed serves the retention sweep as well
CREATE INDEX IF NOT EXISTS episodes_updated ON episodes (updated_at);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS plans_listed ON plans (created_at, id);
CREATE INDEX IF NOT EXISTS plans_listed_by_domain ON plans (domain, created_at, id);
CREATE TABLE IF NOT EXISTS receipts (scope TEXT NOT NULL, key TEXT NOT NULL, fingerprint TEXT NOT NULL,
    status INTEGER NOT NULL, body BLOB NOT NULL, headers TEXT NOT NULL, created_at TEXT NOT NULL,
    PRIMARY KEY (scope, key));
CREATE INDEX IF NOT EXISTS receipts_created ON receipts (created_at);
CREATE TABLE IF NOT EXISTS costmap_reports (costmap_id TEXT NOT NULL, report_id TEXT NOT NULL, body TEXT NOT NULL,
    created_at TEXT NOT NULL, PRIMARY KEY (costmap_id, report_id));
CREATE TABLE IF NOT EXISTS evaluations (id TEXT PRIMARY KEY, plan_id TEXT NOT NULL, status TEXT NOT NULL,
    owner TEXT NOT NULL, body TEXT NOT NULL, created_at TEXT NOT NULL, updated_at TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS evaluations_updated ON evaluations (updated_at);
CREATE TABLE IF NOT EXISTS fits (id TEXT PRIMARY KEY, world TEXT NOT NULL, status TEXT NOT NULL,
    owner TEXT NOT NULL, body TEXT NOT NULL, created_at TEXT NOT NULL, updated_at TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS fits_listed ON fits (created_at, id);
CREATE TABLE IF NOT EXISTS archives (kind TEXT NOT NULL, name TEXT NOT NULL, version TEXT NOT NULL,
    archive BLOB NOT NULL, info TEXT NOT NULL, created_at TEXT NOT NULL, PRIMARY KEY (kind, name, version));
"""
# Episodes got a created_at column for their listing (older files are migrated at open, from the body's copy). A
# column rather than an index on the body's JSON: a step rewrites the body, and SQLite then recomputes every index
# on it, but never one on a column the step leaves alone.
EPISODES_LISTED = """
CREATE INDEX IF NOT EXISTS episodes_listed ON episodes (created_at, id);
"""
# What a step changes is in columns of its own (base.EPISODE_STATE; files from before are migrated at open, from
# the body): a step writes four integers, and compares-and-swaps on two of them, with no JSON. Where the evader
# was goes to episode_trails (TRAILS): a row per TRAIL_CHUNK steps, where a row per step doubled the store's time per
# step (its inserts dirtied pages all over the B-tree) and one text in the episode row grew past a page.
ADVANCE = """
UPDATE episodes SET steps = v.steps, waypoint_index = v.waypoint_index, finished = v.finished,
    path_version = v.path_version, body = coalesce(v.body, episodes.body), updated_at = ?1
FROM (SELECT value ->> 0 AS steps, value ->> 1 AS waypoint_index, value ->> 2 AS finished,
             value ->> 3 AS path_version, value ->> 4 AS body, value ->> 5 AS id, value ->> 6 AS read_at,
             value ->> 7 AS path_read_at FROM json_each(?2)) AS v
WHERE episodes.id = v.id AND episodes.steps = v.read_at AND episodes.path_version = v.path_read_at
RETURNING episodes.id"""
ADVANCE_ONE = """
UPDATE episodes SET steps = ?, waypoint_index = ?, finished = ?, path_version = ?, body = coalesce(?, body),
    updated_at = ? WHERE id = ? AND steps = ? AND path_version = ?"""
APPEND_TRAILS = """
INSERT INTO episode_trails (episode_id, chunk, positions)
SELECT value ->> 0, value ->> 1, value ->> 2 FROM json_each(?) WHERE true
ON CONFLICT (episode_id, chunk) DO UPDATE SET positions = positions || excluded.positions"""
# A step's position, for watching it: rows of up to TRAIL_CHUNK "x,y;" entries (whole cells, as the simulator keeps
# positions), appended in the step's own transaction, only for a step that counted; deleted with the episode.
TRAILS = """
CREATE TABLE IF NOT EXISTS episode_trails (episode_id TEXT NOT NULL, chunk INTEGER NOT NULL,
    positions TEXT NOT NULL, PRIMARY KEY (episode_id, chunk));
CREATE TRIGGER IF NOT EXISTS episode_trails_go AFTER DELETE ON episodes
    BEGIN DELETE FROM episode_trails WHERE episode_id = old.id; END;
"""
EPISODE_STATE_COLUMNS = {"domain": "TEXT NOT NULL DEFAULT ''", "steps": "INTEGER NOT NULL DEFAULT 0",
                         "waypoint_index": "INTEGER NOT NULL DEFAULT 1", "finished": "INTEGER NOT NULL DEFAULT 0",
                         "path_version": "INTEGER NOT NULL DEFAULT 0"}


class SqliteStore:
    errors: tuple[type[Exception], ...] = (sqlite3.DatabaseError,)
    in_process = True
    kind = "sqlite"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.location = str(self.path)
        way_out = (f"move {self.path} (and its -wal and -shm files) aside to start with an empty store, or point "
                   "DRP_DATA_DIR at a writable folder")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._lockfile = open(self.path.with_name(self.path.name + ".writelock"), "a+b")  # noqa: SIM115
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            # NORMAL in WAL mode: a commit is in the OS's hands before the response leaves, so a killed process
            # (even kill -9) loses nothing acknowledged; only an OS crash or power loss could drop the last commits.
            # FULL would fsync every episode step.
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA busy_timeout=10000")  # several worker processes may share the file
            self._lock = threading.Lock()
            self._bodies = EpisodeBodies()
            with self._write():
                self._db.executescript(SCHEMA)
                columns = {row[1] for row in self._db.execute("PRAGMA table_info(episodes)")}
                if "created_at" not in columns:
                    self._db.executescript("BEGIN; ALTER TABLE episodes ADD COLUMN created_at TEXT NOT NULL "
                                           "DEFAULT ''; UPDATE episodes SET created_at = coalesce(json_extract(body, "
                                           "'$.created_at'), ''); COMMIT;")
                self._db.executescript(TRAILS)
                if "steps" not in columns:
                    self._db.execute("BEGIN")
                    for name, kind in EPISODE_STATE_COLUMNS.items():
                        self._db.execute(f"ALTER TABLE episodes ADD COLUMN {name} {kind}")  # fixed names
                    self._db.execute("UPDATE episodes SET domain = json_extract(body, '$.domain'), steps = "
                                     "json_extract(body, '$.steps'), waypoint_index = json_extract(body, "
                                     "'$.waypoint_index'), finished = json_extract(body, '$.finished'), "
                                     "path_version = coalesce(json_extract(body, '$.path_version'), 0)")
                    self._db.execute("COMMIT")
                if "trail" in columns:  # a file from when the trail was one text in the row: chunk -1 sorts first
                    self._db.executescript("BEGIN; INSERT OR IGNORE INTO episode_trails SELECT id, -1, trail FROM "
                                           "episodes WHERE trail != ''; ALTER TABLE episodes DROP COLUMN trail; "
                                           "COMMIT;")
                self._db.executescript(EPISODES_LISTED)
            problem = self.check_pages()
        except (sqlite3.Error, OSError) as exc:  # SQLite's own messages name no file
            raise StoreError(f"cannot open the store {self.path}: {exc}; {way_out}") from None
        if problem is not None:
            self.close()
            raise StoreError(f"the store {self.path} is damaged ({problem}); {way_out}")

    def check(self) -> str | None:
        """None if the store answers a small read now, else SQLite's complaint."""
        try:
            with self._lock:
                self._db.execute("SELECT count(*) FROM meta").fetchone()
        except sqlite3.DatabaseError as exc:
            return str(exc)
        return None

    def check_pages(self) -> str | None:
        """None if SQLite's structural check passes, else its first complaint. It reads every page, so it also
        catches a damaged page that no query has touched yet. Its cost is linear in the file's size (retention
        bounds it; 0.2 s for 50,000 plans: ``benchmarks/store_writes.py``), so it reads on a connection of its own,
        read-only: in WAL mode it reads beside this process's writers instead of holding their lock throughout."""
        try:
            db = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True, timeout=10)
            try:
                row = db.execute("PRAGMA quick_check(1)").fetchone()
            finally:
                db.close()
        except sqlite3.DatabaseError as exc:
            return str(exc)
        return None if row and row[0] == "ok" else str(row[0] if row else "no answer")

    def close(self) -> None:
        with self._lock:
            self._db.close()
            self._lockfile.close()

    @contextlib.contextmanager
    def _write(self, transaction: bool = False) -> Iterator[sqlite3.Connection]:
        """This process's lock, then every process's write lock; with ``transaction``, one IMMEDIATE transaction
        that commits on success and rolls back on any error."""
        with self._lock:
            if fcntl is not None:
                fcntl.flock(self._lockfile, fcntl.LOCK_EX)
            try:
                if not transaction:
                    yield self._db
                    return
                self._db.execute("BEGIN IMMEDIATE")
                try:
                    yield self._db
                except BaseException:
                    self._db.execute("ROLLBACK")
                    raise
                self._db.execute("COMMIT")
            finally:
                if fcntl is not None:
                    fcntl.flock(self._lockfile, fcntl.LOCK_UN)

    def get_meta(self, key: str) -> str | None:
        with self._lock:
            row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return row[0] if row else None

    def set_meta(self, key: str, value: str) -> None:
        with self._write() as db:
            db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    # ------------------------------------------------------------------ receipts
    def get_receipt(self, scope: str, key: str) -> Receipt | None:
        return self.get_receipts(scope, [key]).get(key)

    def get_receipts(self, scope: str, keys: list[str]) -> dict[str, Receipt]:
        if not keys:
            return {}
        with self._lock:
            rows = self._db.execute("SELECT scope, key, fingerprint, status, body, headers FROM receipts WHERE "
                                    f"scope = ? AND key IN ({','.join('?' * len(keys))})", (scope, *keys)).fetchall()
        return {row[1]: receipt_from_row(row) for row in rows}

    # ------------------------------------------------------------------ costmaps
    def get_costmap(self, cid: str) -> Costmap | None:
        with self._lock:
            row = self._db.execute(f"SELECT {COSTMAP_COLUMNS} FROM costmaps WHERE id = ?", (cid,)).fetchone()
        return costmap_from_row(row) if row else None

    def costmap_version(self, cid: str) -> int | None:
        with self._lock:
            row = self._db.execute("SELECT version FROM costmaps WHERE id = ?", (cid,)).fetchone()
        return int(row[0]) if row else None

    def copy_costmap(self, source: str, target: str, label: str,
                     receipt: Callable[[Costmap], Receipt] | None = None) -> Costmap | None:
        """``base.copy_costmap_row`` under the writers' lock (with its receipt, in the same transaction)."""
        with self._write(transaction=True) as db:
            made = copy_costmap_row(db, "?", source, target, label)
            if made is not None:
                store_receipt(db, "?", receipt, made)
            return made

    def delete_costmap(self, cid: str, check: Callable[[int], None] | None = None) -> bool:
        """False if there is none. ``check`` (If-Match) sees the stored version inside the same transaction and
        raises to refuse the delete."""
        with self._write(transaction=True) as db:
            return delete_costmap_row(db, "?", cid, check)

    def list_costmaps(self) -> list[CostmapSummary]:
        """Every costmap's metadata and zones; the grids stay on disk (one is 8 MB at 1000 x 1000)."""
        with self._lock:
            rows = self._db.execute("SELECT id, domain, version, source, resolution, rows, cols, zones, updated_at "
                                    "FROM costmaps ORDER BY id").fetchall()
        return [summary_from_row(row) for row in rows]

    def update_costmap(self, cid: str, change: Callable[[Costmap | None], Costmap],
                       receipt: Callable[[Costmap], Receipt] | None = None) -> Costmap:
        """One read-modify-write of a costmap under every worker's write lock: ``change`` gets the stored costmap
        (None if there is none) and returns what to store. Two writers can therefore never both start from the
        same version, with or without If-Match. ``change`` may raise to refuse the write (an If-Match that the
        stored version does not satisfy: ``service.costmaps.IfMatch``), and nothing is written then."""
        with self._write(transaction=True) as db:
            stored = update_costmap_row(db, "?", cid, change)
            store_receipt(db, "?", receipt, stored)
            return stored

    def report_costmap(self, cid: str, add: list[ReportRecord], remove: list[str], change: ReportChange,
                       receipt: Callable[[Costmap], Receipt] | None = None) -> Reported:
        """``base.report_costmap_row`` under the writers' lock (with its receipt, in the same transaction)."""
        with self._write(transaction=True) as db:
            done = report_costmap_row(db, "?", cid, add, remove, change)
            store_receipt(db, "?", receipt, done.costmap)
            return done

    def list_reports(self, cid: str) -> list[ReportRecord]:
        with self._lock:
            return list_report_rows(self._db, "?", cid)

    def put_costmap(self, cm: Costmap, expected_version: int | None = None, create_only: bool = False) -> Costmap:
        """Insert, or replace when ``expected_version`` matches (None: unconditional). Returns what was stored."""
        now = datetime.now(UTC)
        zones, grid = zones_text(cm.zones), grid_of(cm)
        with self._write(transaction=True) as db:  # the version check and the write as one transaction
            return put_costmap_row(db, "?", cm, expected_version, create_only, now, zones, grid)

    # ------------------------------------------------------------------ plans and episodes
    def put_plans(self, plans: list[PlanRecord], receipts: list[Receipt | None] | None = None) -> list[bool]:
        """A micro-batch of plans, in one transaction; a plan with a receipt whose key is taken is not stored
        (its entry False)."""
        if not plans:
            return []
        now = datetime.now(UTC).isoformat()
        with self._write(transaction=True) as db:
            kept = [r is None or insert_receipt(db, "?", r, now) for r in (receipts or [None] * len(plans))]
            db.executemany("INSERT INTO plans VALUES (?,?,?,?)",
                           [(p.plan_id, p.domain, dumps(p.body()), now) for p, k in zip(plans, kept, strict=True)
                            if k])
        return kept

    def get_plan(self, pid: str) -> PlanRecord | None:
        with self._lock:
            row = self._db.execute("SELECT domain, body, created_at FROM plans WHERE id = ?", (pid,)).fetchone()
        return PlanRecord.from_body(pid, row[0], json.loads(row[1]), row[2]) if row else None

    def list_plans(self, domain: str | None, limit: int, after: tuple[str, str] | None) -> list[PlanRecord]:
        """Newest first; ``after``: the (created_at, id) of the last plan of the page before."""
        where, args = listing(domain, "domain", after, "?")
        with self._lock:
            rows = self._db.execute(f"SELECT id, domain, body, created_at FROM plans {where} "
                                    "ORDER BY created_at DESC, id DESC LIMIT ?", (*args, limit)).fetchall()
        return [PlanRecord.from_body(pid, dom, json.loads(body), created) for pid, dom, body, created in rows]

    def list_episodes(self, domain: str | None, limit: int, after: tuple[str, str] | None) -> list[EpisodeRecord]:
        """Newest first, as ``list_plans``."""
        where, args = listing(domain, "domain", after, "?")
        with self._lock:
            rows = self._db.execute(f"SELECT id, {EPISODE_STATE}, body FROM episodes {where} "
                                    "ORDER BY created_at DESC, id DESC LIMIT ?", (*args, limit)).fetchall()
        found = self._bodies.read([r[:5] for r in rows], lambda _: rows)
        return [found[r[0]] for r in rows]

    def put_episode(self, episode: EpisodeRecord, receipt: Receipt | None = None) -> bool:
        e = episode
        with self._write(transaction=True) as db:
            if receipt is not None and not insert_receipt(db, "?", receipt, datetime.now(UTC).isoformat()):
                return False
            db.execute(f"INSERT OR REPLACE INTO episodes (id, body, updated_at, created_at, domain, {EPISODE_STATE}) "
                       "VALUES (?,?,?,?,?,?,?,?,?)",
                       (e.episode_id, dumps(e.body()), datetime.now(UTC).isoformat(), e.created_at, e.domain,
                        e.steps, e.waypoint_index, e.finished, e.path_version))
        return True

    def get_episode(self, eid: str) -> EpisodeRecord | None:
        return self.get_episodes([eid]).get(eid)

    def get_episodes(self, eids: list[str]) -> dict[str, EpisodeRecord]:
        """The episodes of these ids that exist, by id, in one query (a batched step reads them all at once); a
        body is parsed once per worker and path version (``base.EpisodeBodies``)."""
        unique = list(dict.fromkeys(eids))
        if not unique:
            return {}

        def select(columns: str, ids: list[str]) -> list[tuple]:
            with self._lock:
                return self._db.execute(f"SELECT id, {columns} FROM episodes WHERE id IN ({','.join('?' * len(ids))})",
                                        ids).fetchall()

        return self._bodies.read(select(EPISODE_STATE, unique), lambda ids: select(f"{EPISODE_STATE}, body", ids))

    def advance_episodes(self, updates: list[tuple[int, EpisodeRecord]], path_read_at: list[int] | None = None,
                         positions: list[tuple[float, float] | None] | None = None,
                         receipts: list[list[Receipt]] | None = None) -> list[bool]:
        """(the step count it was read at, its new state) for a whole micro-batch of steps, in one transaction (one
        commit instead of one per step). An update whose episode has moved on (another request stepped it or
        switched its plan meanwhile) or was deleted is not applied; its entry is False. ``path_read_at``: the path
        version each was read at (default: the new state's own, as a step keeps it). ``positions``: where each
        episode's evader was at the step read (appended to its trail in the same transaction)."""
        if not updates:
            return []
        now = datetime.now(UTC).isoformat()
        rows = step_rows(updates, path_read_at, positions)
        ids = [r[5] for r in rows]
        with self._write(transaction=True) as db:
            if len(set(ids)) == len(ids):  # one statement for the batch: the rows travel as one JSON array
                won = {r[0] for r in db.execute(ADVANCE, (now, dumps([r[:8] for r in rows]))).fetchall()}
                done = [i in won for i in ids]
            else:  # the same episode twice in one batch: in order, so that the second sees the first
                done = [db.execute(ADVANCE_ONE, (*row[:5], now, *row[5:8])).rowcount == 1 for row in rows]
            trails = [(r[5], r[9], r[8]) for r, ok in zip(rows, done, strict=True) if ok and r[8]]
            if trails:
                db.execute(APPEND_TRAILS, (dumps(trails),))
            for ok, kept in zip(done, receipts or [], strict=False):  # the receipts of the steps that counted
                for r in kept if ok else ():
                    insert_receipt(db, "?", r, now)
            return done

    def episode_positions(self, eid: str, after: int = -1) -> list[tuple[float, float]]:
        """The evader's positions of an episode's steps after ``after``, in step order (step k is the k-th entry:
        a step's position is appended only when the step itself is)."""
        with self._lock:
            rows = self._db.execute("SELECT positions FROM episode_trails WHERE episode_id = ? ORDER BY chunk",
                                    (eid,)).fetchall()
        return trail_positions("".join(r[0] for r in rows), after)

    # ------------------------------------------------------------------ jobs
    def get_job(self, table: str, job_id: str) -> JobRow | None:
        with self._lock:
            return get_job_row(self._db, "?", table, job_id)

    def list_jobs(self, table: str, subject: str | None, limit: int) -> list[JobRow]:
        with self._lock:
            return list_job_rows(self._db, "?", table, subject, limit)

    def claim_job(self, table: str, job: JobRow, stale_before: str) -> JobRow:
        with self._write(transaction=True) as db:
            return claim_job_row(db, "?", table, job, stale_before)

    def update_job(self, table: str, job: JobRow) -> bool:
        with self._write() as db:
            return update_job_row(db, "?", table, job)

    def delete_job(self, table: str, job_id: str) -> bool:
        assert table in JOB_TABLES
        with self._write() as db:
            return db.execute(f"DELETE FROM {table} WHERE id = ?", (job_id,)).rowcount > 0  # a fixed name

    # ------------------------------------------------------------------ archives
    def put_archive(self, rec: ArchiveRecord) -> bool:
        with self._write() as db:
            return put_archive_row(db, "?", rec)

    def get_archive(self, kind: str, name: str, version: str | None = None) -> ArchiveRecord | None:
        with self._lock:
            return get_archive_row(self._db, "?", kind, name, version)

    def latest_archives(self, kind: str) -> dict[str, tuple[str, dict[str, Any], str]]:
        with self._lock:
            return latest_archive_rows(self._db, "?", kind)

    def purge(self, plans_before: datetime, episodes_before: datetime, max_plans: int,
              max_episodes: int, receipts_before: datetime | None = None) -> Purged:
        """Retention: plans created and episodes last stepped before the cut-offs go, then the oldest beyond the
        caps (a burst of creations must not grow the file without bound between two sweeps)."""
        with self._write(transaction=True) as db:
            plans = db.execute("DELETE FROM plans WHERE created_at < ?", (plans_before.isoformat(),)).rowcount
            episodes = db.execute("DELETE FROM episodes WHERE updated_at < ?",
                                  (episodes_before.isoformat(),)).rowcount
            plans += db.execute("DELETE FROM plans WHERE id IN (SELECT id FROM plans ORDER BY created_at DESC "
                                "LIMIT -1 OFFSET ?)", (max_plans,)).rowcount
            episodes += db.execute("DELETE FROM episodes WHERE id IN (SELECT id FROM episodes ORDER BY updated_at "
                                   "DESC LIMIT -1 OFFSET ?)", (max_episodes,)).rowcount
            if receipts_before is not None:
                db.execute("DELETE FROM receipts WHERE created_at < ?", (receipts_before.isoformat(),))
            db.execute("DELETE FROM evaluations WHERE updated_at < ?", (plans_before.isoformat(),))
        return Purged(plans, episodes)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {t: int(self._db.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0])  # fixed names, not input
                    for t in ("costmaps", "plans", "episodes")}

    def delete_episode(self, eid: str) -> bool:
        with self._write() as db:
            return db.execute("DELETE FROM episodes WHERE id = ?", (eid,)).rowcount > 0
