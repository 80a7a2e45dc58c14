"""Game rows for the service's planner rule (docs/planning.md): a ``--plugin`` for ``python -m sim.bench``.

    PYTHONPATH=benchmarks python -m sim.bench --domain prisoner_escape --view global --episodes 100 \\
        --first-seed 2000001 --plugin models.learned_methods --plugin auto_planner_methods \\
        --methods diffusion_rl_map,classical_rl,auto_rl_map

- ``classical_rl``: the classical planner's cheapest route (``models.costmap_planner``) on the learned costmap,
  followed by the SAC low level;
- ``auto_rl_map``: what ``planner: auto`` answers inside the training distribution: Diffusion-RL-Map's path unless
  ``models.costmap_planner.shortfall`` finds it much worse than the classical route, followed by the SAC low level;
- ``classical_rl_p{price}``: ``classical_rl`` at another price per cell (the study that chose LENGTH_WEIGHT):

    PYTHONPATH=benchmarks python -m sim.bench --domain prisoner_escape --view global --episodes 100 \
        --first-seed 2000001 --plugin models.learned_methods --plugin auto_planner_methods \
        --methods classical_rl_p0.001,classical_rl_p0.01,classical_rl_p0.03,classical_rl_p0.1,classical_rl_p0.3,\
classical_rl_p1
"""

from __future__ import annotations

import numpy as np

from models import shipped_planner
from models.costmap import load_costmap
from models.costmap_planner import LENGTH_WEIGHT, blocked_pixels, plan_on_grid, shortfall
from models.learned_methods import SacFollower
from models.path_scoring import path_costs, rank
from sim.domains import get_domain
from sim.engine import BatchedEngine
from sim.envs import WaypointProvider
from sim.policies import Method, register


def _provider(domain: str, guarded: bool, price: float = LENGTH_WEIGHT) -> WaypointProvider:
    planner = shipped_planner(get_domain(domain).model_domain)
    grid, res, _ = load_costmap(domain)
    blocked = blocked_pixels(planner.geometry, grid.shape, res)

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        route = plan_on_grid(grid, blocked, res, start, hideouts, planner.num_waypoints, price)
        usable = route.reached & (planner.geometry.clearance(np.nan_to_num(route.paths)) > 0)
        classical = route.paths[int(np.argmin(np.where(usable, route.objective, np.inf)))]
        if not guarded:
            return classical
        out = planner.sample(start, hideouts, 10 * len(hideouts), seed=seed)
        cost, length = path_costs(out.paths, grid, res)
        best = rank(cost, length, out.valid)[0]
        if not out.valid[best] or shortfall(out.paths[best], int(out.hideout_index[best]), route, usable, grid, res):
            return classical
        return out.paths[best]

    return provider


def _classical(engine: BatchedEngine) -> WaypointProvider:
    return _provider(engine.config.name, guarded=False)


def _auto(engine: BatchedEngine) -> WaypointProvider:
    return _provider(engine.config.name, guarded=True)


register(Method("classical_rl", SacFollower, waypoints=_classical,
                description="the classical planner's route on the learned costmap, followed by SAC"))
register(Method("auto_rl_map", SacFollower, waypoints=_auto,
                description="Diffusion-RL-Map unless its path is much worse than the classical route (planner: auto)"))
for _price in (0.001, 0.01, 0.03, 0.1, 0.3, 1.0):
    register(Method(f"classical_rl_p{_price:g}", SacFollower,
                    waypoints=(lambda p: lambda e: _provider(e.config.name, guarded=False, price=p))(_price),
                    description=f"classical_rl at {_price:g} per cell"))
