"""Playing a method on a batch of seeded episodes: the one code path of the CLI, the benchmark and the tests."""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from .domains import DomainConfig, get_domain
from .engine import BatchedEngine
from .policies import Policy, get_method


def prepare(domain: str | DomainConfig, view: str, method: str, seeds: Sequence[int],
            plugins: Sequence[str] = ()) -> tuple[BatchedEngine, Policy]:
    """An engine with one freshly reset episode per seed (waypoints set if the method uses them), and the policy."""
    for plugin in plugins:
        importlib.import_module(plugin)
    spec = get_method(method)
    engine = BatchedEngine(get_domain(domain), len(seeds), view=view,  # type: ignore[arg-type]
                           waypoints=spec.waypoints is not None)
    seed_arr = np.asarray(seeds, dtype=np.int64)
    engine.reset(seeds=seed_arr)
    if spec.waypoints is not None:
        provider = spec.waypoints(engine)
        s = engine.state
        paths = [provider(s.evader_pos[i].copy(), s.hideouts[i].copy(), int(seed)) for i, seed in enumerate(seeds)]
        engine.set_waypoints(np.arange(len(seeds)), np.stack(paths))
    policy = spec.factory(engine)
    policy.reset(engine, np.arange(len(seeds)), seed_arr)
    return engine, policy


def run_episodes(domain: str | DomainConfig, view: str, method: str, seeds: Sequence[int],
                 plugins: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Play one batch of episodes of a method to the end; one dict of metrics (and the seed) per episode."""
    engine, policy = prepare(domain, view, method, seeds, plugins)
    try:
        while not engine.state.done.all():
            engine.step_live(policy.act(engine.obs))
    finally:
        _close(policy)
    return [{"seed": int(seed), **engine.metrics(i)} for i, seed in enumerate(seeds)]


def _close(policy: Policy) -> None:
    close = getattr(policy, "close", None)  # a policy that holds outside resources (served episodes) frees them
    if close is not None:
        close()


def record_trails(domain: str | DomainConfig, view: str, method: str, seeds: Sequence[int],
                  plugins: Sequence[str] = ()) -> list[dict[str, Any]]:
    """The same episodes as ``run_episodes``, with where everyone was at every step: per episode its seed, the
    evader's positions (cells), the pursuers' positions per step, and the waypoints it followed (if any). What
    the console replays (``python -m sim.bench --trails N``)."""
    engine, policy = prepare(domain, view, method, seeds, plugins)
    s = engine.state
    evader = [[s.evader_pos[i].tolist()] for i in range(len(seeds))]
    pursuers = [[s.pursuer_pos[i].tolist()] for i in range(len(seeds))]
    try:
        while not s.done.all():
            live = ~s.done
            engine.step_live(policy.act(engine.obs))
            for i in np.flatnonzero(live):
                evader[i].append(s.evader_pos[i].tolist())
                pursuers[i].append(s.pursuer_pos[i].tolist())
    finally:
        _close(policy)
    return [{"seed": int(seed), "evader": evader[i], "pursuers": pursuers[i],
             "waypoints": s.waypoints[i].tolist() if engine.with_waypoints else None, **engine.metrics(i)}
            for i, seed in enumerate(seeds)]
