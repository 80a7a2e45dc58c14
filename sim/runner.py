"""Playing a method on a batch of seeded episodes: the one code path of the CLI, the benchmark, the service's
evaluations and the tests."""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .domains import DomainConfig, get_domain
from .engine import BatchedEngine
from .policies import Policy, get_method


@dataclass(frozen=True)
class Placement:
    """One plan played many times: every episode starts at ``start`` with these ``hideouts`` ((k, 2) cells, k from 1
    to the domain's hideout count) and follows ``waypoints`` ((num_waypoints, 2) cells), while the pursuers and the
    luck come from each episode's seed (``BatchedEngine.reset(starts=, hideouts=)``)."""

    start: np.ndarray
    hideouts: np.ndarray
    waypoints: np.ndarray

    @classmethod
    def of(cls, start: Any, hideouts: Any, waypoints: Any) -> Placement:
        """From points in any sequence form (lists of pairs, tuples, arrays), as float64 arrays."""
        return cls(start=np.asarray(start, dtype=np.float64),
                   hideouts=np.asarray(hideouts, dtype=np.float64).reshape(-1, 2),
                   waypoints=np.asarray(waypoints, dtype=np.float64))

    @classmethod
    def from_plan(cls, plan: dict[str, Any]) -> Placement:
        """From a stored plan as the API answers it (``GET /v1/plans/{id}``): its request's start and hideouts and
        its best path."""
        return cls.of(plan["request"]["start"], plan["request"]["hideouts"], plan["best"]["waypoints"])

    @classmethod
    def read(cls, path: str | Path) -> Placement:
        return cls.from_plan(json.loads(Path(path).read_text()))

    def fitted(self, slots: int) -> Placement:
        """At most ``slots`` hideouts (an episode holds the domain's drawn count; a plan may name up to 12): the one
        the path ends at first, then the others in their order."""
        if len(self.hideouts) <= slots:
            return self
        own = int(np.argmin(np.hypot(*(self.hideouts - self.waypoints[-1]).T)))
        order = [own] + [k for k in range(len(self.hideouts)) if k != own]
        return Placement(self.start, self.hideouts[order[:slots]], self.waypoints)


def placed_engine(domain: str | DomainConfig, view: str, seeds: Sequence[int] | np.ndarray,
                  placement: Placement) -> BatchedEngine:
    """An engine with one episode per seed, each placed and given the placement's waypoints (``fitted`` to the
    episode's hideout slots)."""
    n = len(seeds)
    engine = BatchedEngine(get_domain(domain), n, view=view, waypoints=True)  # type: ignore[arg-type]
    placement = placement.fitted(engine.state.hideouts.shape[1])
    engine.reset(seeds=np.asarray(seeds, dtype=np.int64), starts=np.repeat(placement.start[None], n, axis=0),
                 hideouts=np.repeat(placement.hideouts[None], n, axis=0))
    engine.set_waypoints(np.arange(n), np.repeat(placement.waypoints[None], n, axis=0))
    return engine


def prepare(domain: str | DomainConfig, view: str, method: str, seeds: Sequence[int],
            plugins: Sequence[str] = (), placement: Placement | None = None) -> tuple[BatchedEngine, Policy]:
    """An engine with one freshly reset episode per seed (waypoints set if the method uses them), and the policy.
    With ``placement`` every episode is placed, and a method that follows waypoints follows the placement's
    instead of planning its own."""
    for plugin in plugins:
        importlib.import_module(plugin)
    spec = get_method(method)
    seed_arr = np.asarray(seeds, dtype=np.int64)
    if placement is not None:
        if spec.waypoints is None:
            raise ValueError(f"method {method!r} follows no waypoints: a placement's path means nothing to it")
        engine = placed_engine(domain, view, seed_arr, placement)
    else:
        engine = BatchedEngine(get_domain(domain), len(seeds), view=view,  # type: ignore[arg-type]
                               waypoints=spec.waypoints is not None)
        engine.reset(seeds=seed_arr)
        if spec.waypoints is not None:
            provider = spec.waypoints(engine)
            s = engine.state
            paths = [provider(s.evader_pos[i].copy(), s.hideouts[i].copy(), int(seed))
                     for i, seed in enumerate(seeds)]
            engine.set_waypoints(np.arange(len(seeds)), np.stack(paths))
    policy = spec.factory(engine)
    policy.reset(engine, np.arange(len(seeds)), seed_arr)
    return engine, policy


