"""World files (sim.domains.world_file) and the checks on built worlds (sim.world.checks)."""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim.domains import DOMAINS, WorldFileError, get_domain, load_world
from sim.domains.world_file import load_world_file
from sim.engine import BatchedEngine
from sim.world import build_world, get_world
from sim.world.checks import world_problems

from .tiny_world import write_world

# Fingerprints of 16 episodes per shipped world: every step's evader and pursuer positions, detections, score, done
# flags and observation, the terrain bytes and the camera layout. A world file that changes any episode changes its
# fingerprint. Prisoner's and narco_interdiction_sensors' were taken from the Python configs these files replaced
# (commit aac6695): the first Narco build plays on, bit for bit, as that variant. The default Narco's (and its
# variants') were taken when it took the reference's rules (narco_interdiction.md §0).
FINGERPRINTS = {
    "prisoner_escape": "4b2054ca7434bb94f838842473cc9ee5f03889b2fa2e270fb06161b7cddca1a6",
    "narco_interdiction_sensors": "3325f08711e35cc6bef94371b2ae6e59032d53f90351d053267379e2c37cf521",
    "narco_interdiction": "553763eea9e802ee389fb86d6c6c06fb5954ad7775da9e4e990d719bcb32157d",
    "prisoner_escape_new_cameras": "93af7ca9b6853ef9aff493d787acd1f5b9486dd5f44fc4d3bf36f86de3947125",
    "narco_interdiction_new_sensors": "86a9ad1117faec2e64d7ac4b34544487edd93337da4c5c0abd988e76faafa104",
    "narco_interdiction_rendezvous": "553763eea9e802ee389fb86d6c6c06fb5954ad7775da9e4e990d719bcb32157d",
}


def episodes_fingerprint(cfg, n: int = 16) -> str:
    seeds = np.arange(5_000_000, 5_000_000 + n)
    engine = BatchedEngine(cfg, n)
    engine.reset(seeds=seeds)
    digest = hashlib.sha256()
    for t in range(cfg.horizon):
        heading = -math.pi / 2 - (seeds % 7) * 0.2 + 0.5 * np.sin(t / 9.0 + seeds)
        engine.step_live(np.stack([np.full(n, cfg.evader_speed), heading], axis=1))
        s = engine.state
        for a in (s.evader_pos, s.pursuer_pos, s.detections, s.score, s.done, engine.obs):
            digest.update(np.ascontiguousarray(a).tobytes())
    world = get_world(cfg)
    digest.update(world.checksum().encode())
    digest.update(repr([(c.x, c.y, c.known) for c in world.cameras]).encode())
    return digest.hexdigest()


@pytest.mark.parametrize("name", sorted(FINGERPRINTS))
def test_shipped_world_files_play_the_same_episodes_as_the_configs_they_replaced(name: str) -> None:
    assert episodes_fingerprint(DOMAINS[name]) == FINGERPRINTS[name]


def problems_of(path: Path) -> list[tuple[str, int | None, str]]:
    with pytest.raises(WorldFileError) as err:
        load_world_file(path)
    return err.value.problems


def test_a_small_world_of_polygons_and_discs_plays(tmp_path: Path) -> None:
    cfg = load_world_file(write_world(tmp_path))
    world = build_world(cfg)
    assert world.land is not None and world.land[160, 100] == 1 and world.land[300, 220] == 1
    assert world.land[160, 250] == 0 and world.land[100, 100] == 0  # the wall leaves a gap at the north end
    assert [p.name for p in cfg.pursuers] == ["guard_1", "guard_2"] and cfg.land_rays == 8
    assert world_problems(cfg, world) == []
    engine = BatchedEngine(cfg, 32)
    engine.reset(seeds=np.arange(32))
    assert ((engine.state.evader_pos >= 10) & (engine.state.evader_pos <= 60)).all()
    for t in range(cfg.horizon):  # head east into the wall: the engine must never let the evader inside it
        engine.step_live(np.stack([np.full(32, 6.0), np.full(32, 0.3 * math.sin(t / 7))], axis=1))
        x, y = engine.state.evader_pos.T.astype(int)
        assert not world.land[x, y].any()


