"""``/v1/worlds`` and ``/v1/fits``: a world uploaded and checked as models.fit checks it, fitted as a job, and its
bundle served by every replica on the store."""

from __future__ import annotations

import base64
import itertools
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from clients import ApiError, PlannerClient
from deploy.local import processes_with
from service.fit_jobs import read_progress
from sim.domains import DOMAINS
from sim.world import get_world

from ..tiny_world import write_world
from .common import make_client

KEY = "test-key-0123456789"
AUTH = {"X-API-Key": KEY}
# the tiny world's fit in about half a minute: every stage the service needs to serve it (no evaluation, no report)
TINY_PLAN = {"paths": 60, "diffusion_minutes": 0.05, "sac_steps": 256, "num_envs": 32, "costmap_episodes": 20,
             "eval_episodes": 2}
SERVED_STAGES = ["check", "dataset", "diffusion", "sac", "costmap"]


@pytest.fixture
def world_text(tmp_path: Path) -> str:
    return write_world(tmp_path).read_text()


def test_a_bad_world_is_refused_naming_every_problem_by_key_and_line(tmp_path: Path, world_text: str) -> None:
    bad = world_text.replace("[[350, 40]]", "[[160, 100]]").replace("horizon = 120", 'horizon = "soon"')
    with make_client(tmp_path, domains=(), bundles_dir=None, api_key=KEY) as client:
        assert client.post("/v1/worlds", json={"world": world_text}).status_code == 401
        r = client.post("/v1/worlds", headers=AUTH, json={"world": bad})
        assert r.status_code == 422
        error = r.json()["error"]
        assert error["code"] == "world_invalid" and error["field"] == "world"
        lines = bad.splitlines()
        (problem,) = error["problems"]  # the value problems first: the layers are built only for a valid file
        assert problem["key"] == "horizon" and lines[problem["line"] - 1] == 'horizon = "soon"'
        r = client.post("/v1/worlds", headers=AUTH, json={"world": world_text.replace("[[350, 40]]", "[[160, 100]]")})
        (problem,) = r.json()["error"]["problems"]
        assert problem["key"] == "hideouts.known[0]" and "inside an obstacle" in problem["message"]
        assert lines[problem["line"] - 1].startswith("known = [[160, 100]]")
        r = client.post("/v1/worlds", headers=AUTH, json={"world": world_text + "\n[[[broken"})
        assert r.status_code == 422 and r.json()["error"]["problems"][0]["key"] == "(syntax)"
        assert client.get("/v1/worlds").json() == []  # nothing refused was stored


@pytest.mark.parametrize(("change", "key", "says"), [
    (lambda t: 'extends = "../../etc/world.toml"\n' + t, "extends", "a shipped world by its name only"),
    (lambda t: 'models_from = "prisoner_escape"\n' + t, "models_from", "its own models"),
    (lambda t: t.replace('kind = "uniform"\nvalue = 0.6', 'kind = "raster"\nfile = "../secret.png"'),
     "visibility.file", "without '..'"),
])
def test_an_upload_reads_nothing_of_the_servers_disk(tmp_path: Path, world_text: str, change, key: str,
                                                     says: str) -> None:
    with make_client(tmp_path, domains=(), bundles_dir=None) as client:
        r = client.post("/v1/worlds", json={"world": change(world_text)})
        assert r.status_code == 422, r.text
        problems = {p["key"]: p["message"] for p in r.json()["error"]["problems"]}
        assert says in problems[key]


