"""One contract, both store backends: SQLite (a file) and PostgreSQL (a throwaway cluster from Debian's packages,
started by ``deploy.local.LocalPostgres``). Every test runs on each; the concurrent ones use two store objects on
the same data, as two worker processes or two replicas would."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable, Iterator
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import psycopg
import pytest

from deploy.local import LocalPostgres
from service.job_rows import JobRows
from service.records import (
    ArchiveRecord,
    Costmap,
    EpisodeRecord,
    EvaluationRecord,
    FitRecord,
    PlanRecord,
    Receipt,
    ReportRecord,
)
from service.schemas.costmap import Zone
from service.schemas.plan import Candidate
from service.store import SqliteStore, Store, VersionConflictError
from service.store.base import ReceiptTakenError
from service.store.postgres import PostgresStore

StoreFactory = Callable[[], Store]


@pytest.fixture(scope="session")
def postgres() -> Iterator[LocalPostgres]:
    pg = LocalPostgres().start()
    yield pg
    pg.stop()


@pytest.fixture(params=["sqlite", "postgres"])
def open_store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[StoreFactory]:
    """A function that opens another store object on the same, initially empty, data."""
    opened: list[Store] = []
    if request.param == "sqlite":
        def make() -> Store:
            opened.append(SqliteStore(tmp_path / "service.sqlite3"))
            return opened[-1]
    else:
        pg: LocalPostgres = request.getfixturevalue("postgres")
        name = f"t{uuid.uuid4().hex[:12]}"
        with psycopg.connect(pg.url, autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        url = pg.url.rsplit("/", 1)[0] + "/" + name

        def make() -> Store:
            opened.append(PostgresStore(url, pool_size=4))
            return opened[-1]
    yield make
    for s in opened:
        s.close()


@pytest.fixture
def store(open_store: StoreFactory) -> Store:
    return open_store()


def _costmap(cid: str = "c1", zones: list[Zone] | None = None) -> Costmap:
    grid = np.linspace(0, 1, 12).reshape(3, 4)
    return Costmap(cid, "prisoner_escape", grid, 10.0, source="uploaded", zones=zones or [])


def _zone(zid: str) -> Zone:
    return Zone(id=zid, shape="circle", center=(100.0, 100.0), radius=20.0, cost=0.5)


def _plan(k: int, domain: str = "prisoner_escape") -> PlanRecord:
    best = Candidate(waypoints=[(0.0, 0.0), (1.0, 1.0)], hideout_index=0, cost=0.1, length=1.4, valid=True)
    return PlanRecord(plan_id=f"{k:032x}", domain=domain, request={"k": k}, costmap_id=f"{domain}-default",
                      costmap_version=1, best=best, seed=k, candidate_paths=[[(0.0, 0.0), (1.0, 1.0)]])


def _episode(eid: str | None = None, domain: str = "prisoner_escape") -> EpisodeRecord:
    return EpisodeRecord(episode_id=eid or uuid.uuid4().hex, domain=domain, view="global",
                         waypoints=[(0.0, 0.0), (5.0, 5.0)], waypoint_index=1, finished=False, policy="sac", steps=0,
                         seed=7, deterministic=False, created_at=datetime.now(UTC).isoformat())


# ---------------------------------------------------------------------------------------------------- costmaps
def test_a_costmap_reads_back_as_written_and_each_write_is_a_new_version(store: Store) -> None:
    first = store.put_costmap(_costmap(zones=[_zone("z1")]))
    assert first.version == 1 and store.costmap_version("c1") == 1
    got = store.get_costmap("c1")
    assert got is not None and np.array_equal(got.grid, _costmap().grid) and got.resolution == 10.0
    assert [z.id for z in got.zones] == ["z1"] and got.domain == "prisoner_escape"
    second = store.put_costmap(_costmap(), expected_version=1)
    assert second.version == 2 and store.get_costmap("c1").zones == []  # type: ignore[union-attr]
    with pytest.raises(VersionConflictError) as conflict:
        store.put_costmap(_costmap(), expected_version=1)
    assert conflict.value.current == 2
    kept = store.put_costmap(_costmap(zones=[_zone("other")]), create_only=True)
    assert kept.version == 2 and kept.zones == []  # create_only never replaces
    assert store.get_costmap("nope") is None and store.costmap_version("nope") is None


def test_a_refused_change_writes_nothing(store: Store) -> None:
    store.put_costmap(_costmap())

    def refuse(cur: Costmap | None) -> Costmap:
        raise PermissionError("no")

    with pytest.raises(PermissionError):
        store.update_costmap("c1", refuse)
    assert store.costmap_version("c1") == 1


def test_concurrent_read_modify_writes_from_two_stores_lose_nothing(open_store: StoreFactory) -> None:
    a, b = open_store(), open_store()
    a.put_costmap(_costmap())
    errors: list[BaseException] = []

    def add(s: Store, zid: str) -> None:
        def change(cur: Costmap | None) -> Costmap:
            assert cur is not None
            cur.zones = [*cur.zones, _zone(zid)]
            return cur
        try:
            s.update_costmap("c1", change)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=add, args=(a if k % 2 else b, f"z{k}")) for k in range(24)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    final = b.get_costmap("c1")
    assert final is not None and final.version == 25
    assert sorted(z.id for z in final.zones) == sorted(f"z{k}" for k in range(24))


def _report(rid: str, pixel: int = 1) -> ReportRecord:
    return ReportRecord(report_id=rid, source="trail", steps=2, detections=1, pixels=[(pixel, 2, 1)],
                        created_at=datetime.now(UTC).isoformat())


def _summed(cur: Costmap, reports: list[ReportRecord]) -> Costmap:
    """A change that writes the reports' steps into the grid: what it holds is what was counted."""
    grid = np.zeros_like(cur.grid).ravel()
    for r in reports:
        for px, steps, _ in r.pixels:
            grid[px] += steps
    return Costmap(cur.id, cur.domain, grid.reshape(cur.grid.shape), cur.resolution, source=cur.source,
                   zones=cur.zones)


