"""World files: a world of the user's own, described in TOML, checked by pydantic, compiled to a ``DomainConfig``.

The frame, the one convention of the whole project: positions are in cells (``cell_size_m`` metres each); x grows
east and is the first array axis, y grows north and is the second; the origin is the south-west (bottom-left)
corner. Raster files are images drawn north up: their first row is the north edge, their first column the west
edge. ``docs/worlds.md`` is the reference of every key; ``worlds/`` holds the shipped worlds.

Loading reports every problem at once, each naming its key and, where it can be found, the line
(``WorldFileError``). Problems that need the built layers (a hideout inside an obstacle, a blocked spawn region, a
hideout no path reaches) are found by ``sim.world.checks`` before anything is trained.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import tomllib
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator, model_validator

from shapes import self_crossing

from . import world_units
from .config import (
    Camera,
    CircleObstacle,
    DomainConfig,
    HeuristicConfig,
    ObstacleLayer,
    PursuerType,
    RewardConfig,
    SeededCameras,
    TerrainConfig,
    VisibilityRegion,
)
from .pursuer_presets import apply_presets, default_evader_beta
from .world_geojson import read_geojson

NAME_PATTERN = r"^[a-z][a-z0-9_]{1,62}$"
MAX_EXTENT = 20_000  # cells per side: 20,000² float32 visibility is 1.6 GB, the most a 24 GB machine should hold
REACH_RADIUS_M = 1281.0  # Prisoner's 61 cells of 21 m: the default carries the paper's distance, not its cell count
MAX_BYTES = 4 << 20  # a world file is text; anything bigger is a mistake or an attack

# Bounds that keep a hostile file cheap: self_crossing is quadratic in a polygon's vertices, rasterising is linear
# in a shape's extent, and every region or polygon is drawn once (simplify a GIS's shapes to about a cell per vertex)
MAX_POLYGON_VERTICES = 500
MAX_SHAPES = 1000
MAX_SEEDED_CAMERAS = 1000
Finite = Annotated[float, Field(allow_inf_nan=False)]
Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Point = tuple[Finite, Finite]


class WorldFileError(ValueError):
    """Every problem of a world file: ``problems`` holds (key, line or None, message)."""

    def __init__(self, path: str | Path, problems: list[tuple[str, int | None, str]]) -> None:
        self.path = str(path)
        self.problems = problems
        lines = [f"{self.path}:{line}: {key}: {msg}" if line else f"{self.path}: {key}: {msg}"
                 for key, line, msg in problems]
        super().__init__("invalid world file\n  " + "\n  ".join(lines))


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Extent(_Strict):
    width: int = Field(ge=16, le=MAX_EXTENT, description="cells along x (east)")
    height: int = Field(ge=16, le=MAX_EXTENT, description="cells along y (north)")


def _refuse_crossing(polygon: list[tuple[float, float]], where: str) -> None:
    crossing = self_crossing(polygon)
    if crossing is not None:
        raise ValueError(where + crossing.describe())


Rect = tuple[int, int, int, int]


def _check_rect(rect: Rect) -> Rect:
    if rect[0] > rect[2] or rect[1] > rect[3]:
        raise ValueError(f"rect is [x0, y0, x1, y1] (the south-west corner, then the north-east one) with "
                         f"x0 <= x1 and y0 <= y1; got {list(rect)}")
    return rect


class Region(_Strict):
    """A part of the map with its own visibility: a rectangle, a polygon or a disc, painted over the base layer."""

    value: Unit = Field(description="c_v inside the region")
    rect: Rect | None = Field(None, description="[x0, y0, x1, y1], inclusive cells")
    polygon: Annotated[list[Point], Field(min_length=3, max_length=MAX_POLYGON_VERTICES)] | None = None
    center: Point | None = None
    radius: Positive | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> Region:
        shapes = [self.rect is not None, self.polygon is not None, self.center is not None or self.radius is not None]
        if sum(shapes) != 1:
            raise ValueError("give exactly one shape: 'rect', 'polygon', or 'center' with 'radius'")
        if (self.center is None) != (self.radius is None):
            raise ValueError("a disc needs both 'center' and 'radius'")
        if self.rect is not None:
            _check_rect(self.rect)
        if self.polygon is not None:
            _refuse_crossing(self.polygon, "")
        return self


class Visibility(_Strict):
    """The visibility layer c_v in [0, 1]: how easily something on a cell is seen."""

    kind: Literal["raster", "uniform", "value_noise", "sea", "fallback"]
    file: str | None = Field(None, description="raster: a PNG or .npy image, relative to the world file")
    value: Unit = Field(1.0, description="uniform: the value everywhere; fallback: the centre square's")
    seed: int = Field(0, ge=0, description="value_noise, sea: the synthesis seed")
    recipe: dict[str, Any] = Field(default_factory=dict, description="value_noise, sea: recipe constants")
    regions: list[Region] = Field(default_factory=list, max_length=MAX_SHAPES,
                                  description="rectangles, polygons and discs painted in order over the base layer")

    @model_validator(mode="after")
    def _file_for_raster(self) -> Visibility:
        if (self.kind == "raster") != (self.file is not None):
            raise ValueError("'file' is required with kind = 'raster' and only then")
        return self


class Disc(_Strict):
    center: Point
    radius: Positive


class Obstacles(_Strict):
    """Impassable cells: discs, polygons and a raster mask (non-zero = obstacle), all drawn into one mask."""

    circles: list[Disc] = Field(default_factory=list, max_length=MAX_SHAPES)
    polygons: list[Annotated[list[Point], Field(min_length=3, max_length=MAX_POLYGON_VERTICES)]] = Field(
        default_factory=list, max_length=MAX_SHAPES)
    mask: str | None = None
    # The reference's mountain: movers slide around its radii, its plus-shaped mask is blocked, its centre is in the
    # observation. For Prisoner Escape; new worlds want ``circles``.
    deflecting_circles: list[CircleObstacle] = Field(default_factory=list)

    @field_validator("polygons")
    @classmethod
    def _simple(cls, polygons: list[list[tuple[float, float]]]) -> list[list[tuple[float, float]]]:
        if sum(len(p) for p in polygons) > 20 * MAX_POLYGON_VERTICES:
            raise ValueError(f"more than {20 * MAX_POLYGON_VERTICES} vertices in all: simplify the shapes")
        for k, polygon in enumerate(polygons):
            _refuse_crossing(polygon, f"polygon {k}: ")
        return polygons


class Cameras(_Strict):
    known: list[Point] = Field(default_factory=list, max_length=MAX_SHAPES,
                               description="cameras whose positions the evader observes")
    unknown: list[Point] = Field(default_factory=list, max_length=MAX_SHAPES)
    seeded: SeededCameras | None = Field(None, description="a seeded layout added to the fixed ones, all unknown")
    beta: Positive = Field(0.5, description="the cameras' detection coefficient")
    # Off unless asked for: Prisoner's reference places one there (its world file says so), the Narco reference does
    # not, and a camera that always sees the evader's first step is a rule of one game, not of a map.
    at_start: bool = Field(False, description="a camera at the evader's start position")

    @model_validator(mode="after")
    def _seeded_in_range(self) -> Cameras:
        seeded = self.seeded
        if seeded is not None:
            if not 1 <= seeded.count <= MAX_SEEDED_CAMERAS or not 0 <= seeded.near_coast <= seeded.count:
                raise ValueError(f"seeded: count from 1 to {MAX_SEEDED_CAMERAS}, near_coast from 0 to count")
            if seeded.seed < 0 or min(seeded.min_spacing, seeded.clearance, seeded.coast_distance) < 0:
                raise ValueError("seeded: seed, min_spacing, clearance and coast_distance must not be negative")
        return self


class Hideouts(_Strict):
    known: list[Point] = Field(min_length=0)
    unknown: list[Point] = Field(default_factory=list)
    known_drawn: int = Field(1, ge=0, description="known candidates drawn per episode")
    unknown_drawn: int = Field(2, ge=0, description="unknown candidates drawn per episode")
    reach_radius: Positive | None = Field(None, description="cells from a hideout that count as reaching it "
                                          f"(default {REACH_RADIUS_M:g} m, Prisoner's 61 cells of 21 m)")

    @model_validator(mode="after")
    def _enough(self) -> Hideouts:
        if self.known_drawn > len(self.known):
            raise ValueError(f"known_drawn = {self.known_drawn} but only {len(self.known)} known candidates")
        if self.unknown_drawn > len(self.unknown):
            raise ValueError(f"unknown_drawn = {self.unknown_drawn} but only {len(self.unknown)} unknown candidates")
        if self.known_drawn + self.unknown_drawn < 1:
            raise ValueError("at least one hideout must be drawn per episode")
        return self


class Spawn(_Strict):
    """Where the evader starts: a rectangle [x0, y0, x1, y1] (inclusive cells) or a polygon; free cells only."""

    rect: Rect | None = Field(None, description="[x0, y0, x1, y1]: the south-west corner cell, then the north-east")
    polygon: Annotated[list[Point], Field(min_length=3, max_length=MAX_POLYGON_VERTICES)] | None = None

    @field_validator("polygon")
    @classmethod
    def _simple(cls, polygon: list[tuple[float, float]] | None) -> list[tuple[float, float]] | None:
        if polygon is not None:
            _refuse_crossing(polygon, "")
        return polygon

    @model_validator(mode="after")
    def _one(self) -> Spawn:
        if (self.rect is None) == (self.polygon is None):
            raise ValueError("give exactly one of 'rect' or 'polygon'")
        if self.rect is not None:
            _check_rect(self.rect)
        return self


class Evader(_Strict):
    speed: Positive = Field(description="cells per step at full throttle")
    avoids_obstacles: bool = True


class Pursuers(_Strict):
    """One type of pursuer; ``count`` units of it (named name_1, name_2, ... when more than one). A ``kind``
    (``sim.domains.pursuer_presets``) fills every key left out; without one, name, speed and beta are required."""

    name: str = Field(pattern=r"^[a-z][a-z0-9_]{0,31}$")
    count: int = Field(1, ge=1, le=16)
    speed: Positive
    beta: Positive = Field(description="detection coefficient: how far this unit sees")
    evader_beta: Positive | None = Field(None, description="how far the evader sees this unit (local view); "
                                         "default 0.7 for an aircraft (crosses_obstacles), 3.5 otherwise")
    evader_speed: Positive | None = Field(None, description="speed in the evader's sighting formula (default: speed)")
    crosses_obstacles: bool = Field(False, description="true for aircraft: obstacles do not stop it")
    destinations: Literal["free", "anywhere"] = "free"
    spawn: Literal["free", "anywhere"] = "anywhere"
    battery: int | None = Field(None, ge=1, description="steps in operation before a recharge; none = always on")
    recharge: int = Field(0, ge=0)
    detects_while_recharging: bool = Field(False, description="a recharging unit stands still but keeps looking")
    can_capture: bool = False


class Detection(_Strict):
    gain: Positive = 12.0
    offset: Finite = 3.0
    falloff: bool = Field(False, description="certain within a third of the radius, then a probability falling "
                          "linearly to 0 at the radius (drawn from the episode's stream)")
    cv_at_detector: bool = True
    local_eta: Finite = 0.5
    capture_radius: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.0


class Rules(_Strict):
    hideout_latch: bool = True
    pursuer_latency: bool = True
    circle_deflection: bool = True
    rendezvous: list[Point] = Field(default_factory=list)
    rendezvous_radius: Positive = 120.0


class Observation(_Strict):
    scale: tuple[Positive, Positive] | None = Field(None, description="divisor of positions in the observation "
                                                    "(default: the extent)")
    obstacle_rays: int | None = Field(None, ge=0, le=64, description="rays sensing obstacles (default: 8 with "
                                      "obstacles, 0 without)")
    ray_cap: Positive = 1000.0
    waypoints: int = Field(10, ge=2, le=64)


class WorldFile(_Strict):
    name: str = Field(pattern=NAME_PATTERN)
    description: str = Field("", max_length=2000)
    extends: str | None = Field(None, description="another world (a shipped name or a file) this one changes")
    cell_size_m: Annotated[float, Field(ge=0.01, le=100_000, allow_inf_nan=False)] = 21.0
    units: Literal["cells", "m"] = Field("cells", description="the unit of plain positions and lengths")
    step_s: Annotated[float, Field(ge=0.001, le=86_400, allow_inf_nan=False)] = Field(
        world_units.DEFAULT_STEP_S, description="seconds of game time per step")
    extent: Extent
    horizon: int = Field(ge=10, le=100_000, description="steps before an episode times out")
    visibility: Visibility
    obstacles: Obstacles = Field(default_factory=Obstacles)
    cameras: Cameras = Field(default_factory=Cameras)
    hideouts: Hideouts
    spawn: Spawn
    evader: Evader
    pursuers: list[Pursuers] = Field(min_length=1, max_length=16)
    detection: Detection = Field(default_factory=Detection)
    rules: Rules = Field(default_factory=Rules)
    observation: Observation = Field(default_factory=Observation)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    heuristic: HeuristicConfig = Field(default_factory=HeuristicConfig)
    models_from: str | None = Field(None, pattern=NAME_PATTERN,
                                    description="reuse this world's planner and low level (same map, new sensors)")
    version: str = "1"


# --------------------------------------------------------------------------------------------------- lines
_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-\s\"]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")


def _key_lines(text: str) -> dict[tuple[str | int, ...], int]:
    """Line (1-based) of every table header and ``key =`` in a TOML text, by its path; arrays of tables count."""
    lines: dict[tuple[str | int, ...], int] = {}
    counts: dict[tuple[str | int, ...], int] = {}
    table: tuple[str | int, ...] = ()
    for n, raw in enumerate(text.splitlines(), start=1):
        header = _HEADER.match(raw)
        if header:
            path = tuple(p.strip().strip('"') for p in header.group(2).split("."))
            if header.group(1) == "[[":
                index = counts.get(path, 0)
                counts[path] = index + 1
                table = (*path, index)
            else:
                table = path
            lines.setdefault(table, n)
            continue
        key = _KEY.match(raw)
        if key:
            lines.setdefault((*table, key.group(1)), n)
    return lines


def _line_of(lines: dict[tuple[str | int, ...], int], loc: tuple[str | int, ...]) -> int | None:
    for end in range(len(loc), 0, -1):
        if loc[:end] in lines:
            return lines[loc[:end]]
    return None


def key_line(path: str | Path, key: str) -> int | None:
    """The line of a world file where ``key`` (``a.b[3].c``) or the nearest table above it is written."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None
    return _line_of(_key_lines(text), _loc(key))