def test_the_same_files_are_one_version_and_a_changed_raster_another(tmp_path: Path, world_text: str) -> None:
    raster = world_text.replace('kind = "uniform"\nvalue = 0.6', 'kind = "raster"\nfile = "vis.npy"')
    buf = tmp_path / "vis.npy"
    np.save(buf, np.full((30, 40), 0.5))
    body = {"world": raster, "files": {"vis.npy": base64.b64encode(buf.read_bytes()).decode()}}
    with make_client(tmp_path, domains=(), bundles_dir=None) as client:
        first = client.post("/v1/worlds", json=body)
        assert first.status_code == 201 and first.headers["Location"] == "/v1/worlds/tiny_yard"
        again = client.post("/v1/worlds", json=body)
        assert again.status_code == 200 and again.json() == first.json()
        np.save(buf, np.full((30, 40), 0.4))
        changed = client.post("/v1/worlds", json={**body, "files": {"vis.npy": base64.b64encode(
            buf.read_bytes()).decode()}})
        assert changed.status_code == 201 and changed.json()["version"] != first.json()["version"]
        assert client.get("/v1/worlds/tiny_yard").json()["version"] == changed.json()["version"]  # the newest
        old = client.get("/v1/worlds/tiny_yard", params={"version": first.json()["version"]}).json()
        assert old["files"] == ["vis.npy", "world.toml"] or old["files"] == ["world.toml", "vis.npy"]
        r = client.post("/v1/worlds", json={**body, "files": {"vis.npy": "not base64!"}})
        assert r.status_code == 422 and r.json()["error"]["field"] == "files.vis.npy"
        r = client.post("/v1/worlds", json={**body, "files": {"../vis.npy": "AAAA"}})
        assert r.status_code == 422


def test_an_upload_says_what_the_file_means_and_warns_of_the_old_spawn_box(tmp_path: Path, world_text: str) -> None:
    old = world_text.replace("rect = [10, 10, 60, 60]", "box = [10, 60, 10, 60]")
    with make_client(tmp_path, domains=(), bundles_dir=None) as client:
        world = client.post("/v1/worlds", json={"world": old}).json()
        (warning,) = world["warnings"]
        assert warning["key"] == "spawn.box" and "write rect = [10, 10, 60, 60]" in warning["message"]
        assert old.splitlines()[warning["line"] - 1] == "box = [10, 60, 10, 60]"
        assert world["summary"][0].startswith("tiny_yard: 400 x 300 cells of 5 m")
        assert any("guard_1: 8 cells/step" in line for line in world["summary"])


def test_a_shipped_worlds_name_is_not_taken_by_an_upload(tmp_path: Path) -> None:
    text = (Path(__file__).parents[2] / "worlds" / "prisoner_escape.toml").read_text()
    with make_client(tmp_path, bundles_dir=None) as client:
        r = client.post("/v1/worlds", json={"world": text})
        assert r.status_code == 409 and r.json()["error"]["code"] == "name_taken"


def test_progress_is_read_from_the_fits_own_bars() -> None:
    spec = {"stages": SERVED_STAGES, "budget_minutes": 10.0, "plan": {"paths": 60}}
    log = ("stage check ...\nstage check: done in 0 s\nstage dataset ...\n"
           "RRT* yard:  10%|#         | 6/60 [00:01<00:09,  6.00path/s]\r"
           "RRT* yard:  45%|####5     | 27/60 [00:03<00:04,  7.20path/s]\n")
    p = read_progress(log, spec)
    assert (p["stage"], p["stages_done"], p["done"], p["total"], p["unit"]) == ("dataset", ["check"], 27, 60, "path")
    # 4 s left in the bar, then the budget's shares of the stages not started: diffusion 8 %, sac 62 %, costmap 6 %
    assert p["eta_s"] == pytest.approx(4 + 0.76 * 600)
    log += "stage dataset: done in 5 s\nstage diffusion ...\n" \
           "diffusion yard:  26%|##6 | 78/300 [00:05<00:14, 15.2epoch/s, best=0.0409@84, val=0.0409]\n"
    p = read_progress(log, spec)
    assert (p["stage"], p["done"], p["unit"], p["step"]) == ("diffusion", 78, "epoch", "diffusion yard")
    log += "stage diffusion: done in 9 s\n"
    p = read_progress(log, spec)
    assert p["stage"] is None and p["done"] is None  # between stages: no bar of a finished one
    assert p["log_tail"][-1] == "stage diffusion: done in 9 s"


