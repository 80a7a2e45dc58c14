"""Pictures of states and episodes with OpenCV: PNG frames and WebM (VP9) videos that browsers play.

Images are RGB uint8 with north up. Colours: terrain from dark green (c_v low, hard to see from) to pale (open),
land brown, obstacle mask grey, known hideouts red, unknown hideouts green, cameras blue, pursuers magenta/orange
with their current detection circle (r0 at the evader's commanded speed), the evader yellow with its trail,
waypoints cyan, and an optional costmap overlaid in a heat colour map.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .engine import BatchedEngine
from .world import World

PURSUER_COLOURS = [(230, 60, 230), (255, 150, 30), (255, 90, 90), (160, 90, 255)]


_BACKGROUNDS: dict[tuple[int, int], tuple[np.ndarray, float]] = {}


def _background(world: World, long_side: int) -> tuple[np.ndarray, float]:
    key = (id(world), long_side)
    if key not in _BACKGROUNDS:
        _BACKGROUNDS[key] = _draw_background(world, long_side)
    return _BACKGROUNDS[key]


def _draw_background(world: World, long_side: int) -> tuple[np.ndarray, float]:
    cfg = world.config
    scale = long_side / max(cfg.width, cfg.height)
    size = (max(1, int(round(cfg.width * scale))), max(1, int(round(cfg.height * scale))))
    cv_img = cv2.resize(world.visibility.T[::-1], size, interpolation=cv2.INTER_AREA)  # rows = y, north up
    dark = np.array([20, 90, 40], dtype=np.float32)
    light = np.array([225, 235, 205], dtype=np.float32)
    img = dark + (light - dark) * cv_img[..., None]
    if world.land is not None:
        land = cv2.resize(world.land.T[::-1].astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
        img[land] = (150, 110, 70)
    else:
        blocked = cv2.resize(world.blocked.T[::-1].astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
        img[blocked] = (120, 120, 120)
    return np.clip(img, 0, 255).astype(np.uint8), scale


class Canvas:
    """Map coordinates (cells, y up) to pixels."""

    def __init__(self, world: World, long_side: int = 800) -> None:
        bg, self.scale = _background(world, long_side)
        self.image = bg.copy()
        self.height_cells = world.config.height

    def px(self, x: float, y: float) -> tuple[int, int]:
        return int(round(x * self.scale)), int(round((self.height_cells - 1 - y) * self.scale))

    def radius(self, r: float) -> int:
        # at most a few times the image: OpenCV takes a C int, and a circle beyond the image draws nothing more
        return max(1, int(round(min(r * self.scale, 4.0 * max(self.image.shape[:2])))))

    def overlay(self, grid_rows_top: np.ndarray, alpha: float = 0.45) -> None:
        """Blend a costmap stored row-major with row 0 at the top of the map (values in [0, 1])."""
        h, w = self.image.shape[:2]
        g = cv2.resize(np.clip(grid_rows_top, 0.0, 1.0).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        heat = cv2.applyColorMap((g * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1]
        a = (alpha * (g > 0.01))[..., None]
        self.image = (self.image * (1 - a) + heat * a).astype(np.uint8)


def draw_state(engine: BatchedEngine, b: int, trail: np.ndarray | None = None,
               waypoints: np.ndarray | None = None, costmap: np.ndarray | None = None,
               long_side: int = 800) -> np.ndarray:
    """One episode's current state as an RGB image."""
    world, s, cfg = engine.world, engine.state, engine.config
    c = Canvas(world, long_side)
    if costmap is not None:
        c.overlay(costmap)
    for cam in world.cameras:
        x, y = c.px(cam.x, cam.y)
        cv2.rectangle(c.image, (x - 2, y - 2), (x + 2, y + 2), (40, 90, 230), -1)
    x, y = c.px(*s.start_camera[b])
    cv2.rectangle(c.image, (x - 2, y - 2), (x + 2, y + 2), (40, 90, 230), -1)
    for h in range(s.hideouts.shape[1]):
        colour = (220, 30, 30) if s.hideout_known[b, h] else (30, 200, 60)
        cv2.circle(c.image, c.px(*s.hideouts[b, h]), c.radius(cfg.reach_radius), colour, 2)
    wp = waypoints if waypoints is not None else (s.waypoints[b] if engine.with_waypoints else None)
    if wp is not None:
        pts = np.array([c.px(x, y) for x, y in wp], dtype=np.int32)
        cv2.polylines(c.image, [pts.reshape(-1, 1, 2)], False, (0, 220, 230), 1, cv2.LINE_AA)
        for p in pts:
            cv2.circle(c.image, tuple(int(v) for v in p), 3, (0, 220, 230), -1)
    if trail is not None and len(trail) > 1:
        pts = np.array([c.px(x, y) for x, y in trail], dtype=np.int32)
        cv2.polylines(c.image, [pts.reshape(-1, 1, 2)], False, (250, 230, 40), 2, cv2.LINE_AA)
    speed = s.last_action[b, 0]
    for u, p in enumerate(cfg.pursuers):
        colour = PURSUER_COLOURS[u % len(PURSUER_COLOURS)]
        bx, by = s.pursuer_pos[b, u]
        cv = world.visibility[int(bx), int(by)] if cfg.cv_at_detector else world.visibility[
            int(s.evader_pos[b, 0]), int(s.evader_pos[b, 1])]
        r0 = cfg.detection_gain * p.beta * cv * speed + cfg.detection_offset
        cv2.circle(c.image, c.px(bx, by), c.radius(r0), colour, 1, cv2.LINE_AA)
        cv2.circle(c.image, c.px(bx, by), 5, colour, -1)
    ex, ey = s.evader_pos[b]
    cv2.circle(c.image, c.px(ex, ey), 6, (250, 230, 40), -1)
    if s.detected_hs[b]:
        cv2.circle(c.image, c.px(ex, ey), 10, (255, 0, 0), 2)
    label = f"t={int(s.t[b])} det={int(s.detections[b])} score={s.score[b]:.0f}"
    cv2.putText(c.image, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(c.image, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return c.image


def write_png(path: str | Path, image: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image[..., ::-1]):
        raise OSError(f"could not write {path}")
    return path


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: int = 20) -> Path:
    """Write RGB frames to a WebM video (VP9), which browsers play in a ``<video>`` tag. (OpenCV's FFmpeg has no
    H.264 encoder, and its MPEG-4 Part 2 ``mp4v`` files play in no browser.) ``path`` must end in ``.webm``."""
    path = Path(path)
    if path.suffix != ".webm":
        raise ValueError(f"videos are WebM (VP9): give a .webm path, not {path.name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not frames:
        raise ValueError("no frames to write")
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"VP90"), fps, (w, h))
    if not writer.isOpened():
        raise OSError(f"OpenCV cannot open a video writer for {path}")
    try:
        for f in frames:
            writer.write(np.ascontiguousarray(f[..., ::-1]))
    finally:
        writer.release()
    return path


