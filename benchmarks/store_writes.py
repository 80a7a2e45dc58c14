"""The stores' writes, statement against statement, and the cost of SQLite's check of every page.

    python benchmarks/store_writes.py [--rounds 3] [--batches 40]

In-process, on a throwaway PostgreSQL (``deploy.local.LocalPostgres``) and a temporary SQLite file:

- **plans**: a micro-batch of 16 plans (16 different paths of 10 waypoints each, about 3 kB of JSON, as the service
  stores) in one commit, written as the store did before (``INSERT ... SELECT FROM unnest`` of text arrays) and as
  it does now (one ``COPY``), with the bodies compressed by pglz and by lz4;
- **steps**: a micro-batch of 32 steps in one commit, its rows as ten ``unnest`` arrays (before) and as one JSON
  parameter (``service.store.postgres.ADVANCE``, now); the rest of the statement is the same;
- **page check**: ``SqliteStore.check_pages`` (SQLite's ``quick_check``) on stores of 1,000, 10,000 and 50,000
  plans, with the file's size: what ``/readyz`` paid on every probe before ``service/readiness.py``.

Milliseconds per batch: the wall time (median over ``--batches``) and this process's CPU time (the replica's share;
the database server's is in the wall time). The variants alternate within each round, so the machine's drift
reaches them alike. Writes ``benchmarks/results/store_writes/table.md`` and ``runs.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from deploy.local import LocalPostgres  # noqa: E402
from service.fast_json import dumps  # noqa: E402
from service.records import EpisodeRecord, PlanRecord  # noqa: E402
from service.schemas.plan import Candidate  # noqa: E402
from service.store import SqliteStore  # noqa: E402
from service.store.base import step_rows  # noqa: E402
from service.store.postgres import ADVANCE, PostgresStore  # noqa: E402

OUT = HERE / "results" / "store_writes"
PLANS_SQL = ("INSERT INTO plans (id, domain, body, created_at) SELECT id, domain, body, %s "
             "FROM unnest(%s::text[], %s::text[], %s::text[]) AS p(id, domain, body)")
# The step statement before: its rows as ten arrays; from ``won AS`` on it is the store's statement
UNNEST_ROWS = """
WITH v AS (SELECT * FROM unnest(%s::int[], %s::int[], %s::bool[], %s::int[], %s::text[], %s::text[], %s::int[],
                                %s::int[], %s::text[], %s::int[])
           AS v(steps, waypoint_index, finished, path_version, body, id, read_at, path_read_at, trail, chunk)),
