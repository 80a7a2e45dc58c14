"""Served methods for the benchmark: ``python -m sim.bench --server URL --methods diffusion_rl_map,...``.

Each episode plans through the API at reset and asks the server for every action (all running episodes' steps in one
``POST /v1/episodes/step`` a tick), so the benchmark measures what a remote user gets. ``sim.bench --server`` loads
this module by name, passes the URL in ``DRP_BENCH_SERVER`` (and an API key, if any, in ``DRP_API_KEY``) and plays
``served_<m>`` for every requested method ``m`` that has one.

- ``served_diffusion_rl``: one path to a hideout drawn uniformly (the episode seed draws it and seeds the sampler,
  as in-process ``diffusion_rl``), stepped by the served policy.
- ``served_diffusion_rl_map``: 30 candidates over the three hideouts, the cheapest on the served paper costmap
  (``<domain>-paper``, Algorithm 3; the default costmap where the server has none), stepped by the served policy;
- ``served_diffusion_rl_hazard``: the same 30 candidates, the cheapest on the served default costmap (the hazard);
- ``served_auto_rl_hazard``: ``planner: auto`` on the default costmap (the samples and the classical routes ranked
  together), as in-process ``auto_rl_hazard``.

The episodes are deleted from the server when the run ends (and when an index is reset). Served episodes are
created with the episode seed, so the served policy draws the same action noise as the
in-process one (``models.trained_actor.policy_noise``): the same seeds give the same numbers.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from sim.engine import BatchedEngine
from sim.policies import Method, register

from .client import PlannerClient
from .errors import NotFoundError, result_of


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
                plan = self.client.plan(domain, start, [target], num_samples=1, seed=seed, planner="diffusion")
            elif self.mode == "map":
                try:
                    plan = self.client.plan(domain, start, hideouts, num_samples=30, seed=seed, planner="diffusion",
                                            costmap_id=f"{domain}-paper")
                except NotFoundError:  # a server whose default is the paper's costmap serves no -paper copy
                    plan = self.client.plan(domain, start, hideouts, num_samples=30, seed=seed, planner="diffusion")
            else:
                plan = self.client.plan(domain, start, hideouts, num_samples=30, seed=seed,
                                        planner="diffusion" if self.mode == "hazard" else "auto")
            self._end(int(i))
            self.episodes[i] = self.client.create_episode(domain, view=engine.view, plan_id=plan.plan_id,
                                                          seed=seed).episode_id

    def _end(self, i: int) -> None:
        eid = self.episodes[i]
        if eid is not None:
            with contextlib.suppress(NotFoundError):  # retention removed it already
                self.client.end_episode(eid)
            self.episodes[i] = None

    def close(self) -> None:
        """The benchmark's episodes are over: delete them from the server, then close the connection."""
        for i in range(len(self.episodes)):
            self._end(i)
        self.client.close()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Every running episode's step in one call (``step_many``, the fastest way in for a batch: one request,
        one actor pass, one commit on the server); an entry's error is raised as the single step would raise it."""
        out = np.zeros((len(obs), 2))
        running = [i for i, eid in enumerate(self.episodes) if eid is not None and not self.engine.state.done[i]]
        if not running:
            return out
        results = self.client.step_many([(self.episodes[i], obs[i]) for i in running])  # type: ignore[misc]
        for i, r in zip(running, results, strict=True):
            a = result_of(r).action
            out[i] = (a.speed, a.heading)
        return out


for _name, _mode, _what in (("diffusion_rl", "only", "one path to a random hideout, stepped by the served policy"),
                            ("diffusion_rl_map", "map", "30 candidates selected on the served paper costmap, "
                             "stepped by the served policy"),
                            ("diffusion_rl_hazard", "hazard", "30 candidates selected on the served hazard, stepped "
                             "by the served policy"),
                            ("auto_rl_hazard", "auto", "planner auto on the served hazard, stepped by the served "
                             "policy")):
    register(Method(f"served_{_name}", lambda e, m=_mode: ServedPolicy(e, m), description=f"through the API: {_what}"))