def draw_world(world: World, long_side: int = 900, paths: Sequence[np.ndarray] = ()) -> np.ndarray:
    """The static world as an RGB image: visibility, obstacles, cameras (known filled, unknown hollow), every
    hideout candidate (known red, unknown green), the spawn region (yellow) and optional waypoint paths (cyan)."""
    cfg = world.config
    c = Canvas(world, long_side)
    for cam in world.cameras:
        x, y = c.px(cam.x, cam.y)
        cv2.rectangle(c.image, (x - 3, y - 3), (x + 3, y + 3), (40, 90, 230), -1 if cam.known else 1)
    for hideouts, colour in ((cfg.hideouts_known, (220, 30, 30)), (cfg.hideouts_unknown, (30, 200, 60))):
        for h in hideouts:
            cv2.circle(c.image, c.px(*h), max(c.radius(cfg.reach_radius), 4), colour, 2)
    if cfg.spawn_polygon:
        corners = [c.px(x, y) for x, y in cfg.spawn_polygon]
    else:
        x0, x1, y0, y1 = cfg.spawn_box
        corners = [c.px(x0, y0), c.px(x1, y0), c.px(x1, y1), c.px(x0, y1)]
    cv2.polylines(c.image, [np.array(corners, np.int32).reshape(-1, 1, 2)], True, (250, 230, 40), 2, cv2.LINE_AA)
    for path in paths:
        pts = np.array([c.px(x, y) for x, y in path], dtype=np.int32)
        cv2.polylines(c.image, [pts.reshape(-1, 1, 2)], False, (0, 220, 230), 1, cv2.LINE_AA)
    return c.image
