"""Units of a world file: positions and lengths in cells or metres, speeds and durations with their unit stated.

A world file is read in two passes. This one turns the user's units into the engine's (cells, cells per step,
steps) on the raw TOML table, so the pydantic model behind it (``world_file.WorldFile``) keeps one meaning per key
and every problem still names its key and line. What it accepts:

- ``units = "cells"`` (the default) or ``"m"``: the unit of every plain number that is a position or a length
  (points, polygons, discs, rectangles, radii, the extent). Metres are divided by ``cell_size_m``.
- A string with its unit wherever one quantity goes: lengths ``"1.2 km"``, ``"610 m"``, ``"61 cells"``; speeds
  ``"18.9 km/h"``, ``"5 m/s"``, ``"12 kn"``, ``"15 cells/step"``, ``"300 m/step"``; durations ``"30 min"``,
  ``"2 h"``, ``"90 s"``, ``"40 steps"``. Speeds and durations in time units need ``step_s``, the seconds of game
  time one step stands for (default 60: the paper's one minute per step).
- A plain speed is in the file's length unit per step; a plain duration is in steps.

Why strings rather than parallel keys (``speed_kmh``): one key keeps one meaning in every unit, the unit is written
beside the value where a reader looks for it, and a typo such as ``"15 km"`` for a speed is refused by name.
"""

from __future__ import annotations

import math
import re
from typing import Any

UNITS = ("cells", "m")
DEFAULT_STEP_S = 60.0  # the paper's one tick = one minute of game time

_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_QUANTITY = re.compile(rf"^\s*({_NUMBER})\s*([A-Za-z/]+)\s*$")

# metres per unit
_LENGTH_M = {"m": 1.0, "km": 1000.0}
_LENGTH_CELLS = ("cell", "cells")
# metres per second per unit
_SPEED_MS = {"km/h": 1000.0 / 3600.0, "m/s": 1.0, "m/min": 1.0 / 60.0, "kn": 1852.0 / 3600.0,
             "mph": 1609.344 / 3600.0}
# metres per step per unit (no step length needed)
_SPEED_PER_STEP_M = {"m/step": 1.0, "km/step": 1000.0}
_SPEED_CELLS = ("cells/step", "cell/step")
# seconds per unit
_DURATION_S = {"s": 1.0, "min": 60.0, "h": 3600.0}
_DURATION_STEPS = ("step", "steps")

# Where each kind of quantity sits in a world table; "*" is any list index (or any key of a table).
_COORDS = [
    ("hideouts", "known", "*", "*"), ("hideouts", "unknown", "*", "*"),
    ("cameras", "known", "*", "*"), ("cameras", "unknown", "*", "*"),
    ("obstacles", "polygons", "*", "*", "*"), ("obstacles", "circles", "*", "center", "*"),
    ("spawn", "polygon", "*", "*"), ("rules", "rendezvous", "*", "*"),
    ("visibility", "regions", "*", "polygon", "*", "*"), ("visibility", "regions", "*", "center", "*"),
]
_CELL_INDEX = [("spawn", "rect", "*"), ("visibility", "regions", "*", "rect", "*")]
_LENGTHS = [
    ("hideouts", "reach_radius"), ("obstacles", "circles", "*", "radius"), ("visibility", "regions", "*", "radius"),
    ("rules", "rendezvous_radius"), ("detection", "capture_radius"), ("detection", "offset"),
    ("observation", "ray_cap"), ("observation", "scale", "*"), ("reward", "distance_norm"),
    ("cameras", "seeded", "min_spacing"), ("cameras", "seeded", "clearance"), ("cameras", "seeded", "coast_distance"),
]
_EXTENT = [("extent", "width"), ("extent", "height")]
_SPEEDS = [("evader", "speed"), ("pursuers", "*", "speed"), ("pursuers", "*", "evader_speed")]
_DURATIONS = [("horizon",), ("pursuers", "*", "battery"), ("pursuers", "*", "recharge")]


