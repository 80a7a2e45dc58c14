"""A progress watchdog over a waypoint-following policy: the high level replans where the low level stalls.

A learned low level may leave its path and hide until the time-out: the penalty for standing off a waypoint is small
next to a detection's (method.md §4), and nothing in its reward or observation says that the horizon is near.
The watchdog counts, per episode, the steps since the engine last advanced the waypoint. After ``patience`` such
steps it asks ``replan`` (a ``WaypointProvider``) for a new path from where the evader stands now, with a seed
drawn from (episode seed, replan count), and the inner policy follows that one; the count starts again.

An episode that never stalls for ``patience`` steps is played exactly as by the inner policy alone: the watchdog
only reads the engine's state, and a learned actor's noise is drawn from (episode seed, step), not from its calls.
"""

from __future__ import annotations

import numpy as np

from ..engine import BatchedEngine
from ..envs import WaypointProvider
from . import Policy


def replan_seed(episode_seed: int, replan: int) -> int:
    """The path seed of an episode's ``replan``-th new path (1, 2, ...): independent of the first path's seed."""
    return int(np.random.SeedSequence([int(episode_seed), int(replan)]).generate_state(1, np.uint32)[0])


class ProgressWatchdog:
    def __init__(self, engine: BatchedEngine, inner: Policy, replan: WaypointProvider, patience: int) -> None:
        if not engine.with_waypoints:
            raise ValueError("the progress watchdog needs an engine with waypoints (waypoints=True)")
        if patience < 1:
            raise ValueError(f"patience must be at least 1 step, got {patience}")
        self.engine = engine
        self.inner = inner
        self.replan = replan
        self.patience = patience
        n = engine.batch_size
        self.seeds = np.zeros(n, dtype=np.int64)
        self.index = np.zeros(n, dtype=np.int64)
        self.last_advance = np.zeros(n, dtype=np.int64)
        self.replans = np.zeros(n, dtype=np.int64)  # new paths given to each episode so far

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        self.inner.reset(engine, indices, seeds)
        if seeds is not None:
            self.seeds[indices] = seeds
        s = engine.state
        self.index[indices] = s.wp_index[indices]
        self.last_advance[indices] = s.t[indices]
        self.replans[indices] = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        s = self.engine.state
        moved = s.wp_index != self.index
        self.last_advance[moved] = s.t[moved]
        stalled = np.flatnonzero(~s.done & (s.t - self.last_advance >= self.patience))
        for i in stalled:
            self.replans[i] += 1
            path = self.replan(s.evader_pos[i].copy(), s.hideouts[i].copy(),
                               replan_seed(self.seeds[i], self.replans[i]))
            self.engine.set_waypoints([i], path[None])
            self.last_advance[i] = s.t[i]
        self.index[:] = s.wp_index
        if stalled.size:
            obs = self.engine.obs  # the replanned episodes' observations now show their new waypoint
        return self.inner.act(obs)
