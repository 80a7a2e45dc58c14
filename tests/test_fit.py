"""``python -m models.fit``: a tiny world fitted end to end, skipped when nothing changed, and served by the API."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from models import fit
from sim.domains import DOMAINS
from sim.world import get_world

from .service.common import make_client
from .tiny_world import write_world

TINY_FIT = ["--paths", "60", "--diffusion-minutes", "0.05", "--sac-steps", "256", "--num-envs", "32",
            "--costmap-episodes", "20", "--eval-episodes", "2", "--workers", "2"]


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("world")
    out = tmp_path_factory.mktemp("bundles") / "tiny_yard"
    assert fit.main([str(write_world(src)), "--out", str(out), *TINY_FIT]) == 0
    return out


def test_every_stage_runs_and_leaves_its_files(bundle: Path) -> None:
    record = json.loads((bundle / "fit.json").read_text())
    assert list(record["stages"]) == list(fit.STAGES)
    for stage in record["stages"].values():
        assert len(stage["inputs_sha256"]) == 64 and stage["seconds"] >= 0
    for f in ("world.toml", "tiny_yard_diffusion.safetensors", "tiny_yard_sac_global.safetensors",
              "tiny_yard_sac_local.safetensors", "tiny_yard_costmap.safetensors", "evaluation.md", "report.md",
              "report/world.png", "report/sample_paths.png"):
        assert (bundle / f).is_file(), f
    assert record["stages"]["dataset"]["metrics"]["paths"] == 60
    assert "| diffusion_rl_map |" in (bundle / "evaluation.md").read_text()
    manifest = json.loads((bundle / "tiny_yard_sac_global.json").read_text())
    assert manifest["domain"] == "tiny_yard" and manifest["metrics"]["env_steps"] >= 256


def test_a_second_fit_skips_what_has_not_changed(bundle: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = json.loads((bundle / "fit.json").read_text())["stages"]
    assert fit.main([str(bundle / "world.toml"), "--out", str(bundle), *TINY_FIT]) == 0
    printed = capsys.readouterr().out
    for stage in ("dataset", "diffusion", "sac", "costmap", "evaluate"):
        assert f"stage {stage}: up to date" in printed
    after = json.loads((bundle / "fit.json").read_text())["stages"]
    assert after["sac"] == before["sac"]


def test_a_bad_world_stops_before_any_training(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    world = write_world(tmp_path, known="[[160, 100]]")  # inside the wall
    assert fit.main([str(world), "--out", str(tmp_path / "b"), *TINY_FIT]) == 2
    err = capsys.readouterr().err
    line = next(n for n, t in enumerate(world.read_text().splitlines(), 1) if t.startswith("known = [[160, 100]]"))
    assert f"{world}:{line}: hideouts.known[0]" in err and "inside an obstacle" in err  # the user's file and line
    assert not (tmp_path / "b").exists()  # a refused fit leaves nothing in --out


def test_a_raster_that_does_not_read_is_named_with_its_key_and_line(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    world = write_world(tmp_path, visibility='kind = "raster"\nfile = "vis.png"')
    (tmp_path / "vis.png").write_bytes(b"not a png")
    assert fit.main([str(world), "--out", str(tmp_path / "b"), *TINY_FIT]) == 2
    err = capsys.readouterr().err
    line = world.read_text().splitlines().index('file = "vis.png"') + 1
    assert f"{world}:{line}: visibility.file: cannot read" in err and "Traceback" not in err
    assert not (tmp_path / "b").exists()


def test_the_service_serves_the_fitted_bundle(bundle: Path, tmp_path: Path) -> None:
    with make_client(tmp_path, domains=(), bundles_dir=bundle.parent) as client:
        listed = client.get("/v1/domains").json()
        assert [d["name"] for d in listed] == ["tiny_yard"]
        info = client.get("/v1/domains/tiny_yard").json()
        assert info["extent"] == {"width": 400, "height": 300} and info["cell_size_m"] == 5.0
        assert info["source"] == str(bundle.resolve()) and len(info["obstacles"]["polygons"]) == 1
        assert {m["kind"] for m in info["models"] if m["trained"]} == {"diffusion", "policy", "costmap", "hazard"}
        r = client.post("/v1/plan", json={"domain": "tiny_yard", "start": [30, 30], "hideouts": [[350, 40]],
                                          "seed": 0})
        assert r.status_code == 200, r.text
        path = np.asarray(r.json()["best"]["waypoints"])
        assert np.allclose(path[0], [30, 30]) and np.allclose(path[-1], [350, 40])
        land = get_world(DOMAINS["tiny_yard"]).land
        dense = np.concatenate([np.linspace(a, b, 50) for a, b in itertools.pairwise(path)])
        assert not land[dense[:, 0].astype(int), dense[:, 1].astype(int)].any()  # around the wall, not through
        assert client.get("/v1/domains/elsewhere").status_code == 404


def test_a_refitted_bundle_is_served_after_a_reload_without_a_restart(bundle: Path, tmp_path: Path) -> None:
    with make_client(tmp_path, domains=(), bundles_dir=bundle.parent, api_key="test-key-0123456789") as client:
        key = {"X-API-Key": "test-key-0123456789"}
        old = {m["name"]: m["version"] for m in client.get("/v1/domains/tiny_yard").json()["models"]}
        default_before = client.get("/v1/costmaps/tiny_yard-default", headers=key).json()
        assert client.post("/v1/domains/tiny_yard/reload").status_code == 401
        # a refit of the costmap from more rollouts: another grid, another file
        refit = [*TINY_FIT, "--stages", "costmap", "--force"]
        refit[refit.index("--costmap-episodes") + 1] = "40"  # twice the rollouts: a grid of a tiny world that 4 more
        # episodes left unchanged was seen (its models are trained for a time, so their rollouts vary by machine)
        assert fit.main([str(bundle / "world.toml"), "--out", str(bundle), *refit]) == 0
        r = client.post("/v1/domains/tiny_yard/reload", headers=key)
        assert r.status_code == 200, r.text
        new = {m["name"]: m["version"] for m in r.json()["models"]}
        manifest = json.loads((bundle / "tiny_yard_costmap.json").read_text())
        hazard = json.loads((bundle / "tiny_yard_hazard.json").read_text())
        assert new["tiny_yard_costmap"] == manifest["sha256"][:12] != old["tiny_yard_costmap"]
        assert new["tiny_yard_hazard"] == hazard["sha256"][:12] != old["tiny_yard_hazard"]
        assert new["tiny_yard_diffusion"] == old["tiny_yard_diffusion"]  # what was not refitted is unchanged
        default_after = client.get("/v1/costmaps/tiny_yard-default", headers=key).json()
        assert default_after["version"] == default_before["version"] + 1
        assert hazard["sha256"][:12] in default_after["source"]  # the default is the bundle's hazard
        paper = client.get("/v1/costmaps/tiny_yard-paper", headers=key).json()
        assert manifest["sha256"][:12] in paper["source"]
        plan = client.post("/v1/plan", headers=key,
                           json={"domain": "tiny_yard", "start": [30, 30], "hideouts": [[350, 40]], "seed": 0})
        assert plan.status_code == 200


def test_a_stage_whose_inputs_changed_starts_afresh(tmp_path: Path) -> None:
    world, out = write_world(tmp_path), tmp_path / "b"
    for paths in ("20", "30"):
        assert fit.main([str(world), "--out", str(out), "--stages", "check,dataset", "--paths", paths]) == 0
    shards = sorted(p.name for p in (out / "data" / "tiny_yard_shards").iterdir())
    assert shards == ["0000000_0000029.npz"]  # the 20-path run's shard is gone, not mixed into the new dataset
    record = json.loads((out / "fit.json").read_text())["stages"]["dataset"]
    assert record["metrics"]["paths"] == 30 and "finished" in record
    assert (record["metrics"]["train"], record["metrics"]["val"]) == (24, 6)


def test_a_stage_resumed_on_the_same_inputs_adds_up_its_runs(tmp_path: Path) -> None:
    """The harbour report said its SAC stage took 8 s: the last of several resumed runs. A stage's seconds now add
    up every run on the same inputs (a change of inputs starts the count afresh), every fit command is kept, and
    the report's stage time takes SAC's training clock, which its checkpoints count over every resume."""
    world, out = write_world(tmp_path), tmp_path / "b"
    out.mkdir()
    bundle = fit.Bundle(out, fit.load_world(world))
    bundle.record["command"] = "python -m models.fit first"
    bundle.start("dataset", "inputs-a", [], fresh=False)
    bundle.finish("dataset", "inputs-a", 100.0, [], {"paths": 1})
    bundle.record["command"] = "python -m models.fit second"
    bundle.start("dataset", "inputs-a", [], fresh=False)  # an interrupted run resumed
    bundle.finish("dataset", "inputs-a", 20.0, [], {"paths": 1})
    stage = json.loads((out / "fit.json").read_text())["stages"]["dataset"]
    assert stage["seconds"] == 120.0 and [r["command"] for r in stage["runs"]] == [
        "python -m models.fit first", "python -m models.fit second"]
    bundle.start("dataset", "inputs-b", [], fresh=False)  # another world or setting: a new count
    bundle.finish("dataset", "inputs-b", 7.0, [], {"paths": 1})
    assert json.loads((out / "fit.json").read_text())["stages"]["dataset"]["seconds"] == 7.0
    old_style = {"seconds": 8.0, "metrics": {"global": {"training_seconds": 1560.2},
                                             "local": {"training_seconds": 1525.0}}}
    assert fit.stage_runs(old_style) == [{"command": "", "seconds": 8.0, "finished": ""}]
    assert fit.stage_time({"dataset": {"seconds": 7.0}, "sac": old_style}) == 7.0 + 1560.2



def test_the_report_lists_every_fit_command_run_on_the_bundle(bundle: Path, tmp_path: Path) -> None:
    bundle = Path(shutil.copytree(bundle, tmp_path / "copy" / bundle.name))  # the shared bundle stays as it is
    before = len(json.loads((bundle / "fit.json").read_text())["commands"])
    assert fit.main([str(bundle / "world.toml"), "--out", str(bundle), "--stages", "report"]) == 0
    record = json.loads((bundle / "fit.json").read_text())
    assert len(record["commands"]) == before + 1 and record["commands"][-1]["command"].endswith("--stages report")
    report = (bundle / "report.md").read_text()
    assert report.count("- `python -m models.fit ") == before + 1  # every command, newest last
    assert "Stage time:" in report and "| sac |" in report and "| dataset |" in report