def test_reports_from_two_stores_count_once_and_a_delete_takes_exactly_its_own(open_store: StoreFactory) -> None:
    """Two stores (two workers or replicas) report the same ids at once: each id is counted once, in the same
    transaction as the grid it changes; a delete removes one report and its count; a copy takes the reports, and a
    deleted costmap's reports go with it."""
    a, b = open_store(), open_store()
    a.put_costmap(_costmap())
    done: list[list[bool]] = []

    def report(s: Store, k: int) -> None:
        done.append(s.report_costmap("c1", [_report(f"r{k % 6}", k % 6)], [], _summed).added)

    threads = [threading.Thread(target=report, args=(a if k % 2 else b, k)) for k in range(24)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sum(flags[0] for flags in done) == 6  # 24 calls, 6 ids
    final = b.get_costmap("c1")
    assert final is not None and final.version == 7
    np.testing.assert_array_equal(final.grid.ravel()[:6], [2.0] * 6)
    assert sorted(r.report_id for r in a.list_reports("c1")) == [f"r{k}" for k in range(6)]
    gone = a.report_costmap("c1", [], ["r3", "nope"], _summed)
    assert [r.report_id for r in gone.removed] == ["r3"] and gone.costmap.version == 8 and gone.held == 5
    assert gone.costmap.grid.ravel()[3] == 0.0 and gone.costmap.grid.ravel()[2] == 2.0
    unchanged = a.report_costmap("c1", [_report("r1")], ["nope"], _summed)
    assert unchanged.added == [False] and unchanged.costmap.version == 8  # nothing new: no new version
    assert unchanged.held == 5
    a.copy_costmap("c1", "c2", "copy of c1")
    assert sorted(r.report_id for r in b.list_reports("c2")) == sorted(r.report_id for r in b.list_reports("c1"))
    assert a.delete_costmap("c1") and a.list_reports("c1") == []
    with pytest.raises(KeyError):
        a.report_costmap("c1", [_report("r9")], [], _summed)


def test_a_refused_report_counts_nothing(store: Store) -> None:
    store.put_costmap(_costmap())

    def refuse(cur: Costmap, reports: list[ReportRecord]) -> Costmap:
        raise PermissionError("over the cap")

    with pytest.raises(PermissionError):
        store.report_costmap("c1", [_report("r1")], [], refuse)
    assert store.list_reports("c1") == [] and store.costmap_version("c1") == 1


def test_versions_never_repeat_after_a_delete(store: Store) -> None:
    store.put_costmap(_costmap())
    store.put_costmap(_costmap())
    refused: list[int] = []

    def check(version: int) -> None:
        refused.append(version)
        raise PermissionError

    with pytest.raises(PermissionError):
        store.delete_costmap("c1", check)
    assert refused == [2] and store.costmap_version("c1") == 2
    assert store.delete_costmap("c1") and not store.delete_costmap("c1")
    assert store.put_costmap(_costmap()).version == 3


def test_a_copy_takes_grid_and_zones_and_never_overwrites(store: Store) -> None:
    store.put_costmap(_costmap(zones=[_zone("z1")]))
    made = store.copy_costmap("c1", "c2", "copy of c1")
    assert made is not None and made.version == 1 and made.source == "copy of c1"
    assert np.array_equal(made.grid, _costmap().grid) and [z.id for z in made.zones] == ["z1"]
    assert store.copy_costmap("c1", "c2", "again") is None
    with pytest.raises(KeyError):
        store.copy_costmap("missing", "c3", "x")
    listed = store.list_costmaps()
    assert [(c.id, c.rows, c.cols, c.version) for c in listed] == [("c1", 3, 4, 1), ("c2", 3, 4, 1)]


def test_meta_values_replace(store: Store) -> None:
    assert store.get_meta("k") is None
    store.set_meta("k", "1")
    store.set_meta("k", "2")
    assert store.get_meta("k") == "2"


# ---------------------------------------------------------------------------------------------------- plans
def test_plans_page_newest_first_by_domain(store: Store) -> None:
    store.put_plans([_plan(k) for k in range(3)])
    store.put_plans([_plan(k, "narco_interdiction") for k in range(3, 5)])
    got = store.get_plan(f"{1:032x}")
    assert got is not None and got.request == {"k": 1} and got.seed == 1 and got.created_at
    assert got.candidate_paths == [[(0.0, 0.0), (1.0, 1.0)]]
    first = store.list_plans(None, 3, None)
    rest = store.list_plans(None, 3, (first[-1].created_at, first[-1].plan_id))
    assert [p.plan_id for p in first + rest] == [f"{k:032x}" for k in (4, 3, 2, 1, 0)]
    assert [p.plan_id for p in store.list_plans("narco_interdiction", 10, None)] == [f"{k:032x}" for k in (4, 3)]
    assert store.get_plan("0" * 31 + "f") is None



def test_a_plan_body_reads_back_whatever_characters_it_holds(store: Store) -> None:
    # PostgreSQL writes plans by COPY, whose text format gives tabs, newlines and backslashes their own meaning
    awkward = 'tab\tnewline\nreturn\rbackslash\\ \\N quote" \u00e9\u4e16\U0001f600 \x01'
    plan = _plan(7)
    store.put_plans([replace(plan, request={"note": awkward, "k": [awkward]}, planner="fallback", reason=awkward)])
    got = store.get_plan(plan.plan_id)
    assert got is not None and got.request == {"note": awkward, "k": [awkward]} and got.reason == awkward


def test_postgres_compresses_plan_bodies_with_lz4(postgres: LocalPostgres) -> None:
    store = PostgresStore(postgres.url)
    try:
        plan = _plan(100)
        paths = [[(float(k), float(i)) for i in range(10)] for k in range(16)]  # a stored plan's 3 kB
        store.put_plans([replace(plan, candidate_paths=paths)])
        assert store._one("SELECT pg_column_compression(body) FROM plans WHERE id = %s", (plan.plan_id,)) == ("lz4",)
    finally:
        store.close()

# ---------------------------------------------------------------------------------------------------- episodes
def test_a_step_counts_once_whoever_writes_it(open_store: StoreFactory) -> None:
    a, b = open_store(), open_store()
    ep = _episode()
    a.put_episode(ep)
    nxt = replace(ep, steps=1)
    assert a.advance_episodes([(0, nxt)], positions=[(1.0, 2.0)]) == [True]
    assert b.advance_episodes([(0, nxt)], positions=[(9.0, 9.0)]) == [False]  # read at step 0 too: lost
    assert b.get_episode(ep.episode_id) == nxt
    assert b.episode_positions(ep.episode_id) == [(1.0, 2.0)]


def test_a_batch_applies_each_row_on_its_own(store: Store) -> None:
    eps = [_episode() for _ in range(3)]
    for e in eps:
        store.put_episode(e)
    assert store.delete_episode(eps[2].episode_id)
    batch = [(0, replace(eps[0], steps=1)), (5, replace(eps[1], steps=6)), (0, replace(eps[2], steps=1))]
    assert store.advance_episodes(batch, positions=[(1.0, 1.0), (2.0, 2.0), (3.0, 3.0)]) == [True, False, False]
    # the same episode twice in one batch, both read at step 1: the first wins, the second sees it
    twice = [(1, replace(eps[0], steps=2)), (1, replace(eps[0], steps=2))]
    assert store.advance_episodes(twice, positions=[(4.0, 4.0), (5.0, 5.0)]) == [True, False]
    assert store.episode_positions(eps[0].episode_id) == [(1.0, 1.0), (4.0, 4.0)]
    assert store.episode_positions(eps[0].episode_id, after=0) == [(4.0, 4.0)]
    found = store.get_episodes([eps[0].episode_id, eps[1].episode_id, eps[2].episode_id, eps[0].episode_id])
    assert sorted(found) == sorted([eps[0].episode_id, eps[1].episode_id]) and found[eps[0].episode_id].steps == 2
    assert store.get_episodes([]) == {}


def test_a_switch_of_plan_and_a_step_read_before_it_cannot_both_count(store: Store) -> None:
    ep = _episode()
    store.put_episode(ep)
    switched = replace(ep, waypoints=[(0.0, 0.0), (9.0, 9.0)], path_version=1)
    assert store.advance_episodes([(0, switched)], [0]) == [True]
    assert store.advance_episodes([(0, replace(ep, steps=1))]) == [False]  # read at path version 0
    assert store.advance_episodes([(0, replace(switched, steps=1))]) == [True]


def test_concurrent_steppers_on_two_stores_keep_an_exact_count(open_store: StoreFactory) -> None:
    a, b = open_store(), open_store()
    ep = _episode()
    a.put_episode(ep)
    won = [0, 0]

    def stepper(k: int, s: Store) -> None:
        for _ in range(60):
            cur = s.get_episode(ep.episode_id)
            assert cur is not None
            if s.advance_episodes([(cur.steps, replace(cur, steps=cur.steps + 1))], positions=[(k, cur.steps)])[0]:
                won[k] += 1

    threads = [threading.Thread(target=stepper, args=(k, s)) for k, s in enumerate((a, b))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    final = a.get_episode(ep.episode_id)
    assert final is not None and final.steps == sum(won) > 0
    trail = b.episode_positions(ep.episode_id)
    assert [y for _, y in trail] == list(range(sum(won)))  # one position per counted step, in step order


def test_episodes_page_newest_first_by_domain(store: Store) -> None:
    eps = [_episode(f"{k:032x}", "narco_interdiction" if k % 2 else "prisoner_escape") for k in range(5)]
    for e in eps:
        store.put_episode(e)
    first = store.list_episodes(None, 2, None)
    rest = store.list_episodes(None, 10, (first[-1].created_at, first[-1].episode_id))
    assert [e.episode_id for e in first + rest] == [e.episode_id for e in reversed(eps)]
    assert [e.episode_id for e in store.list_episodes("narco_interdiction", 10, None)] == \
           [eps[3].episode_id, eps[1].episode_id]


# ---------------------------------------------------------------------------------------------------- retention
def test_purge_applies_the_ages_then_the_caps(store: Store) -> None:
    store.put_plans([_plan(k) for k in range(5)])
    for _ in range(3):
        store.put_episode(_episode())
    now = datetime.now(UTC)
    assert store.purge(now - timedelta(hours=1), now - timedelta(hours=1), 2, 10).plans == 3
    assert store.counts() == {"costmaps": 0, "plans": 2, "episodes": 3}
    gone = store.purge(now + timedelta(hours=1), now + timedelta(hours=1), 10, 10)
    assert (gone.plans, gone.episodes) == (2, 3) and store.check() is None and store.check_pages() is None


def test_synchronous_commit_off_applies_to_the_stores_sessions_only(postgres: LocalPostgres) -> None:
    relaxed, default = PostgresStore(postgres.url, synchronous_commit=False), PostgresStore(postgres.url)
    try:
        assert relaxed._one("SHOW synchronous_commit") == ("off",)
        assert default._one("SHOW synchronous_commit") == ("on",)
    finally:
        relaxed.close()
        default.close()


def test_a_postgres_url_that_cannot_be_reached_is_one_clear_error() -> None:
    from service.store import StoreError

    with pytest.raises(StoreError, match=r"cannot open the store postgresql://drp:\*\*\*@127\.0\.0\.1:9/x"):
        PostgresStore("postgresql://drp:secret@127.0.0.1:9/x?connect_timeout=1")


def _receipt(key: str, scope: str = "POST /v1/plan", body: bytes = b"{}") -> Receipt:
    return Receipt(scope, key, "fp-" + key, 200, body, (("Location", "/x"),))


def test_a_receipt_is_stored_with_its_write_and_a_taken_key_stores_nothing(open_store: StoreFactory) -> None:
    """Exactly once by construction: the receipt and the write are one transaction, on both backends, across two
    store objects (two replicas)."""
    a, b = open_store(), open_store()
    assert a.put_plans([_plan(1), _plan(2)], [_receipt("k1"), None]) == [True, True]
    got = b.get_receipt("POST /v1/plan", "k1")
    assert got == _receipt("k1") and b.get_receipts("POST /v1/plan", ["k1", "nope"]) == {"k1": got}
    # the same key again (a duplicate that lost the race): its plan is not stored, the other plan of the batch is
    assert b.put_plans([_plan(3), _plan(4)], [_receipt("k1"), _receipt("k4")]) == [False, True]
    assert a.get_plan(f"{3:032x}") is None and a.get_plan(f"{4:032x}") is not None
    ep = _episode()
    assert a.put_episode(ep, _receipt("e1", "POST /v1/episodes")) is True
    assert b.put_episode(_episode(), _receipt("e1", "POST /v1/episodes")) is False  # nothing written
    assert b.counts()["episodes"] == 1
    # a step's receipts only where the step counted
    nxt = replace(ep, steps=1)
    assert a.advance_episodes([(0, nxt), (0, nxt)], receipts=[[_receipt("s0", "episode x")], [_receipt("s1",
                                                                                                "episode x")]]) \
        == [True, False]
    assert set(b.get_receipts("episode x", ["s0", "s1"])) == {"s0"}
    other = _episode()
    a.put_episode(other)
    stale = (0, replace(ep, steps=1))  # ep is at step 1: this row loses, its receipt is not stored
    assert b.advance_episodes([stale, (0, replace(other, steps=1))],
                              receipts=[[_receipt("t0", "episode y")], [_receipt("t1", "episode y")]]) == [False, True]
    assert set(a.get_receipts("episode y", ["t0", "t1"])) == {"t1"}


def test_a_costmap_write_whose_receipt_is_taken_is_rolled_back(store: Store) -> None:
    store.put_costmap(_costmap())
    store.update_costmap("c1", lambda cm: replace(cm, zones=[_zone("z1")]), lambda cm: _receipt("z", "zones"))
    with pytest.raises(ReceiptTakenError):
        store.update_costmap("c1", lambda cm: replace(cm, zones=[_zone("z1"), _zone("z2")]),
                             lambda cm: _receipt("z", "zones"))
    kept = store.get_costmap("c1")
    assert kept is not None and [z.id for z in kept.zones] == ["z1"] and kept.version == 2
    with pytest.raises(ReceiptTakenError):
        store.copy_costmap("c1", "c2", "copy", lambda cm: _receipt("z", "zones"))
    assert store.get_costmap("c2") is None


def test_purge_drops_receipts_past_their_age(store: Store) -> None:
    store.put_plans([_plan(9)], [_receipt("old")])
    later = datetime.now(UTC) + timedelta(seconds=5)
    store.purge(later - timedelta(days=30), later - timedelta(days=30), 10**6, 10**6, receipts_before=later)
    assert store.get_receipt("POST /v1/plan", "old") is None and store.get_plan(f"{9:032x}") is not None


def rows(store: Store) -> JobRows[EvaluationRecord]:
    return JobRows(store, "evaluations", EvaluationRecord)


def _evaluation(owner: str, when: str, status: str = "running") -> EvaluationRecord:
    return EvaluationRecord(evaluation_id="e" * 32, plan_id="p" * 32, domain="prisoner_escape", status=status,
                            owner=owner, spec={"episodes": 2}, created_at=when, updated_at=when)


def test_an_evaluation_is_claimed_by_one_worker_and_taken_over_only_once_stale(open_store: StoreFactory) -> None:
    """Two workers claim the same evaluation: the first wins, the second gets the first's row back. The second
    takes it over only once the first's row has gone stale (or failed), after which the first's writes fail."""
    a, b = open_store(), open_store()
    t0 = "2030-01-01T00:00:00.000000+00:00"
    won = rows(a).claim(_evaluation("A", t0), stale_before="2029-01-01T00:00:00.000000+00:00")
    assert won.owner == "A" and won.spec == {"episodes": 2}
    assert rows(b).claim(_evaluation("B", t0), stale_before="2029-06-01T00:00:00.000000+00:00").owner == "A"
    progressed = replace(won, results=[{"index": 0}], updated_at="2030-01-01T00:00:01.000000+00:00")
    assert rows(a).update(progressed)
    assert rows(b).update(replace(progressed, owner="B")) is False  # not B's to write
    # A's last sign of life was 00:00:01: stale by 00:00:02
    taken = rows(b).claim(_evaluation("B", "2030-01-01T00:01:00.000000+00:00"),
                               stale_before="2030-01-01T00:00:02.000000+00:00")
    assert taken.owner == "B" and taken.results == []
    assert rows(a).update(progressed) is False  # A lost it
    done = replace(taken, status="done", results=[{"index": 0}, {"index": 1}])
    assert rows(b).update(done)
    assert rows(b).update(done) is False  # a done evaluation is written no more
    # done is never taken over, however old
    assert rows(a).claim(_evaluation("A", t0), stale_before="2099-01-01T00:00:00.000000+00:00").owner == "B"
    stored = rows(a).get("e" * 32)
    assert stored is not None and stored.status == "done" and len(stored.results) == 2
    assert rows(a).delete("e" * 32) and rows(b).get("e" * 32) is None
    assert not rows(a).delete("e" * 32)


def test_a_failed_evaluation_is_claimed_again_at_once(store: Store) -> None:
    t0 = "2030-01-01T00:00:00.000000+00:00"
    rows(store).claim(_evaluation("A", t0), stale_before=t0)
    assert rows(store).update(replace(_evaluation("A", t0), status="failed", error="boom"))
    again = rows(store).claim(_evaluation("B", t0), stale_before="2000-01-01T00:00:00.000000+00:00")
    assert again.owner == "B" and again.status == "running" and again.error is None


def _fit(owner: str, when: str, world: str = "valley") -> FitRecord:
    return FitRecord(fit_id="f" * 32, world=world, status="running", owner=owner, spec={"budget_minutes": 5},
                     created_at=when, updated_at=when)


def test_a_fit_is_a_job_of_its_own_table_and_a_cancelled_one_is_claimed_again(open_store: StoreFactory) -> None:
    a, b = open_store(), open_store()
    fits, evaluations = JobRows(a, "fits", FitRecord), rows(a)
    t0 = "2030-01-01T00:00:00.000000+00:00"
    assert fits.claim(_fit("A", t0), stale_before=t0).owner == "A"
    assert evaluations.get("f" * 32) is None  # tables apart
    assert JobRows(b, "fits", FitRecord).claim(_fit("B", t0), stale_before=t0).owner == "A"
    moved = replace(_fit("A", t0), progress={"stage": "sac", "done": 10, "total": 100},
                    updated_at="2030-01-01T00:00:05.000000+00:00")
    assert fits.update(moved)
    assert fits.update(replace(moved, status="cancelled"))
    assert fits.update(moved) is False  # cancelled: written no more
    again = JobRows(b, "fits", FitRecord).claim(_fit("B", t0), stale_before="2000-01-01T00:00:00.000000+00:00")
    assert again.owner == "B" and again.progress == {}
    assert [f.fit_id for f in fits.list("valley")] == ["f" * 32] and fits.list("harbour") == []


def test_an_archive_is_stored_once_per_version_and_the_newest_is_the_current(store: Store) -> None:
    first = ArchiveRecord("bundle", "valley", "a" * 64, b"\x00tar one", {"fit_id": "x"}, "2030-01-01T00:00:00+00:00")
    second = ArchiveRecord("bundle", "valley", "b" * 64, b"tar two", {"fit_id": "y"}, "2030-01-02T00:00:00+00:00")
    assert store.put_archive(first) and not store.put_archive(first)
    assert store.put_archive(second)
    assert store.get_archive("bundle", "valley") == second
    assert store.get_archive("bundle", "valley", "a" * 64) == first
    assert store.get_archive("world", "valley") is None
    assert store.latest_archives("bundle") == {"valley": ("b" * 64, {"fit_id": "y"}, "2030-01-02T00:00:00+00:00")}
