"""Served methods for the benchmark: ``python -m sim.bench --server URL --methods served_diffusion_only,...``.

Each episode plans through the API at reset and asks the server for every action, so the benchmark measures what a
remote user gets. ``sim.bench --server`` loads this module by name and passes the URL in ``DRP_BENCH_SERVER``
(and an API key, if any, in ``DRP_API_KEY``).

- ``served_diffusion_only``: one path to a hideout drawn uniformly (the episode seed draws it and seeds the
  sampler, as in-process ``diffusion_only``), stepped by the served policy.
- ``served_diffusion_map``: 30 candidates over the three hideouts, the cheapest on the served default costmap
  (zones included), stepped by the served policy.
"""

from __future__ import annotations

import os

import numpy as np

from sim.engine import BatchedEngine
from sim.policies import Method, register

from .client import PlannerClient


class ServedPolicy:
    def __init__(self, engine: BatchedEngine, mode: str) -> None:
        url = os.environ.get("DRP_BENCH_SERVER")
        if not url:
            raise RuntimeError("served methods need the server's URL: run python -m sim.bench --server URL")
        self.engine = engine
        self.mode = mode
        self.client = PlannerClient(url, api_key=os.environ.get("DRP_API_KEY") or None)
        self.episodes: list[str | None] = [None] * engine.batch_size

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        s = engine.state
        domain = engine.config.name
        for k, i in enumerate(indices):
            seed = int(seeds[k]) if seeds is not None else int(i)
            start = tuple(map(float, s.evader_pos[i]))
            hideouts = [tuple(map(float, h)) for h in s.hideouts[i]]
            if self.mode == "only":
                target = hideouts[int(np.random.default_rng(seed).integers(len(hideouts)))]
                plan = self.client.plan(domain, start, [target], num_samples=1, seed=seed)
            else:
                plan = self.client.plan(domain, start, hideouts, num_samples=30, seed=seed)
            self.episodes[i] = self.client.create_episode(domain, view=engine.view, plan_id=plan.plan_id).episode_id

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = np.zeros((len(obs), 2))
        for i, eid in enumerate(self.episodes):
            if eid is None or self.engine.state.done[i]:
                continue
            a = self.client.step(eid, obs[i].tolist()).action
            out[i] = (a.speed, a.heading)
        return out


register(Method("served_diffusion_only", lambda e: ServedPolicy(e, "only"),
                description="diffusion_only through the API: planned and stepped by the server"))
register(Method("served_diffusion_map", lambda e: ServedPolicy(e, "map"),
                description="30 candidates selected on the served costmap, stepped by the server"))