def test_the_stages_come_from_the_fits_record_and_a_stages_deadline_caps_its_eta() -> None:
    """A 16 kB log tail of a long fit holds only SAC's bar: the stages done are the record's, and SAC, sized by the
    budget, ends at its share's deadline whatever its bar says."""
    spec = {"stages": SERVED_STAGES, "budget_minutes": 10.0, "plan": {"paths": 0, "sac_steps": 0}}
    record = {"stages": {"check": {"finished": "x"}, "dataset": {"finished": "x"}, "diffusion": {"finished": "x"},
                         "sac": {"started": "2030-01-01T00:00:00Z"}}}
    log = "SAC yard (global + local):   3%|3 | 100000/2900000 [00:30<14:00, 3333.33step/s]\n"
    p = read_progress(log, spec, record, now=datetime(2030, 1, 1, 0, 5, tzinfo=UTC))
    assert (p["stage"], p["stages_done"]) == ("sac", ["check", "dataset", "diffusion"])
    assert (p["done"], p["total"], p["unit"]) == (100000, 2900000, "step")
    # the bar says 14 minutes; SAC's share of 10 minutes is 6.2, 5 of them gone: 1.2 left, then the costmap's 6 %
    assert p["eta_s"] == pytest.approx(0.62 * 600 - 300 + 0.06 * 600)


def test_a_world_uploaded_and_fitted_in_a_job_is_served_by_every_replica(tmp_path: Path, world_text: str) -> None:
    """Upload, fit (a real models.fit in its own process), watch, and plan on the result; a second app on the same
    store, started before the fit finished, serves the published bundle too."""
    store = tmp_path / "store"
    with make_client(store, domains=(), bundles_dir=None, api_key=KEY, fit_update_s=0.5) as a, \
            make_client(store, domains=(), bundles_dir=None, api_key=KEY, bundle_sync_s=0.5) as b:
        client = PlannerClient(transport=a._transport, base_url="http://testserver", api_key=KEY)  # type: ignore[attr-defined]
        path = tmp_path / "upload" / "world.toml"
        path.parent.mkdir()
        path.write_text(world_text)
        world = client.upload_world(path)
        fit = client.fit("tiny_yard", budget_minutes=5, stages=SERVED_STAGES, plan=TINY_PLAN)
        assert fit.status == "running" and fit.world_version == world.version
        assert client.fit("tiny_yard", budget_minutes=5, stages=SERVED_STAGES, plan=TINY_PLAN).fit_id == fit.fit_id
        seen: set[str] = set()
        units: set[str] = set()
        deadline = time.monotonic() + 240
        while fit.status == "running" and time.monotonic() < deadline:
            fit = client.fit_status(fit.fit_id)
            seen.update(fit.progress.stages_done)
            if fit.progress.unit:
                units.add(fit.progress.unit)
            time.sleep(0.5)
        assert fit.status == "done", (fit.error, fit.progress.log_tail)
        assert fit.progress.stages_done == SERVED_STAGES and {"path", "step"} <= units
        assert fit.bundle_version is not None and len(fit.bundle_version) == 64
        for app in (a, b):
            deadline = time.monotonic() + 30
            while app.get("/v1/domains/tiny_yard").status_code != 200 and time.monotonic() < deadline:
                time.sleep(0.5)
            info = app.get("/v1/domains/tiny_yard").json()
            assert fit.bundle_version in info["source"]  # the published version, unpacked where this app serves it
            r = app.post("/v1/plan", headers=AUTH, json={"domain": "tiny_yard", "start": [30, 30],
                                                         "hideouts": [[350, 40]], "seed": 0, "num_samples": 20,
                                                         "return_candidates": True})
            assert r.status_code == 200, r.text
            land = get_world(DOMAINS["tiny_yard"]).land
            valid = [c for c in r.json()["candidates"] if c["valid"]]
            assert valid
            for candidate in valid:
                pts = np.asarray(candidate["waypoints"])
                dense = np.concatenate([np.linspace(p, q, 60) for p, q in itertools.pairwise(pts)])
                assert not land[dense[:, 0].astype(int), dense[:, 1].astype(int)].any()  # 0 violations
        done_again = client.fit("tiny_yard", budget_minutes=5, stages=SERVED_STAGES, plan=TINY_PLAN)
        assert done_again.status == "done" and done_again.fit_id == fit.fit_id  # asked again: the stored fit


