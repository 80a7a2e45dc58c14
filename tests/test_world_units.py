"""A world file a user can write: units, quantities with their unit, pursuer presets, visibility regions, the spawn
rectangle's order and the defaults that no longer need guessing (sim.domains.world_units, pursuer_presets)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from sim.domains import WorldFileError, get_domain
from sim.domains.world_file import WorldFileWarning, load_world_file
from sim.world import build_world

from .tiny_world import write_world


def problems_of(path: Path) -> dict[str, tuple[int | None, str]]:
    with pytest.raises(WorldFileError) as err:
        load_world_file(path)
    return {key: (line, msg) for key, line, msg in err.value.problems}


def in_metres(text: str, cell: float) -> str:
    """The tiny world with every position and length written in metres (the same world, another unit)."""
    out = []
    for line in text.splitlines():
        key, _, value = line.partition("=")
        if key.strip() in ("extent", "polygons", "circles", "known", "unknown", "rect", "reach_radius"):
            line = key + "=" + re.sub(r"\d+(?:\.\d+)?", lambda m: f"{float(m.group(0)) * cell:g}", value)
        out.append(line)
    return "\n".join(out)


def test_a_world_written_in_metres_is_the_world_written_in_cells(tmp_path: Path) -> None:
    cells = load_world_file(write_world(tmp_path))
    path = write_world(tmp_path)
    text = path.read_text()
    metres = in_metres(text, 5.0).replace('cell_size_m = 5.0', 'cell_size_m = 5.0\nunits = "m"')
    assert metres != text and "2000" in metres  # the extent's 400 cells are 2 km
    path.write_text(metres)
    # the speeds are per step in the file's unit: 6 cells/step is 30 m/step, the guards' 8 are 40
    path.write_text(path.read_text().replace("speed = 6.0", "speed = 30.0").replace("speed = 8.0", "speed = 40.0"))
    world_m = load_world_file(path)
    for field in ("width", "height", "hideouts_known", "hideouts_unknown", "cameras", "spawn_box", "reach_radius",
                  "obstacles", "evader_speed"):
        assert getattr(world_m, field) == getattr(cells, field), field
    assert [p.max_speed for p in world_m.pursuers] == [p.max_speed for p in cells.pursuers]
    assert np.array_equal(build_world(world_m).blocked, build_world(cells).blocked)


@pytest.mark.parametrize(("speed", "step_s", "cells_per_step"), [
    ('"18.9 km/h"', 60, 15.0),     # Prisoner's evader: 18.9 km/h is 15 cells of 21 m a minute
    ('"5.25 m/s"', 60, 15.0),
    ('"15 cells/step"', 30, 15.0),  # a speed in cells per step needs no clock
    ('"315 m/step"', 30, 15.0),
    ('"18.9 km/h"', 30, 7.5),       # half a minute per step: half the cells per step
    ("15.0", 60, 15.0),             # a plain number: the file's unit (cells) per step
])
def test_a_speed_carries_its_unit(tmp_path: Path, speed: str, step_s: int, cells_per_step: float) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("cell_size_m = 5.0", f"cell_size_m = 21.0\nstep_s = {step_s}")
                    .replace("speed = 6.0", f"speed = {speed}"))
    assert load_world_file(path).evader_speed == pytest.approx(cells_per_step)


def test_lengths_and_durations_carry_their_units(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("reach_radius = 15", 'reach_radius = "0.1 km"')
                    .replace("horizon = 120", 'horizon = "2 h"').replace('spawn = "free"', 'spawn = "free"\n'
                                                                          'battery = "30 min"\nrecharge = "90 s"'))
    cfg = load_world_file(path)
    assert cfg.reach_radius == pytest.approx(20.0)  # 100 m of 5 m cells
    assert cfg.horizon == 120  # two hours of one-minute steps
    assert {(p.battery, p.recharge) for p in cfg.pursuers} == {(30, 2)}  # 90 s is 1.5 steps: rounded to 2


def test_a_quantity_in_the_wrong_unit_is_refused_by_key_and_line(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("speed = 6.0", 'speed = "15 km"').replace(
        "reach_radius = 15", 'reach_radius = "15 km/h"'))
    path.write_text(path.read_text().replace("cell_size_m = 5.0", 'cell_size_m = 5.0\nunits = "ft"'))
    problems = problems_of(path)
    assert set(problems) == {"evader.speed", "hideouts.reach_radius", "units"}
    lines = path.read_text().splitlines()
    assert lines[problems["evader.speed"][0] - 1] == 'speed = "15 km"'
    assert "unknown speed unit 'km'" in problems["evader.speed"][1]
    assert "unknown length unit 'km/h'" in problems["hideouts.reach_radius"][1]


PRESET_GUARD = '''
[[pursuers]]
kind = "{kind}"
{extra}
'''


def with_pursuer(tmp_path: Path, kind: str, extra: str = "", cell: float = 21.0) -> Path:
    path = write_world(tmp_path)
    text = path.read_text().replace("cell_size_m = 5.0", f"cell_size_m = {cell}")
    text = text[:text.index("[[pursuers]]")] + PRESET_GUARD.format(kind=kind, extra=extra)
    path.write_text(text)
    return path


def test_a_preset_is_the_paper_unit_it_names(tmp_path: Path) -> None:
    prisoner = {p.name: p for p in get_domain("prisoner_escape").pursuers}
    for kind in ("helicopter", "search_party"):
        p, = load_world_file(with_pursuer(tmp_path, kind)).pursuers
        ref = prisoner[kind]
        assert p.name == kind
        assert p.max_speed == pytest.approx(ref.max_speed, abs=0.05)  # 160 km/h = 126.98 cells/step of 21 m
        assert (p.beta, p.evader_beta) == (ref.beta, ref.evader_beta)
    narco = {p.name: p for p in get_domain("narco_interdiction").pursuers}
    plane, = load_world_file(with_pursuer(tmp_path, "plane")).pursuers
    assert plane.max_speed == pytest.approx(narco["plane"].max_speed)
    assert (plane.battery, plane.recharge, plane.detects_while_recharging) == (200, 40, True)
    boat, = load_world_file(with_pursuer(tmp_path, "boat")).pursuers
    assert (boat.max_speed, boat.beta, boat.evader_beta) == pytest.approx((40.0, 1.5, 3.5))


def test_a_preset_scales_with_the_cell_and_the_step_and_any_key_overrides_it(tmp_path: Path) -> None:
    drone, = load_world_file(with_pursuer(tmp_path, "drone", cell=10.0)).pursuers
    assert drone.max_speed == pytest.approx(100.0)  # 60 km/h is 1 km a minute: 100 cells of 10 m
    assert (drone.battery, drone.recharge, drone.avoids_land) == (30, 15, False)
    path = with_pursuer(tmp_path, "drone", 'name = "quad"\ncount = 2\nspeed = "36 km/h"\nbeta = 0.6', cell=10.0)
    path.write_text(path.read_text().replace("cell_size_m = 10.0", "cell_size_m = 10.0\nstep_s = 30"))
    quads = load_world_file(path).pursuers
    assert [q.name for q in quads] == ["quad_1", "quad_2"]
    assert quads[0].max_speed == pytest.approx(30.0) and quads[0].beta == 0.6
    assert quads[0].battery == 60  # the preset's 30 minutes, at 30 s a step


def test_an_unknown_kind_is_refused_naming_the_kinds(tmp_path: Path) -> None:
    problems = problems_of(with_pursuer(tmp_path, "submarine"))
    line, msg = problems["pursuers[0].kind"]
    assert set(problems) == {"pursuers[0].kind"}  # not also the name, speed and beta a preset would have filled
    assert "boat, drone, helicopter, plane, search_party" in msg
    assert with_pursuer(tmp_path, "submarine").read_text().splitlines()[line - 1] == 'kind = "submarine"'


def test_evader_beta_defaults_to_the_papers_value_for_the_units_class(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("evader_beta = 3.5\n", "") + '\n[[pursuers]]\nname = "heli"\n'
                    'speed = 50.0\nbeta = 0.75\ncrosses_obstacles = true\n')
    guard, _, heli = load_world_file(path).pursuers
    assert (guard.evader_beta, heli.evader_beta) == (3.5, 0.7)


def test_the_start_camera_is_off_unless_asked_for(tmp_path: Path) -> None:
    assert not load_world_file(write_world(tmp_path)).start_camera
    assert get_domain("prisoner_escape").start_camera  # its world file asks: the reference has one
    assert not get_domain("narco_interdiction").start_camera


def test_the_reach_radius_defaults_to_a_distance_not_a_cell_count(tmp_path: Path) -> None:
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("reach_radius = 15\n", ""))
    assert load_world_file(path).reach_radius == pytest.approx(1281.0 / 5.0)
    assert get_domain("prisoner_escape").reach_radius == 61.0


def test_the_spawn_rect_is_x0_y0_x1_y1_and_the_old_box_warns_with_the_rect_to_write(tmp_path: Path) -> None:
    rect = load_world_file(write_world(tmp_path, spawn="rect = [10, 20, 60, 40]"))
    assert rect.spawn_box == (10, 60, 20, 40)  # the engine's own order: x0, x1, y0, y1
    path = write_world(tmp_path, spawn="box = [10, 60, 20, 40]")
    with pytest.warns(WorldFileWarning, match=r"write rect = \[10, 20, 60, 40\]") as caught:
        old = load_world_file(path)
    assert old.spawn_box == rect.spawn_box
    line = int(str(caught[0].message).split(":")[1])
    assert path.read_text().splitlines()[line - 1] == "box = [10, 60, 20, 40]"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_world_file(write_world(tmp_path, spawn="rect = [10, 20, 60, 40]"))  # no warning for the new order


def test_a_rect_in_the_wrong_order_or_a_box_beside_a_rect_is_refused(tmp_path: Path) -> None:
    problems = problems_of(write_world(tmp_path, spawn="rect = [60, 10, 10, 60]"))
    assert "x0 <= x1" in problems["spawn"][1]
    problems = problems_of(write_world(tmp_path, spawn="rect = [10, 10, 60, 60]\nbox = [10, 60, 10, 60]"))
    assert "give 'rect' only" in problems["spawn.box"][1]


REGIONS = '''
[visibility]
kind = "uniform"
value = 0.9
regions = [
    {{ rect = [0, 0, 99, 49], value = 0.2 }},
    {{ polygon = [[200, 100], [300, 100], [250, 200]], value = 0.5 }},
    {{ center = [350, 250], radius = 20, value = 0.3 }},
    {{ rect = [90, 40, 120, 60], value = 0.7 }},
]
'''


def test_visibility_regions_paint_rectangles_polygons_and_discs_in_order(tmp_path: Path) -> None:
    path = write_world(tmp_path, visibility="")
    path.write_text(path.read_text().replace("[visibility]\n", REGIONS.format()))
    vis = build_world(load_world_file(path)).visibility
    assert vis[0, 0] == np.float32(0.2) and vis[89, 49] == np.float32(0.2) and vis[100, 0] == np.float32(0.9)
    assert vis[99, 50] == np.float32(0.7) and vis[95, 45] == np.float32(0.7)  # the later rect wins where they overlap
    assert vis[250, 130] == np.float32(0.5) and vis[210, 190] == np.float32(0.9)  # inside and outside the triangle
    assert vis[350, 250] == np.float32(0.3) and vis[350, 269] == np.float32(0.3) and vis[350, 272] == np.float32(0.9)
    painted = {float(v): int(n) for v, n in zip(*np.unique(vis, return_counts=True), strict=True)}
    assert painted[np.float32(0.2).item()] == 100 * 50 - 10 * 10  # the rect's cells, less what the later one took


@pytest.mark.parametrize(("region", "key", "says"), [
    ("{ rect = [500, 0, 600, 10], value = 0.2 }", "visibility.regions[0].rect", "outside the extent"),
    ("{ rect = [0, 0, 5, 5], radius = 3, value = 0.2 }", "visibility.regions[0]", "exactly one shape"),
    ("{ center = [5, 5], value = 0.2 }", "visibility.regions[0]", "needs both 'center' and 'radius'"),
    ("{ rect = [0, 0, 5, 5], value = 1.5 }", "visibility.regions[0].value", "less than or equal to 1"),
])
def test_a_region_needs_one_shape_inside_the_extent(tmp_path: Path, region: str, key: str, says: str) -> None:
    path = write_world(tmp_path, visibility="")
    regions = f'[visibility]\nkind = "uniform"\nregions = [{region}]\n'
    path.write_text(path.read_text().replace("[visibility]\n", regions))
    problems = problems_of(path)
    assert says in problems[key][1]
    assert path.read_text().splitlines()[problems[key][0] - 1].startswith("regions = ")


def test_sim_check_says_what_the_valley_means_in_its_authors_units(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli import main
    assert main(["check", "worlds/valley.toml", "--picture", str(tmp_path / "valley.png")]) == 0
    said = capsys.readouterr().out
    assert "600 x 400 cells of 10 m (6 x 4 km)" in said
    assert "drone: 100 cells/step (60 km/h), beta 0.5, evader_beta 0.1, crosses obstacles, 30 steps on / 15 off" \
        in said
    assert "search_party_2: 6.667 cells/step (4 km/h)" in said and "none at the evader's start" in said
    assert (tmp_path / "valley.png").stat().st_size > 1000


def test_sim_check_names_each_problem_in_metres_when_the_file_is_in_metres(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli import main
    text = Path("worlds/valley.toml").read_text()
    # close the ford and the bridge: no hut on the north bank is reachable any more
    text = text.replace("[[0, 2050], [2650, 2135], [2650, 2265], [0, 2180]],",
                        "[[0, 2050], [5999, 2140], [5999, 2470], [0, 2380]],")
    (tmp_path / "valley.toml").write_text(text)
    assert main(["check", str(tmp_path / "valley.toml")]) == 1
    said = capsys.readouterr().err
    line = text.splitlines().index("known = [[2400, 3500], [4400, 3600]]") + 1
    assert f"valley.toml:{line}: hideouts.known[0]: (2400 m, 3500 m) cannot be reached" in said
    assert "20 cells (200 m)" in said


def test_a_hideout_that_hugs_an_obstacle_is_told_apart_from_one_behind_a_narrow_gap(tmp_path: Path) -> None:
    from sim.world.checks import world_problems

    hugging = load_world_file(write_world(tmp_path, known="[[175, 100]]"))  # 5 cells east of the wall
    (key, msg), = world_problems(hugging)
    assert key == "hideouts.known[0]" and msg.startswith("(175, 100) is 5 cells (25 m) from an obstacle")
    assert "the planners' paths keep 20 cells (100 m) from every obstacle, their ends included" in msg
    path = write_world(tmp_path)
    path.write_text(path.read_text().replace("[170, 200], [150, 200]", "[170, 285], [150, 285]"))  # a 15-cell gap
    problems = dict(world_problems(load_world_file(path)))
    assert "passes a gap narrower than twice the planners' clearance of 20 cells (100 m)" in \
        problems["hideouts.known[0]"]


def test_the_evader_starts_only_where_the_planners_can_start_and_the_dataset_plans_from_every_start(
        tmp_path: Path) -> None:
    """A spawn rect that runs up to the wall (x 150): its cells within the planners' 20-cell clearance are no
    start, so RRT* plans from every episode's start (it refused one 15 cells from a pond in the first valley)."""
    from models import dataset

    path = write_world(tmp_path, spawn="rect = [100, 10, 145, 60]")
    cfg = load_world_file(path)
    world = build_world(cfg)
    assert world.land_distance is not None and len(world.spawn_cells) > 0
    assert world.land_distance[world.spawn_cells[:, 0], world.spawn_cells[:, 1]].min() > 20
    assert world.spawn_cells[:, 0].max() == 129  # x 130-145 are within 20 cells of the wall
    built = dataset.build(str(path), 16, 4, tmp_path / "data", workers=1, shard=10)
    with np.load(built) as data:
        starts = data["start"]
    assert world.land_distance[starts[:, 0], starts[:, 1]].min() > 20