def test_a_polygon_spawn_region_starts_on_its_free_cells(tmp_path: Path) -> None:
    cfg = load_world_file(write_world(tmp_path, spawn="polygon = [[120, 100], [200, 100], [200, 140], [120, 140]]"))
    world = build_world(cfg)
    engine = BatchedEngine(cfg, 200)
    engine.reset(seeds=np.arange(200))
    x, y = engine.state.evader_pos.T
    assert (x >= 120).all() and (x <= 200).all() and (y >= 100).all() and (y <= 140).all()
    assert not world.land[x.astype(int), y.astype(int)].any()  # the wall crosses the polygon: never on it
    assert (x < 150).any() and (x > 170).any()  # both sides of the wall are drawn


def test_a_raster_visibility_is_resampled_north_up(tmp_path: Path) -> None:
    img = np.full((30, 40), 200, dtype=np.uint8)  # 40 x 30 px for a 400 x 300 extent
    img[:15, :20] = 0  # the image's top-left quarter: the map's north-west
    cv2.imwrite(str(tmp_path / "cv.png"), img)
    cfg = load_world_file(write_world(tmp_path, visibility='kind = "raster"\nfile = "cv.png"'))
    v = build_world(cfg).visibility
    assert v.shape == (400, 300)
    assert v[50, 250] == pytest.approx(0.0) and v[50, 50] == pytest.approx(200 / 255, abs=1e-6)
    assert v[350, 250] == pytest.approx(200 / 255, abs=1e-6)


def test_unknown_keys_are_refused_naming_the_key_and_its_line(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    text = path.read_text().replace("speed = 6.0", "speed = 6.0\nturbo = true")
    path.write_text(text)
    (key, line, msg), = problems_of(path)
    assert key == "evader.turbo" and "Extra inputs" in msg
    assert text.splitlines()[line - 1] == "turbo = true"


def test_every_bad_value_is_named_at_once(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("speed = 8.0", "speed = -8.0").replace("horizon = 120", "horizon = 0"))
    found = {key: line for key, line, _ in problems_of(path)}
    assert set(found) == {"pursuers[0].speed", "horizon"}
    lines = path.read_text().splitlines()
    assert lines[found["pursuers[0].speed"] - 1] == "speed = -8.0" and lines[found["horizon"] - 1] == "horizon = 0"


def test_non_finite_numbers_are_refused(tmp_path: Path) -> None:
    path = write_world(tmp_path, known="[[350, nan]]")
    (key, _, msg), = problems_of(path)
    assert key == "hideouts.known[0][1]" and "finite" in msg


def test_syntax_errors_give_the_line(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("horizon = 120", "horizon = = 120"))
    (key, line, _), = problems_of(path)
    assert key == "(syntax)" and line == 5


@pytest.mark.parametrize("size, values, message", [
    ((41, 20), None, "aspect ratios must match"),
    ((40, 30), 1.5, "values must lie in [0, 1]"),
])
def test_bad_rasters_are_refused(tmp_path: Path, size: tuple[int, int], values: float | None, message: str) -> None:
    np.save(tmp_path / "cv.npy", np.full((size[1], size[0]), 0.5 if values is None else values))
    cfg = load_world_file(write_world(tmp_path, visibility='kind = "raster"\nfile = "cv.npy"'))
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")) as err:
        build_world(cfg)
    assert err.value.field == "visibility.file"


def test_raster_paths_must_stay_beside_the_world_file(tmp_path: Path) -> None:
    (key, _, msg), = problems_of(write_world(tmp_path, visibility='kind = "raster"\nfile = "../etc/cv.png"'))
    assert key == "visibility.file" and "without '..'" in msg


def test_points_outside_the_extent_are_refused(tmp_path: Path) -> None:
    (key, line, msg), = problems_of(write_world(tmp_path, known="[[350, 40], [450, 10]]"))
    assert key == "hideouts.known[1]" and "outside the extent" in msg and line is not None


def test_a_hideout_inside_an_obstacle_is_found_before_training(tmp_path: Path) -> None:
    cfg = load_world_file(write_world(tmp_path, known="[[160, 100]]"))
    assert world_problems(cfg) == [("hideouts.known[0]", "(160, 100) is inside an obstacle")]


def test_a_blocked_spawn_region_is_found(tmp_path: Path) -> None:
    cfg = load_world_file(write_world(tmp_path, spawn="rect = [152, 10, 168, 60]"))
    (key, msg), = world_problems(cfg)
    assert key == "spawn.rect" and "no free cell" in msg


def test_a_hideout_no_route_reaches_is_found(tmp_path: Path) -> None:
    # close the wall's gap: the west half (the spawn) no longer reaches the east half (every hideout)
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("[170, 200], [150, 200]", "[170, 300], [150, 300]"))
    problems = world_problems(load_world_file(path))
    assert [key for key, _ in problems] == ["hideouts.known[0]", "hideouts.unknown[0]", "hideouts.unknown[1]"]
    assert all("cannot be reached" in msg for _, msg in problems)