def _dotted(loc: tuple[str | int, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _loc(key: str) -> tuple[str | int, ...]:
    """``a.b[3].c`` as the path ``("a", "b", 3, "c")``."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"[.\[\]]+", key) if p)


# --------------------------------------------------------------------------------------------------- loading
def shipped_worlds_dir() -> Path:
    """The shipped world files: ``worlds/`` beside the packages (``$DRP_WORLDS_DIR`` overrides)."""
    env = os.environ.get("DRP_WORLDS_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "worlds"


def _read_toml(path: Path) -> tuple[dict[str, Any], str]:
    if not path.is_file():
        raise WorldFileError(path, [("(file)", None, "no such world file")])
    if path.stat().st_size > MAX_BYTES:
        raise WorldFileError(path, [("(file)", None, f"larger than {MAX_BYTES >> 20} MB")])
    text = path.read_text(encoding="utf-8", errors="replace")
    return parse_toml(text, path), text


MAX_DEPTH = 16  # a world's deepest value is a polygon's point in a list of polygons in a table: 5 levels


def _shape_of(text: str) -> tuple[int, int, int]:
    """(deepest nesting of brackets, most parts of one dotted key, its line) of a TOML text, read without
    recursion: outside strings (basic with escapes, literal, and both multi-line kinds) and comments."""
    depth = deepest = parts = worst_line = 0
    quote = None  # the closing delimiter of the string we are in
    dots = 0
    for n, line in enumerate(text.splitlines(), start=1):
        i, key_part = 0, True
        dots = 0
        header = quote is None and depth == 0 and line.lstrip().startswith("[")  # a table's, not an array's line
        keyed = quote is None and depth == 0  # a line that starts with a key (not an array's continuation)
        while i < len(line):
            ch = line[i]
            if quote is not None:
                if ch == "\\" and quote in ('"', '"""'):
                    i += 2
                    continue
                if line.startswith(quote, i):
                    i += len(quote)
                    quote = None
                    continue
                i += 1
                continue
            if line.startswith('"""', i) or line.startswith("'''", i):
                quote = line[i:i + 3]
                i += 3
                continue
            if ch in "\"'":
                quote = ch
            elif ch == "#":
                break
            elif ch in "[{":
                depth += 1
                deepest = max(deepest, depth)
            elif ch in "]}":
                depth = max(0, depth - 1)
            elif ch == "=":
                key_part = False
            elif ch == "." and key_part and ((header and depth <= 2) or (keyed and depth == 0)):  # keys, not numbers
                dots += 1
                if dots + 1 > parts:
                    parts, worst_line = dots + 1, n
            i += 1
        if quote in ('"', "'"):
            quote = None  # a one-line string never spans lines (TOML refuses it: tomllib says where)
    return deepest, parts, worst_line


def parse_toml(text: str, path: str | Path = "world.toml") -> dict[str, Any]:
    """A world file's text as a table: a syntax error names its line. Refused before parsing, where the parser
    (and every pass after it) would recurse or grow without bound: nesting past MAX_DEPTH, and dotted keys of more
    than MAX_DEPTH parts (tomllib's memory grows with the square of a key's parts: 20,000 take 1.5 GB)."""
    text = text.removeprefix("\ufeff")  # a byte-order mark some editors write
    deepest, parts, line = _shape_of(text)
    if deepest > MAX_DEPTH:
        raise WorldFileError(path, [("(syntax)", None, f"arrays and tables nest {deepest} deep; at most {MAX_DEPTH}")])
    if parts > MAX_DEPTH:
        raise WorldFileError(path, [("(syntax)", line, f"a dotted key of {parts} parts; at most {MAX_DEPTH}")])
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        raise WorldFileError(path, [("(syntax)", int(match.group(1)) if match else None, str(exc))]) from None
    except RecursionError:
        raise WorldFileError(path, [("(syntax)", None, "nested too deep")]) from None


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``: tables merge key by key, everything else (arrays included) is replaced."""
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _resolve_extends(ref: str, here: Path) -> Path:
    if re.fullmatch(NAME_PATTERN, ref):
        return shipped_worlds_dir() / f"{ref}.toml"
    return (here.parent / ref).resolve()


def _non_finite(data: Any, loc: tuple[str | int, ...] = ()) -> list[tuple[str | int, ...]]:
    """TOML allows nan and inf literals; no world value may be one."""
    if isinstance(data, float) and not math.isfinite(data):
        return [loc]
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _non_finite(v, (*loc, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in _non_finite(v, (*loc, i))]
    return []


def _asset(folder: Path, ref: str, key: str, problems: list[tuple[str, str]]) -> tuple[str, str]:
    """Absolute path and sha256 of a raster named in the file, which must lie in the world file's folder."""
    rel = Path(ref)
    if rel.is_absolute() or ".." in rel.parts:
        problems.append((key, "must be a path relative to the world file's folder, without '..'"))
        return "", ""
    if rel.suffix.lower() not in (".png", ".npy"):
        problems.append((key, "must be a .png or .npy file"))
        return "", ""
    path = folder / rel
    if not path.is_file():
        problems.append((key, f"{ref} does not exist beside the world file"))
        return "", ""
    return str(path.resolve()), hashlib.sha256(path.read_bytes()).hexdigest()


class WorldFileWarning(UserWarning):
    """A world file that loads but says something in a way that is on its way out (``spawn.box``)."""


Found = list[tuple[tuple[str | int, ...], str]]


def _spawn_box_as_rect(data: dict[str, Any]) -> tuple[Found, Found]:
    """The first format's ``spawn.box`` was [x0, x1, y0, y1]; it is read that way still, as the ``rect`` it means,
    with a warning that names the rect to write (a silent reordering would move the spawn of every older file).
    The problems and the warnings."""
    spawn = data.get("spawn")
    if not isinstance(spawn, dict) or "box" not in spawn:
        return [], []
    box = spawn.pop("box")
    if "rect" in spawn:
        return [(("spawn", "box"), "give 'rect' only ('box' is its old spelling, in the order [x0, x1, y0, y1])")], []
    if isinstance(box, list) and len(box) == 4:
        spawn["rect"] = [box[0], box[2], box[1], box[3]]
        return [], [(("spawn", "box"), f"'box' is the old order [x0, x1, y0, y1] and is read as x {box[0]} to "
                 f"{box[1]}, y {box[2]} to {box[3]}; write rect = [{box[0]}, {box[2]}, {box[1]}, {box[3]}] (the order "
                 "[x0, y0, x1, y1])")]
    spawn["rect"] = box  # the model names the shape error
    return [], []


def parse_world(data: dict[str, Any], path: Path, text: str = "",
                warned: list[tuple[str, int | None, str]] | None = None) -> DomainConfig:
    """A validated world (already merged with what it extends) as the engine's config; its warnings (key, line,
    message) are appended to ``warned``."""
    lines = _key_lines(text)

    def located(found: list[tuple[tuple[str | int, ...], str]]) -> list[tuple[str, int | None, str]]:
        return [(_dotted(loc), _line_of(lines, loc), msg) for loc, msg in found]

    problems = [(loc, "must be a finite number, not nan or inf") for loc in _non_finite(data)]
    if problems:
        raise WorldFileError(path, located(problems))
    data = json.loads(json.dumps(data))  # the passes below rewrite it: never the caller's table
    problems = apply_presets(data) + read_geojson(data, path.parent)
    box_problems, notes = _spawn_box_as_rect(data)
    problems += box_problems
    frame, frame_problems = world_units.frame_of(data)
    problems += frame_problems + world_units.to_cells(data, frame)
    try:
        # strict, through JSON: "350" is no number and "yes" no bool (as the API refuses them), while arrays still
        # read as tuples and integers as floats
        w = WorldFile.model_validate_json(json.dumps(data), strict=True)
    except ValidationError as exc:
        seen = {loc for loc, _ in problems}  # a value the units pass refused is reported once, by it
        # a table whose preset kind is unknown lacks what the preset would have filled: that is one problem, said
        unfilled = {loc[:2] for loc, _ in problems if len(loc) == 3 and loc[0] == "pursuers" and loc[2] == "kind"}
        problems += [(tuple(e["loc"]), e["msg"]) for e in exc.errors()
                     if tuple(e["loc"]) not in seen and tuple(e["loc"])[:2] not in unfilled]
    if problems:
        raise WorldFileError(path, located(problems))
    if warned is not None:
        warned += located(notes)
    later: list[tuple[str, str]] = []
    cfg = _compile(w, path.parent, later)
    given = data.get("reward", {})
    if "distance_norm" not in given:  # Prisoner's 2428 is its side: a world's default is its own long side
        cfg = cfg.with_options(reward=replace(cfg.reward, distance_norm=float(max(cfg.width, cfg.height))))
    if "land_penalty" not in given and cfg.obstacles:  # Narco's rule: touching an obstacle costs what land does
        cfg = cfg.with_options(reward=replace(cfg.reward, land_penalty=1.0))
    if later:
        raise WorldFileError(path, [(key, _line_of(lines, _loc(key)), msg) for key, msg in later])
    return cfg


def _extent(w: WorldFile) -> str:
    size = f"{w.extent.width} x {w.extent.height} cells"
    if w.units == "m":
        size += f" ({w.extent.width * w.cell_size_m:g} x {w.extent.height * w.cell_size_m:g} m)"
    return size


def _inside(points: list[Point], key: str, w: WorldFile, problems: list[tuple[str, str]]) -> None:
    for i, (x, y) in enumerate(points):
        if not (0 <= x < w.extent.width and 0 <= y < w.extent.height):
            where = f"({x * w.cell_size_m:g} m, {y * w.cell_size_m:g} m)" if w.units == "m" else f"({x:g}, {y:g})"
            problems.append((f"{key}[{i}]", f"{where} lies outside the extent {_extent(w)}"))


def _near_the_map(w: WorldFile, problems: list[tuple[str, str]]) -> None:
    """Shapes may reach past the map's edges (a coast drawn beyond it), but not far past: every point within one
    extent of the map and every radius within twice its long side (rasterising a shape costs its size, and a point
    at 3e9 overflowed the rasteriser's integers into a 30-second scan)."""
    width, height = w.extent.width, w.extent.height
    reach = 2 * max(width, height)

    def near(key: str, points: list[Point]) -> None:
        for x, y in points:
            if not (-width <= x <= 2 * width and -height <= y <= 2 * height):
                problems.append((key, f"({x:g}, {y:g}) lies more than one extent ({_extent(w)}) off the map"))
                return

    for i, poly in enumerate(w.obstacles.polygons):
        near(f"obstacles.polygons[{i}]", poly)
    for i, disc in enumerate(w.obstacles.circles):
        near(f"obstacles.circles[{i}].center", [disc.center])
        if disc.radius > reach:
            problems.append((f"obstacles.circles[{i}].radius", f"{disc.radius:g} is more than twice the map's long "
                                                              "side"))
    for i, circle in enumerate(w.obstacles.deflecting_circles):
        near(f"obstacles.deflecting_circles[{i}]", [circle.center])
    if w.spawn.polygon is not None:
        near("spawn.polygon", w.spawn.polygon)
    for i, r in enumerate(w.visibility.regions):
        near(f"visibility.regions[{i}]", list(r.polygon or []) + ([r.center] if r.center else []))
        if r.radius is not None and r.radius > reach:
            problems.append((f"visibility.regions[{i}].radius", f"{r.radius:g} is more than twice the map's long "
                                                                "side"))
    fast = 10 * max(width, height)  # no mover crosses the map ten times in one step: past it, a typo or an attack
    for key, speed in [("evader.speed", w.evader.speed)] + [(f"pursuers[{i}].speed", p.speed)
                                                            for i, p in enumerate(w.pursuers)]:
        if speed > fast:
            problems.append((key, f"{speed:g} cells per step crosses the map more than ten times a step"))
    if w.hideouts.reach_radius is not None and w.hideouts.reach_radius > reach:
        problems.append(("hideouts.reach_radius", f"{w.hideouts.reach_radius:g} is more than twice the map's long "
                                                  "side"))
    for key, value in (("detection.gain", w.detection.gain), ("detection.offset", abs(w.detection.offset)),
                       ("cameras.beta", w.cameras.beta)):
        if value > 1e6:
            problems.append((key, f"{value:g} is past any detection radius a map can hold"))
    coast = w.visibility.recipe.get("coast")
    if isinstance(coast, list):
        near("visibility.recipe.coast", [tuple(p) for p in coast if isinstance(p, list | tuple) and len(p) == 2
                                         and all(isinstance(v, int | float) for v in p)])


def _compile(w: WorldFile, folder: Path, problems: list[tuple[str, str]]) -> DomainConfig:
    width, height = w.extent.width, w.extent.height
    _inside(w.hideouts.known, "hideouts.known", w, problems)
    _inside(w.hideouts.unknown, "hideouts.unknown", w, problems)
    _inside(w.cameras.known + w.cameras.unknown, "cameras", w, problems)
    _inside(w.rules.rendezvous, "rules.rendezvous", w, problems)
    _near_the_map(w, problems)

    vis = w.visibility
    terrain_fields: dict[str, Any] = {"kind": vis.kind, "map_seed": vis.seed, "value": vis.value, **vis.recipe}
    for key in ("raster", "raster_sha256"):
        if key in vis.recipe:
            problems.append((f"visibility.recipe.{key}", "unknown key (use visibility.file)"))
    if vis.file is not None:
        terrain_fields["raster"], terrain_fields["raster_sha256"] = _asset(folder, vis.file, "visibility.file",
                                                                           problems)
    try:
        terrain = TypeAdapter(TerrainConfig).validate_python(terrain_fields)
    except ValidationError as exc:
        problems += [("visibility.recipe." + _dotted(tuple(e["loc"])), e["msg"]) for e in exc.errors()]
        terrain = TerrainConfig()
    if vis.kind == "sea" and len(terrain.coast) < 2:
        problems.append(("visibility.recipe.coast", "the sea recipe needs a coast polyline of 2 or more points"))

    obs = w.obstacles
    mask, mask_sha = _asset(folder, obs.mask, "obstacles.mask", problems) if obs.mask else ("", "")
    layer = ObstacleLayer(circles=tuple((c.center[0], c.center[1], c.radius) for c in obs.circles),
                          polygons=tuple(tuple(p) for p in obs.polygons), mask=mask, mask_sha256=mask_sha)

    if w.spawn.rect is not None:
        x0, y0, x1, y1 = w.spawn.rect
        if x0 < 0 or y0 < 0 or x1 >= width or y1 >= height:
            problems.append(("spawn.rect", f"{list(w.spawn.rect)} (cells) does not fit the extent {_extent(w)}"))
        spawn_box, polygon = (x0, x1, y0, y1), ()  # the engine's order
    else:
        polygon = tuple(w.spawn.polygon or ())
        xs, ys = [p[0] for p in polygon], [p[1] for p in polygon]
        spawn_box = (max(0, int(min(xs))), min(width - 1, int(max(xs))), max(0, int(min(ys))),
                     min(height - 1, int(max(ys))))

    pursuers: list[PursuerType] = []
    for p in w.pursuers:
        for k in range(p.count):
            pursuers.append(PursuerType(
                name=p.name if p.count == 1 else f"{p.name}_{k + 1}", max_speed=p.speed, beta=p.beta,
                evader_beta=p.evader_beta or default_evader_beta(p.crosses_obstacles),
                evader_speed=p.evader_speed or p.speed,
                avoids_land=not p.crosses_obstacles, destinations=p.destinations, spawn=p.spawn,
                battery=p.battery, recharge=p.recharge, detects_while_recharging=p.detects_while_recharging,
                can_capture=p.can_capture))
    has_land = vis.kind == "sea" or bool(layer)
    rays = w.observation.obstacle_rays if w.observation.obstacle_rays is not None else (8 if has_land else 0)
    scale = w.observation.scale or (float(width), float(height))
    return DomainConfig(
        name=w.name, width=width, height=height, horizon=w.horizon, terrain=terrain,
        hideouts_known=tuple(w.hideouts.known), hideouts_unknown=tuple(w.hideouts.unknown),
        cameras=tuple(Camera(x, y, known=True) for x, y in w.cameras.known)
        + tuple(Camera(x, y, known=False) for x, y in w.cameras.unknown),
        pursuers=tuple(pursuers), evader_speed=w.evader.speed, spawn_box=spawn_box,
        n_known_drawn=w.hideouts.known_drawn, n_unknown_drawn=w.hideouts.unknown_drawn,
        reach_radius=w.hideouts.reach_radius or REACH_RADIUS_M / w.cell_size_m, hideout_latch=w.rules.hideout_latch,
        pursuer_latency=w.rules.pursuer_latency, circle_deflection=w.rules.circle_deflection,
        camera_beta=w.cameras.beta, start_camera=w.cameras.at_start, seeded_cameras=w.cameras.seeded,
        circles=tuple(obs.deflecting_circles), evader_avoids_land=w.evader.avoids_obstacles,
        capture_radius=w.detection.capture_radius, rendezvous=tuple(w.rules.rendezvous),
        rendezvous_radius=w.rules.rendezvous_radius, detection_gain=w.detection.gain,
        detection_offset=w.detection.offset, detection_falloff=w.detection.falloff,
        cv_at_detector=w.detection.cv_at_detector,
        local_eta=w.detection.local_eta, obs_scale=scale, land_rays=rays, land_ray_cap=w.observation.ray_cap,
        num_waypoints=w.observation.waypoints, heuristic=w.heuristic, reward=w.reward, version=w.version,
        spawn_polygon=polygon, obstacles=layer, cell_size_m=w.cell_size_m, description=w.description,
        models_from=w.models_from, step_s=w.step_s, units=w.units, visibility_regions=_regions(w, problems),
    )


def _regions(w: WorldFile, problems: list[tuple[str, str]]) -> tuple[VisibilityRegion, ...]:
    out = []
    for i, r in enumerate(w.visibility.regions):
        if r.rect is not None:
            x0, y0, x1, y1 = r.rect
            if x1 < 0 or y1 < 0 or x0 >= w.extent.width or y0 >= w.extent.height:
                problems.append((f"visibility.regions[{i}].rect", f"{list(r.rect)} (cells) lies outside the "
                                                                  f"extent {_extent(w)}"))
            out.append(VisibilityRegion(r.value, rect=r.rect))
        elif r.polygon is not None:
            out.append(VisibilityRegion(r.value, polygon=tuple(r.polygon)))
        else:
            assert r.center is not None and r.radius is not None
            out.append(VisibilityRegion(r.value, disc=(r.center[0], r.center[1], r.radius)))
    return tuple(out)


GEOJSON_TABLES = ("obstacles", "hideouts", "cameras", "visibility", "spawn")


def asset_names(data: dict[str, Any]) -> list[str]:
    """The files a world table names beside it (its rasters and GeoJSON files): what travels with it."""
    named = [data.get("visibility", {}).get("file"), data.get("obstacles", {}).get("mask")]
    named += [data.get(t, {}).get("geojson") for t in GEOJSON_TABLES if isinstance(data.get(t), dict)]
    return [n for n in named if isinstance(n, str)]


def read_world_data(path: str | Path, _seen: tuple[Path, ...] = ()) -> tuple[dict[str, Any], str]:
    """The world file's table merged onto what it ``extends`` (recursively), and its own text (for line numbers)."""
    path = Path(path).resolve()
    if path in _seen:
        raise WorldFileError(path, [("extends", None, "worlds extend each other in a cycle")])
    data, text = _read_toml(path)
    ref = data.pop("extends", None)
    if ref is None:
        return data, text
    if not isinstance(ref, str):
        raise WorldFileError(path, [("extends", _line_of(_key_lines(text), ("extends",)), "must be a string")])
    base, _ = read_world_data(_resolve_extends(ref, path), (*_seen, path))
    return _merge(base, data), text


def load_world_file(path: str | Path, bundle_dir: str = "") -> DomainConfig:
    """Read, merge, validate and compile one world file (``WorldFileError`` lists every problem; what it says in an
    old way is a ``WorldFileWarning``)."""
    path = Path(path)
    data, text = read_world_data(path)
    notes: list[tuple[str, int | None, str]] = []
    cfg = parse_world(data, path, text, notes)
    for key, line, msg in notes:
        warnings.warn(WorldFileWarning(f"{path}:{line}: {key}: {msg}" if line else f"{path}: {key}: {msg}"),
                      stacklevel=2)
    return cfg.with_options(bundle_dir=bundle_dir) if bundle_dir else cfg