def test_a_cancelled_fit_leaves_no_process_behind(tmp_path: Path, world_text: str) -> None:
    with make_client(tmp_path, domains=(), bundles_dir=None, fit_update_s=0.3) as client:
        client.post("/v1/worlds", json={"world": world_text})
        r = client.post("/v1/fits", json={"world": "tiny_yard", "budget_minutes": 60,
                                          "plan": {**TINY_PLAN, "paths": 5000}})
        assert r.status_code == 202
        fid = r.json()["fit_id"]
        home = str(tmp_path / "fits" / fid)
        deadline = time.monotonic() + 60
        while client.get(f"/v1/fits/{fid}").json()["progress"]["stage"] != "dataset" and time.monotonic() < deadline:
            time.sleep(0.3)
        assert processes_with(home), "the fit runs in processes of its own"
        assert client.delete(f"/v1/fits/{fid}").status_code == 204
        deadline = time.monotonic() + 20
        while processes_with(home) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not processes_with(home)
        assert client.get(f"/v1/fits/{fid}").status_code == 404
        deadline = time.monotonic() + 10
        while Path(home).exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not Path(home).exists()  # its folder went with it
        with pytest.raises(ApiError):
            PlannerClient(transport=client._transport, base_url="http://testserver").fit_status(fid)  # type: ignore[attr-defined]


