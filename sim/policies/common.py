"""What the scripted evaders share: reading observations, the dark-cell maps, the straight-line wrapper."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..domains import DomainConfig
from ..engine import BatchedEngine
from ..engine.layout import ObservationLayout
from ..world import World


@dataclass
class Seen:
    """One episode's observation, decoded into cells."""

    position: np.ndarray  # (2,)
    hideouts: np.ndarray  # (k, 2) absolute
    known: np.ndarray  # (k,) bool
    last_speed: float
    last_heading: float
    pursuers: np.ndarray  # (P, 2) absolute positions (NaN when unseen in the local view)
    velocities: np.ndarray  # (P, 2) last step vectors (NaN when unseen)


class ObservationReader:
    """Decodes the evader observation with a domain's layout (so it works for every domain): the one decoder of the
    scripted evaders (``read``) and of the service's episodes (``position``, ``with_waypoint``)."""

    def __init__(self, cfg: DomainConfig, layout: ObservationLayout) -> None:
        self.config, self.layout = cfg, layout
        self.scale = np.asarray(cfg.obs_scale, dtype=np.float64)
        self.max_speed = cfg.evader_speed
        self.hideouts = [layout.slice(f"hideout_{h}") for h in range(cfg.n_known_drawn + cfg.n_unknown_drawn)]
        self.position_slice = layout.slice("position")
        self.last_action = layout.slice("last_action")
        self.pursuers = [layout.slice(p.name) for p in cfg.pursuers]
        self.names = [p.name for p in cfg.pursuers]
        # The same observation with the waypoint block (the low level's input): same blocks, same order.
        blocks = dict(layout.blocks)
        self.with_waypoint_layout = ObservationLayout.for_domain(
            cfg, waypoints=True, num_cameras_known=blocks.get("known_cameras", 0) // 2)
        self.size, self.size_with_waypoint = layout.size, self.with_waypoint_layout.size
        self._waypoint_at = None if "waypoint" in blocks else self.with_waypoint_layout.slice("waypoint").start

    @classmethod
    def for_engine(cls, engine: BatchedEngine) -> ObservationReader:
        return cls(engine.config, engine.layout)

    @classmethod
    def for_domain(cls, cfg: DomainConfig) -> ObservationReader:
        """The reader of a domain's plain observation (no waypoint), as served episodes send it."""
        return cls(cfg, ObservationLayout.for_domain(cfg, waypoints=False))

    def position(self, obs: np.ndarray) -> np.ndarray:
        """The evader's cell in an observation (or in each row of a stack of them): positions are integers in the
        simulator, the float32 observation rounds them."""
        return np.rint(obs[..., self.position_slice].astype(np.float64) * self.scale)

    def with_waypoint(self, obs: np.ndarray, waypoint: np.ndarray) -> np.ndarray:
        """An observation (or a stack, with a waypoint per row) with the waypoint's offset from the evader inserted
        where the low level expects it."""
        if self._waypoint_at is None:
            raise ValueError("this observation already has a waypoint block")
        at = self._waypoint_at
        rel = (np.asarray(waypoint, dtype=np.float64) - self.position(obs)) / self.scale
        return np.concatenate([obs[..., :at], rel, obs[..., at:]], axis=-1).astype(np.float32)

    def read(self, obs: np.ndarray) -> Seen:
        p = self.position(obs)
        hs = np.array([obs[s][1:3] for s in self.hideouts], dtype=np.float64) * self.scale + p
        known = np.array([obs[s][0] > 0.5 for s in self.hideouts])
        la = obs[self.last_action].astype(np.float64)
        pos = np.full((len(self.pursuers), 2), np.nan)
        vel = np.full((len(self.pursuers), 2), np.nan)
        for u, s in enumerate(self.pursuers):
            block = obs[s].astype(np.float64)
            if not np.all(block == -1.0):
                pos[u] = np.rint(block[:2] * self.scale + p)
                vel[u] = block[2:] * self.scale
        return Seen(p, np.rint(hs), known, la[0] * self.max_speed, la[1] * math.pi, pos, vel)


def window_counts(world: World, threshold: float = 0.4, size: int = 6) -> np.ndarray:
    """For every cell (x, y), how many cells of [x-3, x+3) × [y-3, y+3) have c_v below the threshold."""
    dark = (world.visibility < threshold).astype(np.int32)
    w, h = dark.shape
    half = size // 2
    integral = np.zeros((w + size + 1, h + size + 1), dtype=np.int32)
    integral[half + 1: half + 1 + w, half + 1: half + 1 + h] = dark
    integral = integral.cumsum(0).cumsum(1)
    x0 = np.arange(w)[:, None]
    y0 = np.arange(h)[None, :]
    # window rows x-3..x+2 map to padded indices x..x+5 (padding of 3)
    total = integral[x0 + size, y0 + size] - integral[x0, y0 + size] - integral[x0 + size, y0] + integral[x0, y0]
    return total.astype(np.uint8)


def nearest_in_box(mask: np.ndarray, p: np.ndarray, box: int) -> np.ndarray | None:
    """The mask cell nearest to p within the square p ± box, or None."""
    x, y = int(p[0]), int(p[1])
    x0, x1 = max(x - box, 0), min(x + box + 1, mask.shape[0])
    y0, y1 = max(y - box, 0), min(y + box + 1, mask.shape[1])
    xs, ys = np.nonzero(mask[x0:x1, y0:y1])
    if xs.size == 0:
        return None
    d = (xs + x0 - x) ** 2 + (ys + y0 - y) ** 2
    k = int(np.argmin(d))
    return np.array([xs[k] + x0, ys[k] + y0], dtype=np.float64)


def heading_to(p: np.ndarray, target: np.ndarray) -> float:
    return math.atan2(target[1] - p[1], target[0] - p[0])


def wrap_straight(world: World, p: np.ndarray, target_hideout: np.ndarray, speed: float, heading: float,
                  slow: float, radius: float = 150.0, inner: float = 140.0, stop: float = 50.0) -> tuple[float, float]:
    """The mountain wrapper of straight-line actions (baselines.md §3): near a circle obstacle move at ``slow``
    straight away from it (inside ``inner``) or along its tangent; within ``stop`` of the hideout, stand still."""
    if math.dist(p, target_hideout) <= stop:
        return 0.0, heading
    nxt = p + speed * np.array([math.cos(heading), math.sin(heading)])
    for c in world.config.circles:
        m = np.asarray(c.center)
        if math.dist(nxt, m) < radius:
            away = math.atan2(p[1] - m[1], p[0] - m[0])
            if math.dist(nxt, m) < inner:
                return slow, away
            base = math.atan2(m[1] - p[1], m[0] - p[0])
            options = (base + math.pi / 2, base - math.pi / 2)
            tangent = min(options, key=lambda a: abs(math.remainder(a - heading, 2 * math.pi)))
            return slow, tangent
    return speed, heading
