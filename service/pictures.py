"""``GET /v1/costmaps/{id}/image.png``: the costmap as a picture a person can read.

The terrain with the costmap blended over it (a colour bar says what the colours mean), every zone outlined with
its label, and with a plan: its start, the hideouts it chose among (numbered as in the request, the chosen one
ringed), the best-ranked other candidates in thin lines and the chosen path in a thick one; a legend on the right
names each mark.
"""

from __future__ import annotations

import cv2
import numpy as np

from sim.render import Canvas

from .records import Costmap, PlanRecord
from .schemas.costmap import Zone
from .served_models import HAZARD_SOURCE, ServedDomain

PANEL = 260  # pixels of the legend panel beside the map
CHOSEN, OTHERS, START, HIDEOUT = (0, 220, 230), (150, 200, 255), (255, 255, 255), (40, 200, 90)
ZONE, HARD = (255, 160, 0), (230, 30, 30)
INK, PAPER = (30, 30, 30), (245, 245, 240)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img: np.ndarray, text: str, at: tuple[int, int], scale: float = 0.45, colour: tuple[int, ...] = INK,
          boxed: bool = False) -> None:
    if boxed:  # on a dark box, readable over any map colour
        (w, h), base = cv2.getTextSize(text, FONT, scale, 1)
        x, y = at
        x = int(np.clip(x, 0, img.shape[1] - w - 4))
        at = (x, y)
        box = img[max(0, y - h - 3):y + base + 1, max(0, x - 3):x + w + 3]
        box[:] = (box * 0.35).astype(np.uint8)
    cv2.putText(img, text, at, FONT, scale, colour, 1, cv2.LINE_AA)


def _zone(canvas: Canvas, z: Zone) -> tuple[int, int]:
    """Outline one zone; returns where its label goes."""
    colour = HARD if z.impassable else ZONE
    if z.shape == "circle":
        assert z.center is not None and z.radius is not None
        c = canvas.px(*z.center)
        cv2.circle(canvas.image, c, canvas.radius(z.radius), colour, 2, cv2.LINE_AA)
        return c
    assert z.points is not None
    pts = np.array([canvas.px(x, y) for x, y in z.points], dtype=np.int32)
    cv2.polylines(canvas.image, [pts.reshape(-1, 1, 2)], True, colour, 2, cv2.LINE_AA)
    return int(pts[:, 0].mean()), int(pts[:, 1].mean())


def _path(canvas: Canvas, waypoints: list[tuple[float, float]], colour: tuple[int, ...], width: int) -> None:
    pts = np.array([canvas.px(x, y) for x, y in waypoints], dtype=np.int32)
    cv2.polylines(canvas.image, [pts.reshape(-1, 1, 2)], False, colour, width, cv2.LINE_AA)


