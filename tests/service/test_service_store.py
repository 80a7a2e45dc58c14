"""The store and what the service keeps: retention, bounded caches, restarts, damaged files, startup errors."""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from models.checkpoint import CHECKPOINT_DIR
from service.app import create_app
from service.byte_cache import ByteBoundedCache
from service.config import Settings
from service.records import PlanRecord
from service.schemas.plan import Candidate
from service.store import SqliteStore, StoreError
from sim.domains import DOMAINS

PLAN = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "seed": 0}
DEFAULT = "prisoner_escape-default"
GRID_JSON = {"content-type": "application/json"}


ROOT = Path(__file__).resolve().parents[2]


def _client(tmp_path: Path, **kw) -> TestClient:
    return TestClient(create_app(Settings(data_dir=tmp_path, **kw)))


def _path() -> list[list[float]]:
    return np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()


# ---------------------------------------------------------------------------------------------------- retention
def test_plans_and_episodes_past_their_ttl_or_the_caps_are_purged(tmp_path: Path) -> None:
    with _client(tmp_path, plan_ttl_s=3600, episode_ttl_s=600, max_plans=3, max_episodes=1000) as c:
        services = c.app.state.services
        plans = [c.post("/v1/plan", json={**PLAN, "seed": k}).json()["plan_id"] for k in range(5)]
        eps = [c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": _path()}).json()["episode_id"]
               for _ in range(2)]
        assert services.store.counts()["plans"] == 5
        purged = services.retention.purge()  # now: only the cap applies
        assert purged.plans == 2 and purged.episodes == 0
        assert [c.get(f"/v1/costmaps/{DEFAULT}/image.png?plan_id={p}").status_code for p in plans] == \
               [404, 404, 200, 200, 200]  # the oldest two went
        later = datetime.now(UTC) + timedelta(seconds=601)  # the episodes' TTL has passed, the plans' has not
        assert services.retention.purge(later).episodes == 2
        assert all(c.get(f"/v1/episodes/{e}").status_code == 404 for e in eps)
        assert services.retention.purge(datetime.now(UTC) + timedelta(seconds=3601)).plans == 3
        assert services.store.counts()["plans"] == 0


def test_expired_zones_never_block_a_live_one_and_are_dropped_first(tmp_path: Path) -> None:
    with _client(tmp_path, max_zones=5) as c:
        # after the app has started (loading the models takes seconds on a busy machine): still to come when sent
        soon = datetime.now(UTC) + timedelta(seconds=2)
        past = soon.isoformat()
        for k in range(5):
            r = c.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": f"old{k}", "shape": "circle",
                                                              "center": [500, 500 + k], "radius": 50,
                                                              "expires_at": past})
            assert r.status_code == 201
        services = c.app.state.services
        time.sleep(max(0.0, (soon - datetime.now(UTC)).total_seconds()) + 0.1)  # the five zones expire
        r = c.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": "live", "shape": "circle", "center": [900, 900],
                                                          "radius": 50})
        assert r.status_code == 201, r.json()
        ids = [z["id"] for z in r.json()["zones"]]
        assert ids == ["old1", "old2", "old3", "old4", "live"]  # the longest expired made room
        for k in range(4):
            assert c.post(f"/v1/costmaps/{DEFAULT}/zones", json={"id": f"new{k}", "shape": "circle",
                                                                 "center": [900, 1000 + k], "radius": 50}
                          ).status_code == 201
        over = c.post(f"/v1/costmaps/{DEFAULT}/zones", json={"shape": "circle", "center": [900, 1200], "radius": 5})
        assert over.status_code == 422 and over.json()["error"]["code"] == "too_many_zones"
        assert len(services.costmaps.get(DEFAULT).zones) == 5