class Frame:
    """The conversions of one world file: its length unit, its cell size and its step."""

    def __init__(self, units: str, cell_size_m: float, step_s: float) -> None:
        self.units, self.cell_size_m, self.step_s = units, cell_size_m, step_s

    def number_to_cells(self, value: float) -> float:
        return value / self.cell_size_m if self.units == "m" else value

    def length(self, value: Any) -> float:
        """Cells, from a plain number in the file's unit or a string with its own."""
        if not isinstance(value, str):
            return self.number_to_cells(_number(value))
        number, unit = _split(value, "a length such as '610 m', '1.2 km' or '61 cells'")
        if unit in _LENGTH_CELLS:
            return number
        if unit in _LENGTH_M:
            return number * _LENGTH_M[unit] / self.cell_size_m
        raise ValueError(f"{value!r}: unknown length unit {unit!r} (m, km or cells)")

    def speed(self, value: Any) -> float:
        """Cells per step, from a plain number (the file's unit per step) or a string with its unit."""
        if not isinstance(value, str):
            return self.number_to_cells(_number(value))
        number, unit = _split(value, "a speed such as '18.9 km/h', '5 m/s' or '15 cells/step'")
        if unit in _SPEED_CELLS:
            return number
        if unit in _SPEED_PER_STEP_M:
            return number * _SPEED_PER_STEP_M[unit] / self.cell_size_m
        if unit in _SPEED_MS:
            return number * _SPEED_MS[unit] * self.step_s / self.cell_size_m
        raise ValueError(f"{value!r}: unknown speed unit {unit!r} (km/h, m/s, kn, mph, m/min, m/step or "
                         "cells/step)")

    def duration(self, value: Any) -> int:
        """Whole steps, from a plain number of steps or a string with its unit (rounded to the nearest step)."""
        if not isinstance(value, str):
            return value  # type: ignore[no-any-return]  # a plain number of steps: the model checks it is an int
        number, unit = _split(value, "a duration such as '30 min', '2 h' or '40 steps'")
        if unit in _DURATION_STEPS:
            steps = number
        elif unit in _DURATION_S:
            steps = number * _DURATION_S[unit] / self.step_s
        else:
            raise ValueError(f"{value!r}: unknown duration unit {unit!r} (s, min, h or steps)")
        return int(round(steps))


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{value!r} is not a number (or a string with its unit)")
    return float(value)


def _split(value: str, expected: str) -> tuple[float, str]:
    match = _QUANTITY.match(value)
    if not match:
        raise ValueError(f"{value!r} is not {expected}")
    number = float(match.group(1))
    if not math.isfinite(number):
        raise ValueError(f"{value!r} is not finite")
    return number, match.group(2).lower()


def _walk(data: Any, pattern: tuple[str, ...], loc: tuple[str | int, ...] = ()) -> list[tuple[str | int, ...]]:
    """Every location in ``data`` that ``pattern`` names (an index or key for each "*")."""
    if not pattern:
        return [loc]
    head, rest = pattern[0], pattern[1:]
    if head == "*":
        if isinstance(data, list):
            return [p for i, v in enumerate(data) for p in _walk(v, rest, (*loc, i))]
        if isinstance(data, dict):
            return [p for k, v in data.items() for p in _walk(v, rest, (*loc, k))]
        return []
    if isinstance(data, dict) and head in data:
        return _walk(data[head], rest, (*loc, head))
    return []


def _get(data: Any, loc: tuple[str | int, ...]) -> Any:
    for part in loc:
        data = data[part]
    return data


def _set(data: Any, loc: tuple[str | int, ...], value: Any) -> None:
    for part in loc[:-1]:
        data = data[part]
    data[loc[-1]] = value


def frame_of(data: dict[str, Any]) -> tuple[Frame, list[tuple[tuple[str | int, ...], str]]]:
    """The file's frame, and the problems of its ``units``, ``cell_size_m`` or ``step_s`` (a bad one is replaced by
    its default, so the values that depend on it are still read and their own problems reported)."""
    problems: list[tuple[tuple[str | int, ...], str]] = []
    units = data.get("units", "cells")
    if units not in UNITS:
        problems.append((("units",), f"{units!r}: must be 'cells' or 'm'"))
        units = "cells"
    sizes = {"cell_size_m": 21.0, "step_s": DEFAULT_STEP_S}
    for key in sizes:
        value = data.get(key, sizes[key])
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 or not math.isfinite(value):
            problems.append(((key,), f"{value!r}: must be a positive number"))
        else:
            sizes[key] = float(value)
    return Frame(str(units), sizes["cell_size_m"], sizes["step_s"]), problems


def to_cells(data: dict[str, Any], frame: Frame) -> list[tuple[tuple[str | int, ...], str]]:
    """Convert every position, length, speed and duration of a raw world table to cells and steps, in place; the
    problems (location, message) of the values that could not be read."""
    problems: list[tuple[tuple[str | int, ...], str]] = []

    def convert(patterns: list[tuple[str, ...]], how: Any) -> None:
        for pattern in patterns:
            for loc in _walk(data, pattern):
                value = _get(data, loc)
                if isinstance(value, (list, dict)):
                    continue  # the model names a shape error
                try:
                    _set(data, loc, how(value))
                except ValueError as exc:
                    problems.append((loc, str(exc)))

    def unless_cells(convert_one: Any) -> Any:
        """A value converted when it says its unit or the file is in metres; a plain number of cells is kept."""
        return lambda value: convert_one(value) if isinstance(value, str) or frame.units == "m" else value

    length = unless_cells(frame.length)
    cell_index = unless_cells(lambda v: int(math.floor(frame.length(v) + 1e-9)))  # the cell holding a corner
    extent = unless_cells(lambda v: int(round(frame.length(v))))
    speed = unless_cells(frame.speed)

    convert(_COORDS, length)
    convert(_CELL_INDEX, cell_index)
    convert(_EXTENT, extent)
    convert(_LENGTHS, length)
    convert(_SPEEDS, speed)
    convert(_DURATIONS, frame.duration)
    return problems
