"""GeoJSON in a world file: obstacles, hideouts, cameras, visibility regions and the spawn region drawn in a GIS.

    [geo]
    origin = [7.4474, 46.9480]   # longitude, latitude (WGS 84) of the extent's south-west corner
    [obstacles]
    geojson = "buildings.geojson"  # Polygon and MultiPolygon features; Points with a "radius_m" property are discs

Each ``geojson`` key names a FeatureCollection beside the world file; its features are added to what the table lists
by hand. With ``[geo]`` their coordinates are longitude and latitude, projected here onto the world's plane; without
it they are already in the world's own frame, in the file's ``units`` (metres from the south-west corner, or cells).

The projection (``projection = "local"``, the only one): x = N(φ) cos φ (λ − λ0), y = M(φ̄)(φ − φ0), with N and M
the WGS 84 ellipsoid's prime-vertical and meridional radii and φ̄ the midpoint latitude: lengths along parallels and
meridians are the ellipsoid's (the meridian arc to a millimetre per 100 km); a square's far corners lean in by the
meridians' convergence, under 0.01 % of its size across 50 km at mid latitudes, well under a cell of any map this
project can hold. A UTM or other projected file needs no ``[geo]``: subtract the
south-west corner's easting and northing and give it as a local metric frame.

Which keys take which geometry (and properties):
- ``obstacles.geojson``: Polygon, MultiPolygon (each outer ring; holes are refused), Point with ``radius_m``;
- ``hideouts.geojson``, ``cameras.geojson``: Point, with ``known`` (bool, default false for cameras; hideouts
  need it);
- ``visibility.geojson``: Polygon, MultiPolygon, with ``value`` in [0, 1] (painted in file order, after
  ``regions``);
- ``spawn.geojson``: exactly one Polygon: the spawn polygon.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

A = 6378137.0  # WGS 84
E2 = 6.69437999014e-3
MAX_BYTES = 16 << 20
MAX_VERTICES = 10_000  # as the world file's own polygons (world_file.MAX_POLYGON_VERTICES x 20)

Found = list[tuple[tuple[str | int, ...], str]]


def project(lon: float, lat: float, origin: tuple[float, float]) -> tuple[float, float]:
    """Metres east and north of ``origin`` (lon, lat in degrees) on the world's plane."""
    lon0, lat0 = origin
    phi, phi0 = math.radians(lat), math.radians(lat0)
    n = A / math.sqrt(1 - E2 * math.sin(phi) ** 2)
    # the meridian arc from the origin's latitude, with the meridional radius of the midpoint: third-order exact
    m = A * (1 - E2) / (1 - E2 * math.sin((phi + phi0) / 2) ** 2) ** 1.5
    return n * math.cos(phi) * math.radians(lon - lon0), m * (phi - phi0)


def _rings(geometry: dict[str, Any]) -> list[list[list[float]]]:
    kind = geometry.get("type")
    if kind == "Polygon":
        polygons = [geometry.get("coordinates")]
    elif kind == "MultiPolygon":
        polygons = geometry.get("coordinates")
    else:
        raise ValueError(f"a {kind} where a Polygon or MultiPolygon belongs")
    out = []
    for rings in polygons or []:
        if not isinstance(rings, list) or not rings:
            raise ValueError("a polygon without coordinates")
        if len(rings) > 1:
            raise ValueError("a polygon with holes (draw what surrounds a hole as polygons of its own)")
        ring = rings[0]
        if len(ring) > 1 and ring[0] == ring[-1]:
            ring = ring[:-1]  # GeoJSON closes its rings; the world file's polygons are open
        if len(ring) < 3:
            raise ValueError("a ring of fewer than 3 points")
        out.append(ring)
    return out


def _point(geometry: dict[str, Any]) -> list[float]:
    if geometry.get("type") != "Point":
        raise ValueError(f"a {geometry.get('type')} where a Point belongs")
    return geometry.get("coordinates")  # type: ignore[return-value]


class Reader:
    """Reads one world file's GeoJSON files into positions in the file's own unit."""

    def __init__(self, folder: Path, data: dict[str, Any]) -> None:
        self.folder = folder
        geo = data.pop("geo", None)
        self.origin: tuple[float, float] | None = None
        self.problems: Found = []
        if geo is not None:
            origin = geo.get("origin") if isinstance(geo, dict) else None
            unknown = set(geo) - {"origin", "projection"} if isinstance(geo, dict) else set()
            if unknown:
                self.problems.append((("geo", sorted(unknown)[0]), "unknown key (origin, projection)"))
            if isinstance(geo, dict) and geo.get("projection", "local") != "local":
                self.problems.append((("geo", "projection"), "must be 'local' (a projected file needs no [geo]: "
                                      "give it in a local metric frame)"))
            if not (isinstance(origin, list) and len(origin) == 2 and all(isinstance(v, (int, float))
                                                                          and not isinstance(v, bool) for v in origin)
                    and -180 <= origin[0] <= 180 and -85 <= origin[1] <= 85):
                self.problems.append((("geo", "origin"), "must be [longitude, latitude] in degrees (latitude "
                                      "within 85 of the equator)"))
            else:
                self.origin = (float(origin[0]), float(origin[1]))
        units = data.get("units", "cells")
        cell = data.get("cell_size_m", 21.0)
        # projected metres in the file's own unit, so the units pass converts them with the rest
        self.per_metre = 1.0 / float(cell) if units != "m" and isinstance(cell, (int, float)) and cell > 0 else 1.0

    def features(self, key: tuple[str, str], name: Any) -> list[dict[str, Any]]:
        rel = Path(name) if isinstance(name, str) else None
        if rel is None or rel.is_absolute() or ".." in rel.parts or rel.suffix.lower() not in (".geojson", ".json"):
            self.problems.append((key, "must be a .geojson file relative to the world file's folder, without '..'"))
            return []
        path = self.folder / rel
        if not path.is_file():
            self.problems.append((key, f"{name} does not exist beside the world file"))
            return []
        if path.stat().st_size > MAX_BYTES:
            self.problems.append((key, f"{name} is larger than {MAX_BYTES >> 20} MB"))
            return []
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except RecursionError:
            self.problems.append((key, f"{name} nests too deep"))
            return []
        except (ValueError, UnicodeDecodeError) as exc:
            self.problems.append((key, f"{name} is not JSON: {exc}"))
            return []
        if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection" or not isinstance(
                doc.get("features"), list):
            self.problems.append((key, f"{name} must be a GeoJSON FeatureCollection"))
            return []
        return doc["features"]

    def xy(self, coords: Any) -> list[float]:
        if not (isinstance(coords, list) and len(coords) >= 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in coords[:2])):
            raise ValueError(f"{str(coords)[:60]} is not a position")
        x, y = (project(coords[0], coords[1], self.origin) if self.origin is not None else (coords[0], coords[1]))
        return [x * self.per_metre, y * self.per_metre] if self.origin is not None else [x, y]