def test_the_costmap_cache_is_bounded_and_listing_reads_no_grid(tmp_path: Path, monkeypatch) -> None:
    cache = ByteBoundedCache[str](100)
    for k in range(5):
        cache.put(f"k{k}", f"v{k}", 40)
    assert len(cache) == 2 and cache.nbytes == 80 and cache.get("k0") is None and cache.get("k4") == "v4"
    cache.put("huge", "h", 1000)  # the newest entry stays, whatever its size
    assert len(cache) == 1 and cache.get("huge") == "h"

    with _client(tmp_path, costmap_cache_mb=1, max_costmap_cells=60_000) as c:
        grid = json.dumps(np.full((243, 243), 0.2).tolist())  # 472 KB as float64
        for k in range(6):
            assert c.put(f"/v1/costmaps/up{k}?domain=prisoner_escape", content=grid, headers=GRID_JSON
                         ).status_code == 201  # created
            c.post("/v1/plan", json={**PLAN, "costmap_id": f"up{k}"})
        services = c.app.state.services
        assert services.costmaps._by_id.nbytes <= 2**20 and services.costmaps._effective.nbytes <= 2**20
        assert len(services.costmaps._by_id) < 6

        def no_grids(*_):  # listing must not decode any stored grid
            raise AssertionError("a grid was read")

        monkeypatch.setattr("service.store.sqlite.costmap_from_row", no_grids)
        listed = c.get("/v1/costmaps").json()
        assert {f"up{k}" for k in range(6)} <= {x["id"] for x in listed}
        assert all(x["rows"] == 243 for x in listed if x["id"].startswith("up"))


# ---------------------------------------------------------------------------------------------------- restarts
def test_an_operators_upload_to_a_default_costmap_survives_restarts(tmp_path: Path) -> None:
    upload = json.dumps(np.full((243, 243), 0.3).tolist())
    with _client(tmp_path) as c:
        r = c.put(f"/v1/costmaps/{DEFAULT}?domain=prisoner_escape", content=upload, headers=GRID_JSON)
        assert r.status_code == 200
        version = r.json()["version"]
    for _ in range(2):
        with _client(tmp_path) as c:
            info = c.get(f"/v1/costmaps/{DEFAULT}").json()
            assert info["source"] == "uploaded" and info["version"] == version
            assert c.app.state.services.costmaps.get(DEFAULT).grid.max() == pytest.approx(0.3)


def test_a_changed_shipped_costmap_replaces_an_upload_once(tmp_path: Path) -> None:
    upload = json.dumps(np.full((243, 243), 0.3).tolist())
    with _client(tmp_path) as c:
        c.put(f"/v1/costmaps/{DEFAULT}?domain=prisoner_escape", content=upload, headers=GRID_JSON)
    store = SqliteStore(tmp_path / "service.sqlite3")  # as if an older checkpoint had been installed
    store.set_meta(f"installed_default:{DEFAULT}", "learned from rollouts (an older file)")
    store.close()
    with _client(tmp_path) as c:
        first = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert first["source"] != "uploaded"
    with _client(tmp_path) as c:
        assert c.get(f"/v1/costmaps/{DEFAULT}").json()["version"] == first["version"]