"""
ADVANCE_UNNEST = UNNEST_ROWS + ADVANCE[ADVANCE.index("won AS"):]
WAYPOINTS = [(float(x), float(y)) for x, y in zip(np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10),
                                                   strict=True)]
BEST = Candidate(waypoints=WAYPOINTS, hideout_index=0, cost=1.0, length=2000.0, valid=True)


def plans(rng: np.random.Generator, n: int) -> list[PlanRecord]:
    return [PlanRecord(uuid.uuid4().hex, "prisoner_escape", {"start": [2300, 2200], "hideouts": [[323, 1623]]}, "c",
                       1, BEST, seed=0, candidate_paths=np.round(rng.uniform(0, 2428, (16, 10, 2)), 2).tolist())
            for _ in range(n)]


def timed(fn: Callable[[], object], prepare: Callable[[], object], n: int) -> dict[str, float]:
    """Median wall ms and mean CPU ms of this process per call of ``fn``, ``prepare`` run before each, untimed."""
    walls, cpu = [], 0.0
    for _ in range(n):
        prepare()
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpu += time.process_time() - c0
    return {"wall_ms": statistics.median(walls) * 1e3, "cpu_ms": cpu / n * 1e3}


def plan_writes(store: PostgresStore, rng: np.random.Generator, batches: int) -> dict[str, dict[str, float]]:
    out = {}
    pending: list[list[PlanRecord]] = []

    def insert_arrays() -> None:
        batch = pending.pop()
        store._count(PLANS_SQL, (datetime.now(UTC).isoformat(), [p.plan_id for p in batch],
                                 [p.domain for p in batch], [dumps(p.body()) for p in batch]))

    def copy() -> None:
        store.put_plans(pending.pop())

    for compression in ("pglz", "lz4"):
        store._count(f"ALTER TABLE plans ALTER COLUMN body SET COMPRESSION {compression}")
        for name, fn in (("INSERT from unnest arrays", insert_arrays), ("COPY", copy)):
            out[f"{name}, {compression}"] = timed(fn, lambda: pending.append(plans(rng, 16)), batches)
    return out


def step_writes(store: PostgresStore, batches: int) -> dict[str, dict[str, float]]:
    eps = [EpisodeRecord(uuid.uuid4().hex, "prisoner_escape", "global", WAYPOINTS, 1, False, "sac", 0, k, False,
                         datetime.now(UTC).isoformat()) for k in range(32)]
    for e in eps:
        store.put_episode(e)
    state = {e.episode_id: e for e in eps}
    rows: list[list[tuple]] = []

    def prepare() -> None:
        batch = [state[e.episode_id] for e in eps]
        nxt = [replace(e, steps=e.steps + 1) for e in batch]
        state.update({x.episode_id: x for x in nxt})
        rows.append(step_rows([(e.steps, x) for e, x in zip(batch, nxt, strict=True)], None, [(1200.0, 900.0)] * 32))

    def arrays() -> None:
        won = store._all(ADVANCE_UNNEST, (*[list(c) for c in zip(*rows.pop(), strict=True)],
                                          datetime.now(UTC).isoformat()))
        assert len(won) == 32

    def one_json() -> None:
        won = store._all(ADVANCE, (dumps(rows.pop()), datetime.now(UTC).isoformat()))
        assert len(won) == 32

    return {"ten unnest arrays": timed(arrays, prepare, batches),
            "one JSON parameter": timed(one_json, prepare, batches)}


def page_checks(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    out = {}
    with tempfile.TemporaryDirectory() as d:
        store = SqliteStore(Path(d) / "service.sqlite3")
        stored = 0
        for size in (1_000, 10_000, 50_000):
            while stored < size:
                store.put_plans(plans(rng, 500))
                stored += 500
            walls = []
            for _ in range(3):
                t0 = time.perf_counter()
                assert store.check_pages() is None
                walls.append(time.perf_counter() - t0)
            out[f"{size:,} plans"] = {"file_mb": store.path.stat().st_size / 1e6,
                                      "wall_ms": statistics.median(walls) * 1e3}
        store.close()
    return out


def table(runs: list[dict], command: str) -> str:
    def med(part: str, name: str, key: str) -> float:
        return statistics.median(r[part][name][key] for r in runs)

    lines = [f"`{command}` ({datetime.now(UTC):%Y-%m-%d}; medians over the rounds)", "",
             "| 16 plans a commit (PostgreSQL) | wall ms ↓ | replica CPU ms ↓ |", "|---|---|---|"]
    lines += [f"| {n} | {med('plans', n, 'wall_ms'):.2f} | {med('plans', n, 'cpu_ms'):.2f} |" for n in runs[0]["plans"]]
    lines += ["", "| 32 steps a commit (PostgreSQL) | wall ms ↓ | replica CPU ms ↓ |", "|---|---|---|"]
    lines += [f"| {n} | {med('steps', n, 'wall_ms'):.2f} | {med('steps', n, 'cpu_ms'):.2f} |" for n in runs[0]["steps"]]
    lines += ["", "| SQLite store | file MB | check of every page, ms ↓ |", "|---|---|---|"]
    lines += [f"| {n} | {med('pages', n, 'file_mb'):.0f} | {med('pages', n, 'wall_ms'):.0f} |"
              for n in runs[0]["pages"]]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--batches", type=int, default=40)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    runs = []
    pg = LocalPostgres().start()
    try:
        store = PostgresStore(pg.url)
        for k in range(args.rounds):
            print(f"round {k + 1}/{args.rounds}", file=sys.stderr)
            runs.append({"plans": plan_writes(store, rng, args.batches), "steps": step_writes(store, args.batches)})
        store.close()
    finally:
        pg.stop()
    pages = page_checks(rng)
    for run in runs:
        run["pages"] = pages  # once: it needs no alternation, and 50,000 plans take a while to write
    text = table(runs, f"python benchmarks/store_writes.py --rounds {args.rounds} --batches {args.batches}")
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "runs.json").write_text(json.dumps(runs, indent=1))
    (OUT / "table.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