def read_geojson(data: dict[str, Any], folder: Path) -> Found:
    """Add every ``geojson`` file's features to the world table, in place, in the file's own unit; the problems
    found (a bad file, a feature of the wrong geometry, a missing property), each by its key."""
    reader = Reader(folder, data)
    vertices = 0

    def each(table: str) -> list[tuple[int, dict[str, Any], dict[str, Any]]]:
        section = data.get(table)
        if not isinstance(section, dict) or "geojson" not in section:
            return []
        out = []
        for i, f in enumerate(reader.features((table, "geojson"), section.pop("geojson"))):
            if not isinstance(f, dict) or not isinstance(f.get("geometry"), dict):
                reader.problems.append(((table, "geojson"), f"feature {i} has no geometry"))
                continue
            props = f.get("properties") or {}
            if not isinstance(props, dict):
                reader.problems.append(((table, "geojson"), f"feature {i}: properties must be an object"))
                continue
            out.append((i, f["geometry"], props))
        return out

    def guarded(table: str, i: int, fn: Any) -> None:
        nonlocal vertices
        try:
            vertices += fn()
        except (ValueError, TypeError, AttributeError, IndexError, KeyError) as exc:  # any shape a file may have
            said = exc if isinstance(exc, ValueError) else "not a valid GeoJSON geometry or properties"
            reader.problems.append(((table, "geojson"), f"feature {i}: {said}"))
        if vertices > MAX_VERTICES:
            raise OverflowError

    try:
        for i, geometry, props in each("obstacles"):
            def obstacle(geometry: dict = geometry, props: dict = props, obstacles: dict = data["obstacles"]) -> int:
                if geometry.get("type") == "Point":
                    radius = props.get("radius_m")
                    if not isinstance(radius, (int, float)) or isinstance(radius, bool) or not radius > 0:
                        raise ValueError("a Point obstacle needs a positive radius_m property")
                    r = radius * reader.per_metre  # metres, in the file's own unit
                    obstacles.setdefault("circles", []).append({"center": reader.xy(_point(geometry)),
                                                                 "radius": r})
                    return 1
                rings = [[reader.xy(p) for p in ring] for ring in _rings(geometry)]
                obstacles.setdefault("polygons", []).extend(rings)
                return sum(len(r) for r in rings)
            guarded("obstacles", i, obstacle)
        for table in ("hideouts", "cameras"):
            for i, geometry, props in each(table):
                def placed(geometry: dict = geometry, props: dict = props, table: str = table) -> int:
                    known = props.get("known", False if table == "cameras" else None)
                    if not isinstance(known, bool):
                        raise ValueError("needs a boolean 'known' property")
                    data[table].setdefault("known" if known else "unknown", []).append(reader.xy(_point(geometry)))
                    return 1
                guarded(table, i, placed)
        for i, geometry, props in each("visibility"):
            def region(geometry: dict = geometry, props: dict = props) -> int:
                value = props.get("value")
                if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0 <= value <= 1:
                    raise ValueError("needs a 'value' property in [0, 1]")
                rings = [[reader.xy(p) for p in ring] for ring in _rings(geometry)]
                data["visibility"].setdefault("regions", []).extend({"polygon": r, "value": value} for r in rings)
                return sum(len(r) for r in rings)
            guarded("visibility", i, region)
        spawn = each("spawn")
        if spawn:
            if len(spawn) != 1:
                reader.problems.append((("spawn", "geojson"), "must hold exactly one Polygon feature"))
            else:
                i, geometry, _ = spawn[0]

                def spawn_polygon(geometry: dict = geometry) -> int:
                    rings = _rings(geometry)
                    if len(rings) != 1:
                        raise ValueError("the spawn region is one polygon")
                    data["spawn"]["polygon"] = [reader.xy(p) for p in rings[0]]
                    return len(rings[0])
                guarded("spawn", i, spawn_polygon)
    except OverflowError:
        reader.problems.append((("geo",), f"the GeoJSON files hold more than {MAX_VERTICES} vertices"))
    return reader.problems