# ---------------------------------------------------------------------------------------------------- settings
def test_an_empty_api_key_is_refused_at_startup() -> None:
    with pytest.raises(ValidationError, match="empty"):
        Settings(api_key="")
    with pytest.raises(ValidationError, match="empty"):
        Settings(api_key="   ")
    out = subprocess.run([sys.executable, "-m", "service"], env={"DRP_API_KEY": "", "PATH": "/usr/bin"},
                         capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "DRP_API_KEY" in out.stderr and "empty" in out.stderr


@pytest.mark.parametrize(("key", "says"), [("k", "at least 16"), ("0123456789abcde", "at least 16"),
                                           (" 0123456789abcdef", "spaces"), ("0123456789abcdef\t", "spaces")])
def test_a_short_or_padded_api_key_is_refused_at_startup(key: str, says: str) -> None:
    with pytest.raises(ValidationError, match=says):
        Settings(api_key=key)
    assert Settings(api_key="0123456789abcdef").api_key == "0123456789abcdef"  # 16 is enough


# ---------------------------------------------------------------------------------------------------- damage
def _damaged_copy(tmp_path: Path, name: str, damage: Callable[[bytes], bytes], monkeypatch) -> Path:
    """A bundles folder holding Prisoner Escape as a bundle: the shipped files linked, ``name``'s weights damaged.
    Returns the folder to serve as DRP_BUNDLES_DIR (with no built-in domain). Serving it registers the bundle as
    the process's ``prisoner_escape``; the built-in one is put back after the test."""
    monkeypatch.setitem(DOMAINS, "prisoner_escape", DOMAINS["prisoner_escape"])
    shipped = CHECKPOINT_DIR / f"{name}.safetensors"
    bundle = tmp_path / "bundles" / "prisoner_escape"
    bundle.mkdir(parents=True)
    shutil.copy(ROOT / "worlds" / "prisoner_escape.toml", bundle / "world.toml")
    for f in CHECKPOINT_DIR.glob("prisoner_escape_*"):
        if f.name != shipped.name:
            (bundle / f.name).symlink_to(f)
    (bundle / shipped.name).write_bytes(damage(shipped.read_bytes()))
    return bundle.parent


def test_a_damaged_learned_costmap_is_a_labelled_stand_in_and_readyz_says_degraded(tmp_path: Path,
                                                                                  monkeypatch) -> None:
    def flip_a_byte(data: bytes) -> bytes:  # the manifest's sha256 no longer matches
        out = bytearray(data)
        out[len(out) // 2] ^= 0xFF
        return bytes(out)

    bundles = _damaged_copy(tmp_path, "prisoner_escape_costmap", flip_a_byte, monkeypatch)
    with _client(tmp_path / "data", domains=(), bundles_dir=bundles) as c:
        costmap = next(m for m in c.get("/v1/models").json() if m["name"] == "prisoner_escape_costmap")
        assert costmap["trained"] is False
        assert not c.get("/v1/costmaps/prisoner_escape-paper").json()["source"].startswith("learned")
        assert c.get(f"/v1/costmaps/{DEFAULT}").json()["measure"] == "hazard"  # the default is not touched
        ready = c.get("/readyz")
        assert ready.status_code == 200 and ready.json()["status"] == "degraded"
        assert any("prisoner_escape_costmap" in p for p in ready.json()["problems"])


def test_a_damaged_hazard_leaves_the_papers_costmap_as_the_default_and_readyz_says_degraded(
        tmp_path: Path, monkeypatch) -> None:
    bundles = _damaged_copy(tmp_path, "prisoner_escape_hazard", lambda data: data[:-100], monkeypatch)
    with _client(tmp_path / "data", domains=(), bundles_dir=bundles) as c:
        hazard = next(m for m in c.get("/v1/models").json() if m["name"] == "prisoner_escape_hazard")
        assert hazard["trained"] is False and "not served" in hazard["summary"]["hazard"]
        default = c.get(f"/v1/costmaps/{DEFAULT}").json()
        assert default["source"].startswith("learned") and default["measure"] == "risk"
        best = c.post("/v1/plan", json={**PLAN, "planner": "diffusion"}).json()["best"]
        assert best["expected_detections"] is None  # no hazard, no calibrated figure
        ready = c.get("/readyz").json()
        assert ready["status"] == "degraded" and any("prisoner_escape_hazard" in p for p in ready["problems"])


def _bulky_plans() -> list[PlanRecord]:
    """300 plans of about 3 KB each: a store file of many pages."""
    best = Candidate(waypoints=[(0.0, 0.0)], hideout_index=0, cost=0.0, length=0.0, valid=True)
    return [PlanRecord(plan_id=f"p{k}", domain="prisoner_escape", request={"blob": "x" * 3000}, costmap_id=DEFAULT,
                       costmap_version=1, best=best) for k in range(300)]


def test_a_damaged_policy_checkpoint_is_a_labelled_stand_in_and_readyz_says_degraded(tmp_path: Path,
                                                                                     monkeypatch) -> None:
    bundles = _damaged_copy(tmp_path, "prisoner_escape_sac_global", lambda data: data[:-100], monkeypatch)
    with _client(tmp_path / "data", domains=(), bundles_dir=bundles) as c:
        policies = {m["name"]: m for m in c.get("/v1/models").json() if m["kind"] == "policy"}
        damaged = policies["prisoner_escape_policy_global"]
        assert damaged["trained"] is False and "stand-in" in damaged["summary"]["policy"]
        ready = c.get("/readyz").json()
        assert ready["status"] == "degraded"
        assert [p for p in ready["problems"] if "sac" in p] == [
            p for p in ready["problems"] if "prisoner_escape_sac_global" in p] != []  # only the damaged file


def _filled_store(path: Path) -> None:
    store = SqliteStore(path)
    store.put_plans(_bulky_plans())
    store.close()


def _damage_a_page(db: Path) -> None:
    sqlite3.connect(db).execute("PRAGMA wal_checkpoint(TRUNCATE)").close()
    raw = bytearray(db.read_bytes())
    page = 4096
    middle = (len(raw) // page // 2) * page
    raw[middle:middle + page] = b"\xa5" * page
    db.write_bytes(bytes(raw))


def test_a_damaged_page_makes_readyz_unavailable(tmp_path: Path, caplog) -> None:
    with _client(tmp_path, store_page_check_s=0) as c:  # 0: every probe reads every page before it answers
        assert c.get("/readyz").json()["status"] == "ok"
        c.app.state.services.store.put_plans(_bulky_plans())
        _damage_a_page(tmp_path / "service.sqlite3")
        with caplog.at_level("WARNING", logger="service"):
            ready = c.get("/readyz")
            assert c.get("/readyz").status_code == 503
        assert ready.status_code == 503 and ready.json()["status"] == "unavailable"
        assert ready.json()["store"] == "sqlite" and str(tmp_path) not in ready.text  # the probe is public
        logged = [r.getMessage() for r in caplog.records if "not ready" in r.getMessage()]
        assert len(logged) == 1 and str(tmp_path / "service.sqlite3") in logged[0]  # once, not every probe


def test_probes_answer_while_the_page_check_runs_and_a_damaged_page_shows_after_it(tmp_path: Path,
                                                                                   monkeypatch) -> None:
    with _client(tmp_path, store_page_check_s=0.05) as c:
        store = c.app.state.services.store
        store.put_plans(_bulky_plans())
        _damage_a_page(tmp_path / "service.sqlite3")
        scanning, release = threading.Event(), threading.Event()
        check_pages = store.check_pages

        def held() -> str | None:
            scanning.set()
            release.wait(30)
            return check_pages()

        monkeypatch.setattr(store, "check_pages", held)
        time.sleep(0.1)  # past the interval: this probe starts the page check in the background
        first = c.get("/readyz")
        assert scanning.wait(10)
        during = c.get("/readyz")  # the check is held: a probe that waited for it would hang here
        answered_while_held = not release.is_set()
        release.set()
        assert answered_while_held and first.status_code == during.status_code == 200
        deadline = time.monotonic() + 30
        while (ready := c.get("/readyz")).status_code == 200 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ready.status_code == 503 and ready.json()["status"] == "unavailable"


def test_the_page_check_reads_beside_the_processs_writers(tmp_path: Path) -> None:
    store = SqliteStore(tmp_path / "service.sqlite3")
    store.put_plans(_bulky_plans())
    done: list[str | None] = []
    with store._lock:  # as a write in progress holds it
        scan = threading.Thread(target=lambda: done.append(store.check_pages()))
        scan.start()
        scan.join(30)
        finished_under_the_lock = not scan.is_alive()
    scan.join()
    store.close()
    assert finished_under_the_lock and done == [None]


@pytest.mark.parametrize("damage", ["garbage", "truncated", "directory"])
def test_a_bad_store_is_one_line_that_names_the_file(tmp_path: Path, damage: str) -> None:
    db = tmp_path / "service.sqlite3"
    if damage == "garbage":
        db.write_bytes(b"this is not a database" * 100)
    elif damage == "truncated":
        _filled_store(db)
        sqlite3.connect(db).execute("PRAGMA wal_checkpoint(TRUNCATE)").close()
        db.write_bytes(db.read_bytes()[: db.stat().st_size // 3])
    else:
        db.mkdir()
    with pytest.raises(StoreError) as err:
        SqliteStore(db)
    assert str(db) in str(err.value) and "DRP_DATA_DIR" in str(err.value)
    out = subprocess.run([sys.executable, "-m", "service"], env={"DRP_DATA_DIR": str(tmp_path), "PATH": "/usr/bin"},
                         capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "Traceback" not in out.stderr and str(db) in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_a_store_error_during_a_request_is_a_503_that_names_no_infrastructure(tmp_path: Path, monkeypatch,
                                                                             caplog) -> None:
    with _client(tmp_path) as c:
        def malformed(*_):
            raise sqlite3.DatabaseError("database disk image is malformed")

        monkeypatch.setattr(SqliteStore, "get_episodes", malformed)
        with caplog.at_level("ERROR", logger="service"):
            r = c.get(f"/v1/episodes/{'a' * 32}")
        assert r.status_code == 503 and r.json()["error"]["code"] == "store_unavailable"
        assert r.headers["Retry-After"] == "1"
        assert str(tmp_path) not in r.text and "malformed" not in r.text
        assert any(str(tmp_path / "service.sqlite3") in m and "malformed" in m for m in caplog.messages)


@pytest.mark.parametrize("fast_lane", [True, False], ids=["fast-lane", "fastapi"])
def test_a_store_error_on_a_hot_route_is_the_same_503(tmp_path: Path, monkeypatch, fast_lane: bool) -> None:
    with _client(tmp_path, fast_lane=fast_lane) as c:
        def malformed(*_):
            raise sqlite3.DatabaseError("database disk image is malformed")

        monkeypatch.setattr(SqliteStore, "get_episodes", malformed)  # what every episode read goes through
        r = c.post(f"/v1/episodes/{'a' * 32}/step", json={"observation": [0.0] * 25})
        assert r.status_code == 503 and r.json()["error"]["code"] == "store_unavailable"
        assert r.headers["Retry-After"] == "1" and str(tmp_path) not in r.text
        r = c.post("/v1/episodes/step", json={"steps": [{"episode_id": "a" * 32, "observation": [0.0] * 25}]})
        assert r.status_code == 503 and r.json()["error"]["code"] == "store_unavailable"


def test_an_episode_record_body_holds_every_field_in_order_and_round_trips() -> None:
    import dataclasses

    from service.records import EpisodeRecord

    ep = EpisodeRecord(episode_id="e1", domain="prisoner_escape", view="local", waypoints=[(1.0, 2.0), (3.0, 4.5)],
                       waypoint_index=1, finished=False, policy="sac", steps=7, seed=42, deterministic=True,
                       created_at="2030-01-01T00:00:00+00:00")
    body = ep.body()
    assert list(body) == [f.name for f in dataclasses.fields(EpisodeRecord)]  # a new field must reach the store
    assert EpisodeRecord.from_body(json.loads(json.dumps(body))) == ep


def test_a_store_from_before_the_episode_listing_is_migrated_at_open(tmp_path: Path) -> None:
    """An older file's episodes table has no created_at column nor the step state's: opening it adds them from
    each body's copy, so the listing shows the old episodes in their order and steps go on from their counts."""
    path = tmp_path / "service.sqlite3"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE episodes (id TEXT PRIMARY KEY, body TEXT NOT NULL, updated_at TEXT NOT NULL)")
    for k, created in enumerate(("2026-01-01T00:00:00+00:00", "2026-02-01T00:00:00+00:00")):
        body = {"episode_id": f"{k:032x}", "domain": "prisoner_escape", "view": "global", "waypoints": [[0, 0]],
                "waypoint_index": 1, "finished": False, "policy": "p", "steps": 5 * k, "created_at": created}
        db.execute("INSERT INTO episodes VALUES (?, ?, ?)", (f"{k:032x}", json.dumps(body), created))
    db.commit()
    db.close()
    store = SqliteStore(path)
    try:
        listed = store.list_episodes(None, 10, None)
        assert [e.episode_id for e in listed] == [f"{1:032x}", f"{0:032x}"]  # newest first
        assert store.list_episodes(None, 10, (listed[0].created_at, listed[0].episode_id))[0].episode_id == \
            f"{0:032x}"
        # the step state moved into columns: a step compares against the migrated count
        assert [e.steps for e in listed] == [5, 0]
        assert store.advance_episodes([(5, replace(listed[0], steps=6))]) == [True]
        assert store.advance_episodes([(5, replace(listed[0], steps=6))]) == [False]
        assert store.get_episode(f"{1:032x}").steps == 6
    finally:
        store.close()


def test_a_store_whose_trails_were_one_text_in_the_row_keeps_them(tmp_path: Path) -> None:
    """Files from when an episode's trail was a text column of its row: opening moves it to the trail table, in
    front of the steps that follow."""
    path = tmp_path / "service.sqlite3"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE episodes (id TEXT PRIMARY KEY, body TEXT NOT NULL, updated_at TEXT NOT NULL, "
               "created_at TEXT NOT NULL DEFAULT '', trail TEXT NOT NULL DEFAULT '')")
    body = {"episode_id": "e" * 32, "domain": "prisoner_escape", "view": "global", "waypoints": [[0, 0], [9, 9]],
            "waypoint_index": 1, "finished": False, "policy": "p", "steps": 2, "created_at": "2026-01-01"}
    db.execute("INSERT INTO episodes VALUES (?, ?, ?, ?, ?)", ("e" * 32, json.dumps(body), "2026-01-01",
                                                                "2026-01-01", "1,2;3,4;"))
    db.commit()
    db.close()
    store = SqliteStore(path)
    try:
        assert store.episode_positions("e" * 32) == [(1.0, 2.0), (3.0, 4.0)]
        ep = store.get_episode("e" * 32)
        assert store.advance_episodes([(2, replace(ep, steps=3))], positions=[(5.0, 6.0)]) == [True]
        assert store.episode_positions("e" * 32) == [(1.0, 2.0), (3.0, 4.0), (5.0, 6.0)]
        assert store.delete_episode("e" * 32) and store.episode_positions("e" * 32) == []
    finally:
        store.close()
