"""Learned methods for ``python -m sim.bench --plugin models.learned_methods`` (all from the shipped checkpoints).

- ``diffusion_only`` (baselines.md §6): one diffusion path per episode, to a hideout drawn uniformly from the
  episode's three (both seeded by the episode seed), followed at full speed by the scripted waypoint follower.
- ``diffusion_rl``: the same path, followed by the trained SAC low level (the hierarchy of the paper).
- ``diffusion_rl_map``: 30 diffusion paths (10 per hideout, one batch, seeded by the episode), the lowest-cost valid
  one on the domain's learned costmap (``models.path_scoring.select``, the service's scoring), followed by SAC.
- ``sac``, ``ddpg``: the RL-only baselines, no waypoints, trained on the 'rl' reward.
- ``diffusion_rl_det``, ``diffusion_rl_map_det``: the same with the actor's mean action instead of a sample.
- ``diffusion_rl_replan``, ``diffusion_rl_map_replan`` (our option): the same, with a progress watchdog
  (``sim.policies.watchdog``): after ``REPLAN_PATIENCE`` steps without reaching a waypoint, the method's own high
  level plans again from where the evader stands (one path to a random hideout; the cheapest of 30).
- ``diffusion_rl_hazard``: Diffusion-RL-Map ranking its 30 paths by the hazard costmap's objective (expected
  detections plus a price per step, ``models.hazard``) instead of Algorithm 3's cost;
- ``classical_rl_hazard``: the classical planner's cheapest route on the hazard, followed by SAC;
- ``auto_rl_hazard``: what the service's ``planner: auto`` answers: the 30 diffusion paths and the classical routes
  pooled and ranked by the hazard objective (``models.planners.choose``), followed by SAC;
- ``diffusion_rl_map_old_costmap`` (Table II): ``diffusion_rl_map`` on a variant (new cameras), selecting on the
  costmap of the domain whose models the variant reuses, i.e. the costmap built under the original cameras.

On a variant (``DomainConfig.models_from``) the planner and the actors are the original domain's, unchanged; only
the costmap is the variant's own.

Learned actors act stochastically as the spec's evaluation does (method.md §4), with the noise drawn from
(episode seed, step) so each episode is reproducible alone, in any batch, and through the service.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Protocol

import numpy as np

from sim.domains import get_domain
from sim.engine import BatchedEngine
from sim.envs import WaypointProvider, vector_to_polar
from sim.policies import Method, register
from sim.policies.follower import WaypointFollower
from sim.policies.watchdog import ProgressWatchdog

from . import diffusion_waypoints, shipped_planner
from .costmap import load_costmap
from .hazard import Hazard, load_hazard
from .path_scoring import select
from .planners import ClassicalProposer, DiffusionProposer, Planner, PlanQuery, choose
from .trained_actor import LoadedActor, load_actor, policy_noise

# Steps without reaching a waypoint before the replanning methods plan again: chosen on the validation seeds
# (2,000,001+, local view), benchmarks/RESULTS.md "Diffusion-RL replans where it stalls".
REPLAN_PATIENCE = 90


@lru_cache(maxsize=16)
def shipped_actor(domain: str, view: str, role: str) -> LoadedActor:
    return load_actor(domain, view, role)


class Acts(Protocol):
    """What acts for a ``LearnedEvader``: a shipped actor, or what the service serves in its place (its scripted
    stand-in ignores the noise)."""

    def act_vectors(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray: ...


class LearnedEvader:
    """A shipped actor as a simulator policy: (B, obs) -> (B, (speed, heading)). ``actor``: another one to act
    with (the service's evaluations give the one it serves), else the shipped one of the engine's domain."""

    def __init__(self, engine: BatchedEngine, role: str = "low_level", deterministic: bool = False,
                 actor: Acts | None = None) -> None:
        self.engine = engine
        self.actor = actor if actor is not None else shipped_actor(engine.config.model_domain, engine.view, role)
        if getattr(self.actor, "with_waypoint", engine.with_waypoints) != engine.with_waypoints:
            raise ValueError(f"the {role} actor was trained {'without' if engine.with_waypoints else 'with'} "
                             "waypoints; build the engine to match")
        self.deterministic = deterministic or getattr(self.actor, "kind", None) == "ddpg"
        self.seeds = np.zeros(engine.batch_size, dtype=np.int64)

    def reset(self, engine: BatchedEngine, indices: np.ndarray, seeds: np.ndarray | None = None) -> None:
        if seeds is not None:
            self.seeds[indices] = seeds

    def act(self, obs: np.ndarray) -> np.ndarray:
        noise = None if self.deterministic else policy_noise(self.seeds, self.engine.state.t)
        return vector_to_polar(self.actor.act_vectors(obs, noise), self.engine.config.evader_speed)


def SacFollower(engine: BatchedEngine) -> LearnedEvader:  # noqa: N802  (a policy factory, named like a class)
    return LearnedEvader(engine, "low_level")


def replanning(high_level: Callable[[BatchedEngine], WaypointProvider],
               patience: int = REPLAN_PATIENCE) -> Callable[[BatchedEngine], ProgressWatchdog]:
    """The SAC low level on ``high_level``'s paths, which plans again after ``patience`` steps without a
    waypoint (the ``*_replan`` methods; ``benchmarks/replan_patience.py`` tries other patiences)."""
    return lambda engine: ProgressWatchdog(engine, SacFollower(engine), high_level(engine), patience)


def _diffusion(engine: BatchedEngine) -> WaypointProvider:
    return diffusion_waypoints(engine.config.model_domain)


def map_waypoints(domain: str, per_hideout: int = 10, costmap_domain: str | None = None) -> WaypointProvider:
    """Diffusion-RL-Map's high level: ``per_hideout`` paths to each hideout in one batch, the best on the learned
    costmap of ``costmap_domain`` (default: the domain's own; the planner is always the one it reuses)."""
    planner = shipped_planner(get_domain(domain).model_domain)
    grid, resolution, _ = load_costmap(costmap_domain or domain)

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        out = planner.sample(start, hideouts, per_hideout * len(hideouts), seed=seed)
        return out.paths[select(out.paths, out.valid, grid, resolution, out.clearance)]

    return provider


def hazard_waypoints(domain: str, planners: tuple[str, ...], per_hideout: int = 10,
                     hazard: Hazard | None = None) -> WaypointProvider:
    """The high level of the hazard methods: ``planners`` (``diffusion``, ``classical`` or both) propose, and the
    lowest hazard objective among the valid candidates wins (``models.planners.choose``, the service's rule), on
    ``hazard`` (default: the domain's shipped one)."""
    cfg = get_domain(domain)
    diffusion = shipped_planner(cfg.model_domain)
    hazard = hazard if hazard is not None else load_hazard(domain)[0]
    made: dict[str, Planner] = {"diffusion": DiffusionProposer(diffusion),
                                "classical": ClassicalProposer(diffusion.geometry, diffusion.num_waypoints,
                                                               hazard.route_surface(diffusion.geometry))}

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        query = PlanQuery(start=start, hideouts=hideouts, num_samples=per_hideout * len(hideouts), seed=seed)
        picked = choose([made[name].propose([query])[0] for name in planners], hazard.objective)
        return picked.paths[picked.best]

    return provider


def _hazard(*planners: str) -> Callable[[BatchedEngine], WaypointProvider]:
    return lambda engine: hazard_waypoints(engine.config.name, planners)


def _map(engine: BatchedEngine) -> WaypointProvider:
    return map_waypoints(engine.config.name)


def _map_old_costmap(engine: BatchedEngine) -> WaypointProvider:
    return map_waypoints(engine.config.name, costmap_domain=engine.config.model_domain)


register(Method("diffusion_only", WaypointFollower, waypoints=_diffusion,
                description="one diffusion path to a random hideout, followed at full speed"))
register(Method("diffusion_rl", SacFollower, waypoints=_diffusion,
                description="one diffusion path to a random hideout, followed by the SAC low level"))
register(Method("diffusion_rl_map", SacFollower, waypoints=_map,
                description="30 diffusion paths, the cheapest on the learned costmap, followed by SAC"))
register(Method("diffusion_rl_hazard", SacFollower, waypoints=_hazard("diffusion"),
                description="30 diffusion paths, the least expected detections on the hazard, followed by SAC"))
register(Method("classical_rl_hazard", SacFollower, waypoints=_hazard("classical"),
                description="the classical planner's route on the hazard costmap, followed by SAC"))
register(Method("auto_rl_hazard", SacFollower, waypoints=_hazard("diffusion", "classical"),
                description="diffusion paths and classical routes ranked together on the hazard (planner: auto)"))
register(Method("diffusion_rl_map_old_costmap", SacFollower, waypoints=_map_old_costmap,
                description="diffusion_rl_map on a variant, selecting on the original domain's costmap (Table II)"))
register(Method("diffusion_rl_det", lambda e: LearnedEvader(e, "low_level", deterministic=True), waypoints=_diffusion,
                description="diffusion_rl with the actor's mean action (our option; the spec evaluates sampling)"))
register(Method("diffusion_rl_map_det", lambda e: LearnedEvader(e, "low_level", deterministic=True), waypoints=_map,
                description="diffusion_rl_map with the actor's mean action"))
register(Method("diffusion_rl_replan", replanning(_diffusion), waypoints=_diffusion,
                description="diffusion_rl that plans one new path where the low level stalls"))
register(Method("diffusion_rl_map_replan", replanning(_map), waypoints=_map,
                description="diffusion_rl_map that plans again (30 paths) where the low level stalls"))
register(Method("sac", lambda e: LearnedEvader(e, "sac_only"), description="SAC on the 'rl' reward, no waypoints"))
register(Method("ddpg", lambda e: LearnedEvader(e, "ddpg_only"), description="DDPG on the 'rl' reward, no waypoints"))
