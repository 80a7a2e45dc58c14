"""The PostgreSQL store: the state that several replicas (on one machine or many) share.

The same records and semantics as the SQLite store, on a real database server (``DRP_STORE_URL=postgresql://...``):

- Connections come from a psycopg 3 pool, in autocommit mode: a single statement is its own transaction, one round
  trip, and the writes that need several statements open an explicit transaction.
- A costmap's read-modify-write holds a transaction-scoped advisory lock on its id, so two replicas never both
  start from the same version; the version compare-and-swap in the UPDATE stays as a second guard.
- A micro-batch of episode steps is one UPDATE over the rows of one JSON parameter (one statement text whatever the
  batch size, so the server prepares it once), each row applied only where the step count and the path version are
  still the ones the step read. ``RETURNING`` says which rows won. A micro-batch of plans is one COPY.
- The schema is plain SQL files in ``migrations/`` (``0001_initial.sql``, ...), applied in order at start under an
  advisory lock, so replicas starting together apply each file once; ``schema_migrations`` records them.
- Commits wait for the WAL to reach the disk, as PostgreSQL's default says; ``DRP_STORE_SYNCHRONOUS_COMMIT=false``
  trades the last fraction of a second of writes, on a crash of the database server, for commits that do not.
- Other replicas' writes are seen through the version check every costmap use makes (``Costmaps.get``): a cached
  grid is reused only while its version is the stored one, so no invalidation message is needed.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable
from datetime import UTC, datetime
from importlib import resources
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
    import psycopg
    import psycopg_pool.base
    import psycopg_pool.pool
    from psycopg_pool import ConnectionPool

    class _SteadyReconnect(psycopg_pool.base.AttemptWithBackoff):
        """The pool's reconnection attempts every half second (jittered), not doubling without bound: after a
        two-minute outage the doubling had grown to 64 s, and replicas became ready 40 and 69 s after the database
        came back. A refused connection costs the database nothing, so the steady pace is cheap."""

        INITIAL_DELAY = 0.5
        DELAY_BACKOFF = 1.0

    psycopg_pool.pool.AttemptWithBackoff = _SteadyReconnect  # type: ignore[misc]  # the name the pool looks up
except ImportError:  # pragma: no cover - psycopg is a dependency; this names it if an install lacks it
    psycopg = None  # type: ignore[assignment]

MIGRATION_LOCK = 7_243_001  # the advisory lock key that serialises migrations across replicas
COSTMAP_LOCK = "SELECT pg_advisory_xact_lock(hashtextextended(%s, 7243))"

# The step batch's CAS and its trail entries in one statement (one round trip): the trail rows only for the steps
# that won (``won``). The rows travel as one JSON array of arrays, as in the SQLite store: psycopg writes the ten
# arrays of an ``unnest`` in Python, element by element (1 ms of the replica's CPU for 32 steps, against 0.3 ms:
# benchmarks/store_writes.py).
ADVANCE = """
WITH v AS (SELECT (r ->> 0)::int AS steps, (r ->> 1)::int AS waypoint_index, (r ->> 2)::bool AS finished,
                  (r ->> 3)::int AS path_version, r ->> 4 AS body, r ->> 5 AS id, (r ->> 6)::int AS read_at,
                  (r ->> 7)::int AS path_read_at, r ->> 8 AS trail, (r ->> 9)::int AS chunk
           FROM json_array_elements(%s::json) AS r),
won AS (UPDATE episodes AS e SET steps = v.steps, waypoint_index = v.waypoint_index, finished = v.finished,
               path_version = v.path_version, body = coalesce(v.body, e.body), updated_at = %s
        FROM v WHERE e.id = v.id AND e.steps = v.read_at AND e.path_version = v.path_read_at RETURNING e.id),
trails AS (INSERT INTO episode_trails (episode_id, chunk, positions)
           SELECT v.id, v.chunk, v.trail FROM v JOIN won ON won.id = v.id WHERE v.trail <> ''
           ON CONFLICT (episode_id, chunk) DO UPDATE SET positions = episode_trails.positions || excluded.positions)
SELECT id FROM won"""
ADVANCE_ONE = """
UPDATE episodes SET steps = %s, waypoint_index = %s, finished = %s, path_version = %s, body = coalesce(%s, body),
       updated_at = %s