def test_a_world_extends_another_and_changes_only_what_it_says(tmp_path: Path) -> None:
    write_world(tmp_path)
    child = tmp_path / "night.toml"
    child.write_text('extends = "world.toml"\nname = "tiny_yard_night"\n[visibility]\nvalue = 0.2\n')
    base, night = load_world_file(tmp_path / "world.toml"), load_world_file(child)
    assert night.terrain.value == pytest.approx(0.2) and night.terrain.kind == "uniform"
    assert night.with_options(name=base.name, terrain=base.terrain) == base


def test_a_bundle_folder_resolves_by_path_and_then_by_name(tmp_path: Path) -> None:
    write_world(tmp_path)
    cfg = load_world(tmp_path)
    assert cfg.bundle_dir == str(tmp_path.resolve())
    assert get_domain("tiny_yard") is cfg and get_domain(str(tmp_path)).name == "tiny_yard"
    DOMAINS.pop("tiny_yard")


def test_the_harbour_world_is_playable_and_a_gymnasium_env() -> None:
    cfg = get_domain("harbour")
    assert world_problems(cfg) == []
    assert len(cfg.hideouts_known) + len(cfg.hideouts_unknown) >= 6 and len(cfg.pursuers) == 3
    assert cfg.obstacles.polygons and get_world(cfg).land is not None
    env = sim.make("worlds/harbour.toml", view="local", reward="rl", action_mode="vector")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning of Gymnasium's checker fails the test
        check_env(env, skip_render_check=True)
    _, info = env.reset(seed=3)
    x, y = info["evader_position"]
    assert 40 <= x <= 260 and 40 <= y <= 220  # the spawn box in the open sea


def test_a_world_file_takes_no_string_for_a_number_or_a_bool(tmp_path: Path) -> None:
    """As the API refuses them: "120" is no number and "yes" no bool, each named with its line."""
    path = write_world(tmp_path)
    text = path.read_text().replace("horizon = 120", 'horizon = "120"').replace(
        "[cameras]\n", '[cameras]\nat_start = "yes"\n')
    path.write_text(text)
    problems = {key: (line, msg) for key, line, msg in problems_of(path)}
    assert set(problems) == {"horizon", "cameras.at_start"}
    lines = text.splitlines()
    assert lines[problems["horizon"][0] - 1] == 'horizon = "120"'
    assert lines[problems["cameras.at_start"][0] - 1] == 'at_start = "yes"'
    # while integers still read as floats and arrays as points
    (tmp_path / "ok").mkdir()
    assert load_world_file(write_world(tmp_path / "ok")).horizon == 120