class Acting(Protocol):
    def act(self, obs: np.ndarray) -> np.ndarray: ...


def step_to_end(engine: BatchedEngine, policy: Acting, stop: Callable[[], bool] | None = None) -> np.ndarray:
    """Step every episode of ``engine`` to its end; returns each episode's first detected step (-1: never). With
    ``stop`` (a callable), it is asked before every step and the play ends early when it says so."""
    s = engine.state
    first = np.full(engine.batch_size, -1, np.int64)
    while not s.done.all():
        if stop is not None and stop():
            break
        engine.step_live(policy.act(engine.obs))
        new = (first < 0) & (s.detections > 0)
        first[new] = s.t[new]
    return first


def run_episodes(domain: str | DomainConfig, view: str, method: str, seeds: Sequence[int],
                 plugins: Sequence[str] = (), placement: Placement | None = None) -> list[dict[str, Any]]:
    """Play one batch of episodes of a method to the end; one dict of metrics (and the seed) per episode."""
    engine, policy = prepare(domain, view, method, seeds, plugins, placement)
    try:
        step_to_end(engine, policy)
    finally:
        _close(policy)
    return [{"seed": int(seed), **engine.metrics(i)} for i, seed in enumerate(seeds)]


def _close(policy: Policy) -> None:
    close = getattr(policy, "close", None)  # a policy that holds outside resources (served episodes) frees them
    if close is not None:
        close()


def record(engine: BatchedEngine, policy: Acting) -> list[dict[str, Any]]:
    """Play ``engine``'s episodes to the end keeping where everyone was at every step: per episode the evader's
    positions (cells), the pursuers' positions and detection radii per step (0: not looking), every detected step
    (its step and which pursuers saw the evader), the waypoints it followed (if any) and its metrics."""
    s = engine.state
    n = engine.batch_size
    evader = [[s.evader_pos[i].tolist()] for i in range(n)]
    pursuers = [[s.pursuer_pos[i].tolist()] for i in range(n)]
    radii: list[list[list[float]]] = [[[0.0] * s.pursuer_pos.shape[1]] for _ in range(n)]
    events: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    while not s.done.all():
        live = ~s.done
        before = s.detections.copy()
        engine.step_live(policy.act(engine.obs))
        for i in np.flatnonzero(live):
            evader[i].append(s.evader_pos[i].tolist())
            pursuers[i].append(s.pursuer_pos[i].tolist())
            radii[i].append(s.pursuer_radius[i].tolist())
            if s.detections[i] > before[i]:
                events[i].append({"step": int(s.t[i]), "pursuers": np.flatnonzero(s.detected_pursuer[i]).tolist()})
    return [{"evader": evader[i], "pursuers": pursuers[i], "radii": radii[i], "detections_at": events[i],
             "waypoints": s.waypoints[i].tolist() if engine.with_waypoints else None, **engine.metrics(i)}
            for i in range(n)]


def record_trails(domain: str | DomainConfig, view: str, method: str, seeds: Sequence[int],
                  plugins: Sequence[str] = (), placement: Placement | None = None) -> list[dict[str, Any]]:
    """The same episodes as ``run_episodes``, with where everyone was at every step (``record``), per episode
    with its seed. What the console replays (``python -m sim.bench --trails N``)."""
    engine, policy = prepare(domain, view, method, seeds, plugins, placement)
    try:
        trails = record(engine, policy)
    finally:
        _close(policy)
    return [{"seed": int(seed), **trail} for seed, trail in zip(seeds, trails, strict=True)]