def _panel(height: int, cm: Costmap, plan: PlanRecord | None, zones: list[Zone]) -> np.ndarray:
    panel = np.full((height, PANEL, 3), PAPER, dtype=np.uint8)
    y = 24
    _text(panel, f"{cm.id}"[:34], (10, y), 0.45)
    y += 18
    _text(panel, f"{cm.domain}, version {cm.version}", (10, y), 0.4)
    y += 30
    entries: list[tuple[str, tuple[int, ...], str]] = []
    if plan is not None:
        entries += [("line", CHOSEN, f"chosen path ({plan.planner})"), ("thin", OTHERS, "other candidates"),
                    ("dot", START, "start"), ("ring", HIDEOUT, "hideout (request's index)")]
    if any(not z.impassable for z in zones):
        entries.append(("ring", ZONE, "danger zone (cost)"))
    if any(z.impassable for z in zones):
        entries.append(("ring", HARD, "impassable zone"))
    for kind, colour, label in entries:
        if kind in ("line", "thin"):
            cv2.line(panel, (12, y - 4), (40, y - 4), colour, 4 if kind == "line" else 1, cv2.LINE_AA)
        elif kind == "dot":
            cv2.circle(panel, (26, y - 4), 6, colour, -1)
            cv2.circle(panel, (26, y - 4), 6, INK, 1)
        else:
            cv2.circle(panel, (26, y - 4), 7, colour, 2, cv2.LINE_AA)
        _text(panel, label, (50, y), 0.4)
        y += 24
    # the colour bar: the costmap's values 0 (bottom) to 1 (top), in the overlay's colour map
    top, bottom = y + 20, min(height - 40, y + 260)
    if bottom - top > 40:
        _text(panel, "hazard (detected steps/step)" if cm.source.startswith(HAZARD_SOURCE) else
              "costmap value (risk)", (10, top - 8), 0.4)
        values = np.linspace(1.0, 0.0, bottom - top)[:, None]
        bar = cv2.applyColorMap((values * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1]
        panel[top:bottom, 14:40] = np.repeat(bar, 26, axis=1)
        cv2.rectangle(panel, (14, top), (40, bottom - 1), INK, 1)
        for v in (1.0, 0.5, 0.0):
            yy = int(top + (1 - v) * (bottom - top - 1))
            _text(panel, f"{v:.1f}", (46, yy + 4), 0.4)
        _text(panel, "blended over the terrain;", (10, bottom + 16), 0.35)
        _text(panel, "below 0.01 not drawn", (10, bottom + 30), 0.35)
    return panel


def _png(image: np.ndarray) -> bytes:
    ok, png = cv2.imencode(".png", image)
    assert ok
    return png.tobytes()


def terrain_png(dom: ServedDomain, long_side: int) -> bytes:
    """The world alone, north up, ``long_side`` pixels along its longer side: what the console draws its layers
    over (the terrain's visibility shading, land or obstacles)."""
    return _png(Canvas(dom.world, long_side).image[..., ::-1])


def heat_png(grid: np.ndarray, unknown: np.ndarray | None = None, obstacles: np.ndarray | None = None) -> bytes:
    """A costmap grid (row 0 north) as an RGBA layer: the overlay's colour map, opaque in proportion to the
    value, clear below 0.01, one pixel per grid pixel (the browser scales it over the terrain). ``unknown``: pixels
    drawn grey instead (a hazard's pixels with few visits behind them: its value there is mostly the prior).
    ``obstacles``: pixels left clear, so that the terrain under them shows what they are (land, a mountain):
    a grid holds 1 there, which the colour map would draw as the greatest risk."""
    g = np.clip(grid, 0.0, 1.0).astype(np.float32)
    heat = cv2.applyColorMap((g * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)  # BGR
    alpha = np.where(g > 0.01, 90 + 140 * g, 0).astype(np.uint8)
    if unknown is not None:
        heat[unknown] = UNKNOWN
        alpha[unknown] = 110
    if obstacles is not None:
        alpha[obstacles] = 0
    return _png(np.dstack([heat, alpha]))


UNKNOWN = (150, 150, 150)  # BGR: where a hazard has little evidence


def costmap_png(dom: ServedDomain, cm: Costmap, grid: np.ndarray, plan: PlanRecord | None) -> bytes:
    """The picture of ``grid`` (``cm``'s effective grid, zones rasterised) with its zones and, optionally, a plan."""
    canvas = Canvas(dom.world)
    canvas.overlay(grid)
    labels = []
    live = {z.id for z in cm.zones if z.active}
    zones = [z for z in cm.zones if z.id in live]
    for z in zones:
        labels.append((_zone(canvas, z), z.label or z.id, z))
    if plan is not None:
        for path in plan.candidate_paths[1:]:
            _path(canvas, path, OTHERS, 1)
        _path(canvas, plan.best.waypoints, CHOSEN, 3)
        for k, h in enumerate(plan.request.get("hideouts") or []):
            at = canvas.px(*h)
            r = canvas.radius(dom.config.reach_radius) + 3
            cv2.circle(canvas.image, at, r, HIDEOUT, 2, cv2.LINE_AA)
            if k == plan.best.hideout_index:
                cv2.circle(canvas.image, at, r + 5, CHOSEN, 2, cv2.LINE_AA)
            _text(canvas.image, str(k), (at[0] + r + 3, at[1] - r), 0.5, (255, 255, 255), boxed=True)
        start = canvas.px(*plan.best.waypoints[0])
        cv2.circle(canvas.image, start, 7, START, -1)
        cv2.circle(canvas.image, start, 7, INK, 1)
    for (x, y), text, z in labels:  # last, over the paths
        text = f"{text} ({'impassable' if z.impassable else f'cost {z.cost:g}'})"[:40]
        width = cv2.getTextSize(text, FONT, 0.45, 1)[0][0]
        _text(canvas.image, text, (x - width // 2, y), 0.45, (255, 255, 255), boxed=True)
    picture = np.concatenate([canvas.image, _panel(canvas.image.shape[0], cm, plan, zones)], axis=1)
    return _png(picture[..., ::-1])