def test_a_raster_bomb_is_refused_from_its_header_before_it_is_decoded(tmp_path: Path) -> None:
    """A 40,000 x 40,000 PNG of a few kilobytes would decode to 1.6 GB (6.4 GB as floats): refused by its size."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    side = 40_000
    rows = zlib.compress((b"\x00" * (side + 1)) * 64, 9)  # the first rows only: the header alone must decide
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)) + \
        chunk(b"IDAT", rows) + chunk(b"IEND", b"")
    (tmp_path / "vis.png").write_bytes(png)
    assert len(png) < 100_000
    path = write_world(tmp_path, visibility='kind = "raster"\nfile = "vis.png"')
    from sim.world.checks import checked_world

    with pytest.raises(WorldFileError) as err:
        checked_world(path)
    (key, line, msg), = err.value.problems
    assert key == "visibility.file" and "40000 x 40000 pixels" in msg
    assert path.read_text().splitlines()[line - 1] == 'file = "vis.png"'


def test_a_world_nested_fifty_thousand_deep_is_refused_not_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "world.toml"
    path.write_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n")
    problems = problems_of(path)
    assert "nest 50000 deep; at most 16" in problems["(syntax)"][1]
    for name in ("prisoner_escape", "narco_interdiction", "harbour", "valley"):  # every shipped file still reads
        assert get_domain(name).name == name


@pytest.mark.parametrize(("name", "content", "says"), [
    # a .npy header that claims 100,000 x 100,000 float64 (75 GB) with no data behind it
    ("vis.npy", None, "100000 x 100000 pixels"),
    # a TIFF named .png: OpenCV would decode it whatever its size
    ("vis.png", b"II*\x00" + b"\x00" * 64, "cannot read vis.png as a PNG image"),
])
def test_a_raster_that_lies_about_itself_is_refused_before_it_is_read(tmp_path: Path, name: str,
                                                                     content: bytes | None, says: str) -> None:
    if content is None:
        with (tmp_path / name).open("wb") as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False,
                                                     "shape": (100_000, 100_000)})
    else:
        (tmp_path / name).write_bytes(content)
    path = write_world(tmp_path, visibility=f'kind = "raster"\nfile = "{name}"')
    from sim.world.checks import checked_world

    with pytest.raises(WorldFileError) as err:
        checked_world(path)
    (key, _, msg), = err.value.problems
    assert key == "visibility.file" and says in msg


@pytest.mark.parametrize(("change", "key"), [
    (lambda t: t.replace("speed = 6.0", "speed = 1e308"), "evader.speed"),
    (lambda t: t.replace("reach_radius = 15", "reach_radius = 1e308"), "hideouts.reach_radius"),
    (lambda t: t + "\n[detection]\ngain = 1e308\n", "detection.gain"),
])
def test_an_absurd_but_finite_value_is_refused_by_key(tmp_path: Path, change, key: str) -> None:
    path = write_world(tmp_path)
    path.write_text(change(path.read_text()))
    assert key in problems_of(path)
