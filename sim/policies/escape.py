"""A*(escape) and RRT*(escape): a global planner plus the scripted escape behaviour tree (baselines.md §3-§4).

Distances and speeds are the Prisoner values times ``scale`` (evader speed / 15: 1 for Prisoner, 2 for Narco).
[O] choices where the spec is silent: 'evading' is cleared whenever a branch follows the planner again, and the
planner replans whenever following resumes after a non-following step (its queue is open-loop, so an old queue would
start from the wrong cell).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..engine import BatchedEngine
from .astar import AStarGrid, plan_astar, walk_actions
from .common import ObservationReader, Seen, heading_to, nearest_in_box, window_counts, wrap_straight

Planner = Callable[[np.ndarray, np.ndarray, int], np.ndarray]  # (start, goal, plan seed) -> path (k, 2)


@dataclass(frozen=True)
class EscapeConfig:
    scale: float = 1.0
    heli_proxy: float = 2000.0
    party_proxy: float = 1000.0
    slow: float = 7.5
    patch_box: int = 250
    fallback: tuple[float, float] = (1500.0, 1500.0)
    patch_min_count: int = 3  # A*(escape): a 6x6 window with more than 2 dark cells; RRT*(escape): >= 18
    forest_min_count: int = 18  # "dense forest": more than 17 of the 36 cells are dark
    # [O] The reference's straight moves (to the closest known hideout, when both pursuers are near) ignore land:
    # in Prisoner nothing but the mountain is in the way, and its wrapper handles that. In a world with obstacles of
    # its own they pin the evader against the first wall, so there a blocked straight line becomes the planner's
    # route instead. Off for the paper domains, which keep the reference's behaviour.
    detour_blocked_straight: bool = False

    @classmethod
    def for_engine(cls, engine: BatchedEngine, patch_min_count: int) -> EscapeConfig:
        cfg = engine.config
        s = cfg.evader_speed / 15.0
        fx, fy = 1500.0 / 2428.0 * cfg.width, 1500.0 / 2428.0 * cfg.height
        return cls(scale=s, heli_proxy=2000.0 * s, party_proxy=1000.0 * s, slow=7.5 * s, patch_box=int(250 * s),
                   fallback=(round(fx), round(fy)), patch_min_count=patch_min_count,
                   detour_blocked_straight=bool(cfg.obstacles))


@dataclass
class _Episode:
    queue: deque = field(default_factory=deque)
    tracked: deque = field(default_factory=lambda: deque(maxlen=200))
    following: bool = False
    evading: bool = False
    almost_evaded: bool = False
    heading: float = 0.0
    plans: int = 0
    seed: int = 0


class EscapePolicy:
    """Batched over episodes; each episode runs its own behaviour-tree state."""

    near_mountain_straight = False  # RRT*(escape) moves straight to the hideout near the mountain

    def __init__(self, engine: BatchedEngine, planner: Planner, cfg: EscapeConfig) -> None:
        self.engine = engine
        self.world = engine.world
        self.reader = ObservationReader.for_engine(engine)
        self.planner = planner
        self.cfg = cfg
        counts = _counts_cache(engine)
        self.dense = counts >= cfg.forest_min_count
        self.patch = counts >= cfg.patch_min_count
        self.heli = self.reader.names.index(engine.config.pursuers[0].name)
        self.party = 1 if len(engine.config.pursuers) > 1 else 0
        self.episodes = [_Episode() for _ in range(engine.batch_size)]
        # The reference stands still within 50 cells (x scale) of a hideout, inside its reach radius (61 in Prisoner,
        # 120 in Narco at scale 2). A world whose reach radius is smaller would strand the evader short of its
        # hideout for good, so there it stops at half the radius, where the episode has already ended.
        reach = engine.config.reach_radius
        self.stop = 50.0 * cfg.scale if 50.0 * cfg.scale < reach else 0.5 * reach

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        for k, i in enumerate(indices):
            self.episodes[i] = _Episode(seed=int(seeds[k]) if seeds is not None else int(i))

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = np.zeros((len(obs), 2))
        for i in range(len(obs)):
            if self.engine.state.done[i]:
                continue
            out[i] = self._act_one(self.episodes[i], self.reader.read(obs[i]))
        return out

    # ------------------------------------------------------------------ the tree
    def _act_one(self, ep: _Episode, seen: Seen) -> tuple[float, float]:
        c, p = self.cfg, seen.position
        d_heli = _dist(seen, self.heli)
        d_party = _dist(seen, self.party)
        heli = d_heli < c.heli_proxy
        party = d_party < c.party_proxy
        ep.tracked.append(1 if (heli or party) else 0)
        recent10 = sum(list(ep.tracked)[-10:])
        recent100 = sum(list(ep.tracked)[-100:])
        unknown = seen.hideouts[~seen.known]
        known = seen.hideouts[seen.known]
        closest_unknown = unknown[np.argmin(np.hypot(*(unknown - p).T))]
        closest_known = known[np.argmin(np.hypot(*(known - p).T))]
        if heli and party and recent100 > 50:  # branch 2 (branch 1 needs a known camera: none exist)
            return self._straight(ep, seen, closest_known, c.slow)
        if heli and recent10 >= 7:
            return self._evade(ep, seen, d_heli, 100 * c.scale, 50 * c.scale, 5 * c.scale, closest_unknown,
                               closest_known)
        if party and recent10 >= 7:
            return self._evade(ep, seen, d_party, 50 * c.scale, 20 * c.scale, 2 * c.scale, closest_unknown,
                               closest_known)
        return self._follow(ep, seen, closest_unknown)

    def _evade(self, ep: _Episode, seen: Seen, dist: float, far: float, near: float, start_speed: float,
               closest_unknown: np.ndarray, closest_known: np.ndarray) -> tuple[float, float]:
        c, p = self.cfg, seen.position
        dense = bool(self.dense[int(p[0]), int(p[1])])
        if dist > far or (dense and dist > near):
            return self._follow(ep, seen, closest_unknown)
        ep.following = False
        if ep.evading and dense and not ep.almost_evaded:
            others = [h for h in seen.hideouts[~seen.known] if not np.array_equal(h, closest_unknown)]
            target = others[0] if others else closest_unknown
            ep.heading = heading_to(p, target)
            ep.almost_evaded = True
            return self._wrap(seen, 1.0 * c.scale, ep.heading)
        if ep.evading:
            if sum(ep.tracked) > 180:
                return self._straight(ep, seen, closest_known, c.slow)
            return self._wrap(seen, c.slow, ep.heading)
        ep.evading = True
        patch = nearest_in_box(self.patch, p, c.patch_box)
        target = patch + 3.0 if patch is not None else np.asarray(c.fallback, dtype=np.float64)
        ep.heading = heading_to(p, target)
        return self._wrap(seen, start_speed, ep.heading)

    def _follow(self, ep: _Episode, seen: Seen, target: np.ndarray, detour: bool = False) -> tuple[float, float]:
        p = seen.position
        ep.evading = ep.almost_evaded = False
        if self.near_mountain_straight and not detour:
            for circ in self.world.config.circles:
                if math.dist(p, circ.center) <= 150.0:
                    return self._straight(ep, seen, target, self.cfg.slow)
        if not ep.following or not ep.queue:
            path = self.planner(p, target, ep.seed * 1000 + ep.plans)
            ep.plans += 1
            ep.queue = deque(walk_actions(path, p, self.engine.config.evader_speed))
            ep.following = True
        if not ep.queue:  # already there
            return 0.0, 0.0
        return ep.queue.popleft()

    def _straight(self, ep: _Episode, seen: Seen, target: np.ndarray, speed: float) -> tuple[float, float]:
        if self.cfg.detour_blocked_straight and self._blocked(seen.position, target):
            return self._follow(ep, seen, target, detour=True)
        ep.following = False
        return self._wrap(seen, speed, heading_to(seen.position, target))

    def _blocked(self, p: np.ndarray, target: np.ndarray) -> bool:
        """Whether the straight segment to ``target`` crosses an obstacle cell (sampled every 2 cells)."""
        land = self.world.land
        if land is None:
            return False
        n = max(2, int(math.dist(p, target) / 2.0))
        xs = np.clip(np.linspace(p[0], target[0], n).astype(int), 0, land.shape[0] - 1)
        ys = np.clip(np.linspace(p[1], target[1], n).astype(int), 0, land.shape[1] - 1)
        return bool(land[xs, ys].any())

    def _wrap(self, seen: Seen, speed: float, heading: float) -> tuple[float, float]:
        p = seen.position
        closest = seen.hideouts[np.argmin(np.hypot(*(seen.hideouts - p).T))]
        return wrap_straight(self.world, p, closest, speed, heading, self.cfg.slow, stop=self.stop)


def _dist(seen: Seen, u: int) -> float:
    q = seen.pursuers[u]
    return math.inf if np.isnan(q[0]) else math.dist(q, seen.position)


_COUNTS: dict[int, np.ndarray] = {}
_GRIDS: dict[int, AStarGrid] = {}


def _counts_cache(engine: BatchedEngine) -> np.ndarray:
    key = id(engine.world)
    if key not in _COUNTS:
        _COUNTS[key] = window_counts(engine.world)
    return _COUNTS[key]


def astar_grid(engine: BatchedEngine) -> AStarGrid:
    key = id(engine.world)
    if key not in _GRIDS:
        _GRIDS[key] = AStarGrid.from_world(engine.world)
    return _GRIDS[key]


def astar_escape(engine: BatchedEngine) -> EscapePolicy:
    grid = astar_grid(engine)
    return EscapePolicy(engine, lambda s, g, seed: plan_astar(grid, s, g), EscapeConfig.for_engine(engine, 3))
