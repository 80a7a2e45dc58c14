"""Velocity-obstacle evader (baselines.md §5): A* to a random hideout, VO headings when a pursuer is close."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..engine import BatchedEngine
from .astar import plan_astar, walk_actions
from .common import ObservationReader, Seen
from .escape import astar_grid


@dataclass
class _Episode:
    rng: np.random.Generator
    queue: deque = field(default_factory=deque)
    following: bool = False
    empty_cones: bool = False


class VelocityObstaclePolicy:
    """[O] the heading cones are handled on the circle (wrap-around) and the rejection sampling is bounded."""

    def __init__(self, engine: BatchedEngine) -> None:
        s = engine.config.evader_speed / 15.0
        self.engine = engine
        self.grid = astar_grid(engine)
        self.reader = ObservationReader.for_engine(engine)
        self.max_speed = engine.config.evader_speed
        self.danger = np.array([1500.0 * s if k == 0 else 500.0 * s for k in range(len(engine.config.pursuers))])
        self.horizon = 15.0
        self.radius = 300.0 * s
        self.episodes = [_Episode(np.random.default_rng(i)) for i in range(engine.batch_size)]

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        for k, i in enumerate(indices):
            seed = int(seeds[k]) if seeds is not None else int(i)
            self.episodes[i] = _Episode(np.random.default_rng([seed, 0x70]))

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = np.zeros((len(obs), 2))
        for i in range(len(obs)):
            if not self.engine.state.done[i]:
                out[i] = self._act_one(self.episodes[i], self.reader.read(obs[i]))
        return out

    def _follow(self, ep: _Episode, seen: Seen, replan: bool) -> tuple[float, float]:
        if replan or not ep.queue:
            target = seen.hideouts[ep.rng.integers(len(seen.hideouts))]
            ep.queue = deque(walk_actions(plan_astar(self.grid, seen.position, target), seen.position,
                                          self.max_speed))
        ep.following = True
        return ep.queue.popleft() if ep.queue else (0.0, 0.0)

    def cones(self, seen: Seen) -> list[tuple[float, float]] | None:
        """Forbidden heading intervals (centre, half-width); None when a pursuer is already inside the radius."""
        p = seen.position
        v_e = seen.last_speed * np.array([math.cos(seen.last_heading), math.sin(seen.last_heading)])
        out = []
        for u in range(len(seen.pursuers)):
            if np.isnan(seen.pursuers[u, 0]):
                continue
            q = seen.pursuers[u] - p
            dist = math.hypot(q[0], q[1])
            if dist < self.radius:
                return None
            w = v_e - seen.velocities[u]
            ww = float(w @ w)
            if ww <= 0:
                continue
            tau = float(q @ w) / ww
            miss = math.hypot(*(q - tau * w))
            if 0 < tau < self.horizon and miss < self.radius:
                out.append((math.atan2(q[1], q[0]), math.asin(self.radius / dist)))
        return out

    def _act_one(self, ep: _Episode, seen: Seen) -> tuple[float, float]:
        d = np.hypot(*(seen.pursuers - seen.position).T)
        in_danger = bool(np.any(np.nan_to_num(d, nan=np.inf) < self.danger))
        if not in_danger:
            replan = not ep.following  # returning from VO mode: replan first
            ep.empty_cones = False
            return self._follow(ep, seen, replan)
        cones = self.cones(seen)
        if not cones:  # none forbidden, or emptied because a pursuer is already too close
            replan = not ep.empty_cones
            ep.empty_cones = True
            return self._follow(ep, seen, replan)
        ep.empty_cones = False
        ep.following = False
        for _ in range(1000):
            heading = ep.rng.uniform(0.0, 2.0 * math.pi)
            speed = ep.rng.uniform(0.0, self.max_speed)
            if all(abs(math.remainder(heading - c, 2.0 * math.pi)) > half for c, half in cones):
                return speed, math.remainder(heading, 2.0 * math.pi)
        return self._follow(ep, seen, True)