@pytest.mark.slow
def test_a_fit_survives_a_kill_9_of_the_service_and_resumes_where_it_stopped(tmp_path: Path,
                                                                             world_text: str) -> None:
    """kill -9 of the service in the middle of the RRT* stage: the fit dies with it (no process writes on); the
    next service takes the fit over once its row is stale, resumes the stage from the shards already written, and
    finishes. The interrupted stage's dataset is byte for byte an uninterrupted fit's."""
    from models import fit as models_fit

    from ..servers import running

    plan = {**TINY_PLAN, "paths": 1200}
    data = tmp_path / "data"
    env = {"DRP_DOMAINS": "[]", "DRP_BUNDLES_DIR": str(tmp_path / "no_bundles"), "DRP_FIT_UPDATE_S": "0.5",
           "DRP_FIT_STALE_S": "3", "DRP_FIT_SWEEP_S": "1"}
    with running(data, **env) as server:
        client = PlannerClient(server.url)
        path = tmp_path / "upload" / "world.toml"
        path.parent.mkdir()
        path.write_text(world_text)
        client.upload_world(path)
        fit = client.fit("tiny_yard", budget_minutes=5, stages=SERVED_STAGES, plan=plan)
        shards = data / "fits" / fit.fit_id / "bundle" / "data" / "tiny_yard_shards"
        deadline = time.monotonic() + 120
        while len(list(shards.glob("*.npz"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        written = len(list(shards.glob("*.npz")))
        assert 3 <= written < 12, "killed in the middle of the dataset stage"
        server.kill9()
    home = str(data / "fits" / fit.fit_id)
    deadline = time.monotonic() + 10
    while processes_with(home) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not processes_with(home), "the fit died with its service"
    with running(data, **env) as server:
        client = PlannerClient(server.url)
        deadline = time.monotonic() + 300
        fit = client.fit_status(fit.fit_id)
        while fit.status == "running" and time.monotonic() < deadline:
            time.sleep(1)
            fit = client.fit_status(fit.fit_id)
        assert fit.status == "done", (fit.error, fit.progress.log_tail)
        log = (data / "fits" / fit.fit_id / "fit.log").read_text()
        assert log.count("stage dataset ...") == 2 and log.count("stage dataset: done") == 1
        assert log.count("stage check: done") == 2  # the world checked again, then the stage resumed
        assert fit.bundle_version is not None and fit.bundle_version in client.domain("tiny_yard").source
    reference = tmp_path / "reference"
    assert models_fit.main([str(path), "--out", str(reference), "--stages", "check,dataset", "--paths",
                            str(plan["paths"]), "--workers", "2"]) == 0
    resumed = data / "fits" / fit.fit_id / "bundle" / "data" / "tiny_yard_paths.npz"
    assert resumed.read_bytes() == (reference / "data" / "tiny_yard_paths.npz").read_bytes()


def test_a_fit_of_some_stages_is_done_but_not_published(tmp_path: Path, world_text: str) -> None:
    with make_client(tmp_path, domains=(), bundles_dir=None, fit_update_s=0.3) as client:
        client.post("/v1/worlds", json={"world": world_text})
        fid = client.post("/v1/fits", json={"world": "tiny_yard", "stages": ["check"]}).json()["fit_id"]
        deadline = time.monotonic() + 60
        while (fit := client.get(f"/v1/fits/{fid}").json())["status"] == "running" and time.monotonic() < deadline:
            time.sleep(0.3)
        assert fit["status"] == "done" and fit["bundle_version"] is None
        assert "not published" in fit["error"] and "tiny_yard_diffusion.safetensors" in fit["error"]
        assert client.app.state.services.store.latest_archives("bundle") == {}  # nothing a replica would fail on
        assert client.get("/v1/domains/tiny_yard").status_code == 404


@pytest.mark.parametrize(("change", "says"), [
    (lambda t: t.replace("[[150, 0], [170, 0], [170, 200], [150, 200]]", "[[150, 0], [170, 0], [160, 3e9]]"),
     "lies more than one extent"),
    (lambda t: t.replace("radius = 30", "radius = 1e300"), "more than twice the map's long side"),
    (lambda t: t.replace("[cameras]", "[cameras]\nseeded = { seed = 1, count = 100000 }"), "count from 1 to 1000"),
    (lambda t: t.replace("[cameras]", "[cameras]\nseeded = { seed = 1, count = 5, min_spacing = 100000.0 }"),
     "could not place 5 seeded cameras"),
    (lambda t: "a" + ".a" * 100_000 + " = 1\n" + t, "a dotted key of 100001 parts"),
    (lambda t: t.replace("extent = { width = 400, height = 300 }", "extent = { width = 20000, height = 20000 }"),
     "at most 36,000,000"),
])
def test_a_hostile_world_is_a_422_not_a_crash_or_a_stall(tmp_path: Path, world_text: str, change, says: str) -> None:
    with make_client(tmp_path, domains=(), bundles_dir=None) as client:
        r = client.post("/v1/worlds", json={"world": change(world_text)})
        assert r.status_code == 422, r.text[:300]
        assert any(says in p["message"] for p in r.json()["error"]["problems"]), r.text[:500]


def test_a_file_the_world_does_not_name_is_refused(tmp_path: Path, world_text: str) -> None:
    with make_client(tmp_path, domains=(), bundles_dir=None) as client:
        r = client.post("/v1/worlds", json={"world": world_text, "files": {"junk.json": "e30="}})
        assert r.status_code == 422 and r.json()["error"]["field"] == "files.junk.json"


def test_workers_unpacking_one_bundle_at_once_each_see_it_whole(tmp_path: Path) -> None:
    """Two workers of one process (two apps in a test, or the threads of one) unpack the same published version at
    once: each gets the whole folder (the first build unpacked both into one part folder, the one's rename tore the
    other's files away, and that version was refused for good)."""
    import threading as th

    from service.archives import pack, version_of
    from service.bundle_sync import BundleSync
    from service.config import Settings
    from service.records import ArchiveRecord
    from service.store import SqliteStore

    src = tmp_path / "src"
    src.mkdir()
    names = [f"part_{i}.bin" for i in range(40)]
    for i, name in enumerate(names):
        (src / name).write_bytes(bytes([i]) * 200_000)
    archive = pack(src, names)
    store = SqliteStore(tmp_path / "store.sqlite3")
    store.put_archive(ArchiveRecord("bundle", "yard", version_of(archive), archive, {}, "2030-01-01T00:00:00+00:00"))
    syncs = [BundleSync(Settings(data_dir=tmp_path / "data"), store, None, None) for _ in range(4)]  # type: ignore[arg-type]
    seen: list[list[str]] = []
    start = th.Barrier(len(syncs))

    def unpack(sync: BundleSync) -> None:
        start.wait()
        folder = sync._unpacked("yard", version_of(archive))
        seen.append(sorted(p.name for p in folder.iterdir()))

    threads = [th.Thread(target=unpack, args=(s,)) for s in syncs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen == [sorted(names)] * len(syncs)
    assert [p.name for p in (tmp_path / "data" / "bundles" / "yard").iterdir()] == [version_of(archive)]
    store.close()