WHERE id = %s AND steps = %s AND path_version = %s"""
APPEND_TRAIL = """
INSERT INTO episode_trails (episode_id, chunk, positions) VALUES (%s, %s, %s)
ON CONFLICT (episode_id, chunk) DO UPDATE SET positions = episode_trails.positions || excluded.positions"""


def redacted(url: str) -> str:
    """The URL without its password, for logs and messages."""
    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


class PostgresStore:
    in_process = False
    kind = "postgresql"

    def __init__(self, url: str, pool_size: int = 4, synchronous_commit: bool = True,
                 acquire_timeout: float = 1.0) -> None:
        self.location = redacted(url)
        if psycopg is None:
            raise StoreError("DRP_STORE_URL names PostgreSQL but psycopg is not installed: pip install "
                             "'psycopg[binary,pool]'")
        self.errors: tuple[type[Exception], ...] = (psycopg.Error,)
        self._closed = threading.Event()
        self._bodies = EpisodeBodies()
        try:
            # one connection first: its error says what is wrong (refused, unknown host, bad password), where the
            # pool would retry for its whole timeout and then only say that it timed out
            psycopg.connect(url, connect_timeout=10).close()
            # synchronous_commit=off (DRP_STORE_SYNCHRONOUS_COMMIT=false) for this service's sessions only
            options = {} if synchronous_commit else {"options": "-c synchronous_commit=off"}
            # acquire_timeout (DRP_STORE_ACQUIRE_TIMEOUT_S): how long a call waits for a connection before the
            # store counts as unavailable (a 503 with Retry-After), instead of the pool's default 30 s
            self._pool = ConnectionPool(url, min_size=1, max_size=max(1, pool_size), open=False,
                                        kwargs={"autocommit": True, "connect_timeout": 2, **options},
                                        name="drp-store", timeout=acquire_timeout)
            self._pool.open(wait=True, timeout=15)
            self._migrate()
        except Exception as exc:  # psycopg's own message names the host; the way out is ours
            if hasattr(self, "_pool"):
                self._pool.close()
            raise StoreError(f"cannot open the store {self.location}: {exc}; check DRP_STORE_URL and that the "
                             "server accepts connections") from None

    # ------------------------------------------------------------------ plumbing
    def _migrate(self) -> None:
        files = sorted((f for f in resources.files(__package__).joinpath("migrations").iterdir()
                        if f.name.endswith(".sql")), key=lambda f: f.name)
        with self._pool.connection() as conn, conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
            conn.execute("CREATE TABLE IF NOT EXISTS schema_migrations (name TEXT PRIMARY KEY, "
                         "applied_at TIMESTAMPTZ NOT NULL DEFAULT now())")
            done = {row[0] for row in conn.execute("SELECT name FROM schema_migrations")}
            for f in files:
                if f.name not in done:
                    conn.execute(f.read_text())
                    conn.execute("INSERT INTO schema_migrations (name) VALUES (%s)", (f.name,))

    def _one(self, sql: str, args: tuple | list = ()) -> tuple | None:
        with self._pool.connection() as conn:
            return conn.execute(sql, args).fetchone()

    def _all(self, sql: str, args: tuple | list = ()) -> list[tuple]:
        with self._pool.connection() as conn:
            return conn.execute(sql, args).fetchall()

    def _count(self, sql: str, args: tuple | list = ()) -> int:
        with self._pool.connection() as conn:
            return conn.execute(sql, args).rowcount

    def check(self) -> str | None:
        try:
            row = self._one("SELECT count(*) FROM schema_migrations")
        except psycopg.Error as exc:
            return str(exc).strip()
        return None if row and row[0] > 0 else "no schema"

    def check_pages(self) -> str | None:
        """As ``check``: the database server keeps its own pages (where the cluster has data checksums on, they fail
        the read of a damaged page), and a replica has no file of its own to scan."""
        return self.check()

    def close(self) -> None:
        if not self._closed.is_set():
            self._closed.set()
            self._pool.close()

    def get_meta(self, key: str) -> str | None:
        row = self._one("SELECT value FROM meta WHERE key = %s", (key,))
        return row[0] if row else None

    def set_meta(self, key: str, value: str) -> None:
        self._count("INSERT INTO meta VALUES (%s, %s) ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                    (key, value))

    # ------------------------------------------------------------------ receipts
    def get_receipt(self, scope: str, key: str) -> Receipt | None:
        return self.get_receipts(scope, [key]).get(key)

    def get_receipts(self, scope: str, keys: list[str]) -> dict[str, Receipt]:
        if not keys:
            return {}
        rows = self._all("SELECT scope, key, fingerprint, status, body, headers FROM receipts WHERE scope = %s AND "
                         "key = ANY(%s)", (scope, keys))
        return {row[1]: receipt_from_row(row) for row in rows}

    # ------------------------------------------------------------------ costmaps
    def get_costmap(self, cid: str) -> Costmap | None:
        row = self._one(f"SELECT {COSTMAP_COLUMNS} FROM costmaps WHERE id = %s", (cid,))
        return costmap_from_row(row) if row else None

    def costmap_version(self, cid: str) -> int | None:
        row = self._one("SELECT version FROM costmaps WHERE id = %s", (cid,))
        return int(row[0]) if row else None

    def copy_costmap(self, source: str, target: str, label: str,
                     receipt: Callable[[Costmap], Receipt] | None = None) -> Costmap | None:
        with self._pool.connection() as conn, conn.transaction():
            conn.execute(COSTMAP_LOCK, (target,))
            made = copy_costmap_row(conn, "%s", source, target, label)
            if made is not None:
                store_receipt(conn, "%s", receipt, made)
            return made

    def delete_costmap(self, cid: str, check: Callable[[int], None] | None = None) -> bool:
        with self._pool.connection() as conn, conn.transaction():
            conn.execute(COSTMAP_LOCK, (cid,))
            return delete_costmap_row(conn, "%s", cid, check)

    def list_costmaps(self) -> list[CostmapSummary]:
        rows = self._all("SELECT id, domain, version, source, resolution, rows, cols, zones, updated_at "
                         "FROM costmaps ORDER BY id")
        return [summary_from_row(row) for row in rows]

    def update_costmap(self, cid: str, change: Callable[[Costmap | None], Costmap],
                       receipt: Callable[[Costmap], Receipt] | None = None) -> Costmap:
        """As the SQLite store's: ``change`` sees the stored costmap, under the costmap's lock, and may raise."""
        with self._pool.connection() as conn, conn.transaction():
            conn.execute(COSTMAP_LOCK, (cid,))
            stored = update_costmap_row(conn, "%s", cid, change)
            store_receipt(conn, "%s", receipt, stored)
            return stored

    def report_costmap(self, cid: str, add: list[ReportRecord], remove: list[str], change: ReportChange,
                       receipt: Callable[[Costmap], Receipt] | None = None) -> Reported:
        """As the SQLite store's, under the costmap's lock."""
        with self._pool.connection() as conn, conn.transaction():
            conn.execute(COSTMAP_LOCK, (cid,))
            done = report_costmap_row(conn, "%s", cid, add, remove, change)
            store_receipt(conn, "%s", receipt, done.costmap)
            return done

    def list_reports(self, cid: str) -> list[ReportRecord]:
        with self._pool.connection() as conn:
            return list_report_rows(conn, "%s", cid)

    def put_costmap(self, cm: Costmap, expected_version: int | None = None, create_only: bool = False) -> Costmap:
        now = datetime.now(UTC)
        with self._pool.connection() as conn, conn.transaction():
            conn.execute(COSTMAP_LOCK, (cm.id,))
            return put_costmap_row(conn, "%s", cm, expected_version, create_only, now, zones_text(cm.zones),
                                   grid_of(cm))

    # ------------------------------------------------------------------ plans
    def put_plans(self, plans: list[PlanRecord], receipts: list[Receipt | None] | None = None) -> list[bool]:
        if not plans:
            return []
        now = datetime.now(UTC).isoformat()
        if receipts is not None and any(r is not None for r in receipts):  # rare: one transaction, row by row
            with self._pool.connection() as conn, conn.transaction():
                kept = [r is None or insert_receipt(conn, "%s", r, now) for r in receipts]
                for p, k in zip(plans, kept, strict=True):
                    if k:
                        conn.execute("INSERT INTO plans (id, domain, body, created_at) VALUES (%s, %s, %s, %s)",
                                     (p.plan_id, p.domain, dumps(p.body()), now))
            return kept
        # one COPY: one statement and one commit for the whole micro-batch. The bodies as arrays of an INSERT cost
        # the replica 3.5 ms of CPU per 16 plans in psycopg's array quoting, COPY's rows 1.3 ms
        # (benchmarks/store_writes.py)
        with self._pool.connection() as conn, conn.cursor() as cur, \
                cur.copy("COPY plans (id, domain, body, created_at) FROM STDIN") as copy:
            for p in plans:
                copy.write_row((p.plan_id, p.domain, dumps(p.body()), now))
        return [True] * len(plans)

    def get_plan(self, pid: str) -> PlanRecord | None:
        row = self._one("SELECT domain, body, created_at FROM plans WHERE id = %s", (pid,))
        return PlanRecord.from_body(pid, row[0], json.loads(row[1]), row[2]) if row else None

    def list_plans(self, domain: str | None, limit: int, after: tuple[str, str] | None) -> list[PlanRecord]:
        where, args = listing(domain, "domain", after, "%s")
        rows = self._all(f"SELECT id, domain, body, created_at FROM plans {where} "
                         "ORDER BY created_at DESC, id DESC LIMIT %s", (*args, limit))
        return [PlanRecord.from_body(pid, dom, json.loads(body), created) for pid, dom, body, created in rows]

    # ------------------------------------------------------------------ episodes
    def put_episode(self, episode: EpisodeRecord, receipt: Receipt | None = None) -> bool:
        e = episode
        with self._pool.connection() as conn, conn.transaction():
            if receipt is not None and not insert_receipt(conn, "%s", receipt, datetime.now(UTC).isoformat()):
                return False
            conn.execute(f"INSERT INTO episodes (id, domain, {EPISODE_STATE}, body, updated_at, created_at) "
                         "VALUES (%s,%s,%s,%s,%s,%s,%s,%s,%s) ON CONFLICT (id) DO UPDATE SET domain = "
                         "excluded.domain, steps = excluded.steps, waypoint_index = excluded.waypoint_index, "
                         "finished = excluded.finished, path_version = excluded.path_version, body = excluded.body, "
                         "updated_at = excluded.updated_at, created_at = excluded.created_at",
                         (e.episode_id, e.domain, e.steps, e.waypoint_index, e.finished, e.path_version,
                          dumps(e.body()), datetime.now(UTC).isoformat(), e.created_at))
        return True

    def get_episode(self, eid: str) -> EpisodeRecord | None:
        return self.get_episodes([eid]).get(eid)

    def get_episodes(self, eids: list[str]) -> dict[str, EpisodeRecord]:
        if not eids:
            return {}
        return self._bodies.read(
            self._all(f"SELECT id, {EPISODE_STATE} FROM episodes WHERE id = ANY(%s)", (list(set(eids)),)),
            lambda ids: self._all(f"SELECT id, {EPISODE_STATE}, body FROM episodes WHERE id = ANY(%s)", (ids,)))

    def list_episodes(self, domain: str | None, limit: int, after: tuple[str, str] | None) -> list[EpisodeRecord]:
        where, args = listing(domain, "domain", after, "%s")
        rows = self._all(f"SELECT id, {EPISODE_STATE}, body FROM episodes {where} ORDER BY created_at DESC, id DESC "
                         "LIMIT %s", (*args, limit))
        found = self._bodies.read([r[:5] for r in rows], lambda _: rows)
        return [found[r[0]] for r in rows]

    def advance_episodes(self, updates: list[tuple[int, EpisodeRecord]], path_read_at: list[int] | None = None,
                         positions: list[tuple[float, float] | None] | None = None,
                         receipts: list[list[Receipt]] | None = None) -> list[bool]:
        """As the SQLite store's: one transaction for the micro-batch, each row a compare-and-swap."""
        if not updates:
            return []
        now = datetime.now(UTC).isoformat()
        rows = step_rows(updates, path_read_at, positions)
        ids = [r[5] for r in rows]
        if len(set(ids)) == len(ids) and not any(receipts or []):
            won = {row[0] for row in self._all(ADVANCE, (dumps(rows), now))}
            return [i in won for i in ids]
        if len(set(ids)) == len(ids):  # with receipts: the same statement, and the receipts, in one transaction
            with self._pool.connection() as conn, conn.transaction():
                won = {row[0] for row in conn.execute(ADVANCE, (dumps(rows), now)).fetchall()}
                done = [i in won for i in ids]
                for ok, kept in zip(done, receipts or [], strict=False):
                    for r in kept if ok else ():
                        insert_receipt(conn, "%s", r, now)
                return done
        # The same episode twice in one batch: in order, as SQLite applies them, so the second sees the first
        with self._pool.connection() as conn, conn.transaction():
            done = []
            for k, row in enumerate(rows):
                done.append(conn.execute(ADVANCE_ONE, (*row[:5], now, *row[5:8])).rowcount == 1)
                if done[-1] and row[8]:
                    conn.execute(APPEND_TRAIL, (row[5], row[9], row[8]))
                for r in (receipts[k] if receipts and done[-1] else ()):
                    insert_receipt(conn, "%s", r, now)
            return done

    def episode_positions(self, eid: str, after: int = -1) -> list[tuple[float, float]]:
        rows = self._all("SELECT positions FROM episode_trails WHERE episode_id = %s ORDER BY chunk", (eid,))
        return trail_positions("".join(r[0] for r in rows), after)

    def delete_episode(self, eid: str) -> bool:
        return self._count("DELETE FROM episodes WHERE id = %s", (eid,)) > 0

    # ------------------------------------------------------------------ jobs
    def get_job(self, table: str, job_id: str) -> JobRow | None:
        with self._pool.connection() as conn:
            return get_job_row(conn, "%s", table, job_id)

    def list_jobs(self, table: str, subject: str | None, limit: int) -> list[JobRow]:
        with self._pool.connection() as conn:
            return list_job_rows(conn, "%s", table, subject, limit)

    def claim_job(self, table: str, job: JobRow, stale_before: str) -> JobRow:
        with self._pool.connection() as conn, conn.transaction():
            return claim_job_row(conn, "%s", table, job, stale_before)

    def update_job(self, table: str, job: JobRow) -> bool:
        with self._pool.connection() as conn:
            return update_job_row(conn, "%s", table, job)

    def delete_job(self, table: str, job_id: str) -> bool:
        assert table in JOB_TABLES
        return self._count(f"DELETE FROM {table} WHERE id = %s", (job_id,)) > 0  # a fixed name

    # ------------------------------------------------------------------ archives
    def put_archive(self, rec: ArchiveRecord) -> bool:
        with self._pool.connection() as conn:
            return put_archive_row(conn, "%s", rec)

    def get_archive(self, kind: str, name: str, version: str | None = None) -> ArchiveRecord | None:
        with self._pool.connection() as conn:
            return get_archive_row(conn, "%s", kind, name, version)

    def latest_archives(self, kind: str) -> dict[str, tuple[str, dict[str, Any], str]]:
        with self._pool.connection() as conn:
            return latest_archive_rows(conn, "%s", kind)

    # ------------------------------------------------------------------ retention
    def purge(self, plans_before: datetime, episodes_before: datetime, max_plans: int,
              max_episodes: int, receipts_before: datetime | None = None) -> Purged:
        with self._pool.connection() as conn, conn.transaction():
            plans = conn.execute("DELETE FROM plans WHERE created_at < %s", (plans_before.isoformat(),)).rowcount
            episodes = conn.execute("DELETE FROM episodes WHERE updated_at < %s",
                                    (episodes_before.isoformat(),)).rowcount
            plans += conn.execute("DELETE FROM plans WHERE id IN (SELECT id FROM plans ORDER BY created_at DESC "
                                  "OFFSET %s)", (max_plans,)).rowcount
            episodes += conn.execute("DELETE FROM episodes WHERE id IN (SELECT id FROM episodes ORDER BY "
                                     "updated_at DESC OFFSET %s)", (max_episodes,)).rowcount
            if receipts_before is not None:
                conn.execute("DELETE FROM receipts WHERE created_at < %s", (receipts_before.isoformat(),))
            conn.execute("DELETE FROM evaluations WHERE updated_at < %s", (plans_before.isoformat(),))
        return Purged(plans, episodes)

    def counts(self) -> dict[str, int]:
        return {t: int(self._one(f"SELECT count(*) FROM {t}")[0])  # type: ignore[index]  # fixed names
                for t in ("costmaps", "plans", "episodes")}

