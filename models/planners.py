"""Planners behind one interface, and the one rule that chooses among their paths.

A planner turns queries (start, hideouts, how many paths, seed) into proposals: candidate paths with their
hideout and validity. Two are registered by name, as Nav2's planner server maps a ``planner_id`` to a plugin:

- ``diffusion``: the diffusion model's samples (``models.diffusion.planner``), batched over queries;
- ``classical``: the classical planner's cheapest route to each hideout on the cost surface
  (``models.costmap_planner``).

``auto`` asks both (the diffusion planner only inside its training distribution, ``models.training_support``).
Whatever answered, every candidate is ranked by the surface's one ``objective`` (``choose``): on a hazard costmap,
expected detections plus a price per expected step (``models.hazard``), so the cheapest path wins whichever planner
drew it. The simulator's methods (``models.learned_methods``) and the service (``service.planning``) call the same
functions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .costmap_planner import LENGTH_WEIGHT, SearchCache, plan_on_grid
from .diffusion.geometry import PathGeometry
from .diffusion.planner import DiffusionPlanner
from .path_scoring import path_costs, rank


class PlannerError(ValueError):
    """A query no planner can answer; ``code`` and ``field`` name why and where, as the API reports it."""

    def __init__(self, code: str, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.field = field


@dataclass(frozen=True, kw_only=True)
class PlanQuery:
    start: np.ndarray  # (2,) cells
    hideouts: np.ndarray  # (H, 2) cells
    num_samples: int  # paths a sampling planner draws (a route planner gives one per hideout)
    seed: int  # the sampling planner's noise


@dataclass(frozen=True, kw_only=True)
class Proposal:
    """One planner's candidates for one query."""

    planner: str  # the registry name of the planner that drew them
    paths: np.ndarray  # (N, W, 2) cells, start first, hideout last
    hideout_index: np.ndarray  # (N,)
    valid: np.ndarray  # (N,) bool: the domain's geometry (obstacles, land, the map) holds
    clearance: np.ndarray  # (N,) cells to the nearest constraint
    rounds: int = 1  # sampling rounds (0: none were drawn)

    def __len__(self) -> int:
        return len(self.paths)


class Planner(Protocol):
    name: str

    def propose(self, queries: Sequence[PlanQuery]) -> list[Proposal]:
        """One proposal per query, in order."""
        ...


Objective = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # paths -> (objective, length), lower is better

DENSE_POINTS = 100  # the points ``models.path_scoring`` reads a path at


@dataclass(frozen=True, kw_only=True)
class Measure:
    """How a costmap's grid is read, for the ranking: a path's objective is the line integral of ``scale`` · grid
    + ``price`` along it, in cells (the grid read at the 100 dense points of ``models.path_scoring``: their mean
    value times the length). The classical planner searches the same integral on the pixels, with
    ``search_price`` per cell. Two measures:

    - ``hazard`` (``models.hazard``): the grid is detected steps per step and ``scale`` the follower's steps per
      cell, so the integral is the expected detections; ``price`` is the time term. The search prices length the
      same: search and ranking minimise one objective.
    - ``risk`` (the paper's Algorithm 3, and any uploaded grid in [0, 1]): the paper's cost, the sum of the grid
      at the 100 points times the length (``scale`` 100, no price), so Diffusion-RL-Map picks as in the paper. Its
      0 means "no data", so the search adds ``LENGTH_WEIGHT`` per cell or it would run through every unvisited
      pixel; the ranking keeps the paper's cost.
    """

    name: str
    scale: float
    price: float
    search_price: float

    @classmethod
    def hazard(cls, steps_per_cell: float, time_price: float) -> Measure:
        price = time_price * steps_per_cell
        return cls(name="hazard", scale=steps_per_cell, price=price, search_price=price)

    @classmethod
    def risk(cls) -> Measure:
        return cls(name="risk", scale=float(DENSE_POINTS), price=0.0, search_price=DENSE_POINTS * LENGTH_WEIGHT)

    def integral(self, paths: np.ndarray, grid: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
        """(the line integral of ``scale`` · grid, length) of each path: on a hazard, its expected detections."""
        summed, length = path_costs(paths, grid, resolution)  # the sum over the dense points, times the length
        return self.scale * summed / DENSE_POINTS, length

    def objective(self, paths: np.ndarray, grid: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
        """(objective, length) of each path (N, W, 2) on ``grid``."""
        along, length = self.integral(paths, grid, resolution)
        return along + self.price * length, length

    def surface(self, grid: np.ndarray, blocked: np.ndarray, resolution: float,
                cache: SearchCache | None = None) -> RouteSurface:
        """What the classical planner searches on ``grid``: the same integral, pixel by pixel."""
        return RouteSurface(per_cell=self.scale * np.asarray(grid, dtype=np.float64), blocked=blocked,
                            resolution=resolution, price=self.search_price, cache=cache)

    def describe(self) -> str:
        if self.name == "hazard":
            return (f"hazard: expected detections + {self.price / self.scale:g} per expected step "
                    f"({self.scale:.4f} steps per cell)")
        return "risk: the paper's cost (the grid's sum at 100 points along the path, times its length)"


@dataclass(frozen=True, kw_only=True)
class RouteSurface:
    """What the classical planner searches: cost per cell travelled, the pixels it may not enter, the price per
    cell of length, and the search cache the caller keeps for this surface."""

    per_cell: np.ndarray
    blocked: np.ndarray
    resolution: float
    price: float
    cache: SearchCache | None = None


class DiffusionProposer:
    name = "diffusion"

    def __init__(self, planner: DiffusionPlanner) -> None:
        self.planner = planner

    def propose(self, queries: Sequence[PlanQuery]) -> list[Proposal]:
        out = self.planner.sample_many([(q.start, q.hideouts, q.num_samples, q.seed) for q in queries])
        return [Proposal(planner=self.name, paths=s.paths, hideout_index=s.hideout_index, valid=s.valid,
                         clearance=s.clearance, rounds=s.rounds) for s in out]


class ClassicalProposer:
    """The classical planner on one surface (one per effective costmap: zones change it)."""

    name = "classical"

    def __init__(self, geometry: PathGeometry, num_waypoints: int, surface: RouteSurface) -> None:
        self.geometry = geometry
        self.num_waypoints = num_waypoints
        self.surface = surface

    def propose(self, queries: Sequence[PlanQuery]) -> list[Proposal]:
        s = self.surface
        out = []
        for q in queries:
            route = plan_on_grid(s.per_cell, s.blocked, s.resolution, q.start, q.hideouts, self.num_waypoints,
                                 s.price, cache=s.cache)
            paths = route.paths.copy()
            lost = ~route.reached
            if lost.any():  # an unreachable hideout: a straight line marked invalid, ranked last
                paths[lost] = np.linspace(q.start, q.hideouts[lost], paths.shape[1], axis=1)
            margin = self.geometry.clearance(paths)
            out.append(Proposal(planner=self.name, paths=paths, hideout_index=np.arange(len(paths)),
                                valid=route.reached & (margin > 0), clearance=margin, rounds=0))
        return out


PLANNERS: dict[str, Callable[..., Planner]] = {"diffusion": DiffusionProposer, "classical": ClassicalProposer}
# [O] The API's older names, still accepted: "fallback" was the classical planner's name when it only stood in.
ALIASES = {"fallback": "classical"}
MODES = ("auto", "diffusion", "classical")


def planner_names(mode: str, inside: bool) -> tuple[str, ...]:
    """The registry names a request's ``planner`` asks for: ``auto`` both (the diffusion planner only ``inside``
    its training distribution), otherwise the one named."""
    mode = ALIASES.get(mode, mode)
    if mode == "auto":
        return ("diffusion", "classical") if inside else ("classical",)
    if mode not in PLANNERS:
        raise PlannerError("unknown_planner", f"planner {mode!r} is not one of {sorted(MODES)}", "planner")
    return (mode,)


@dataclass(frozen=True, kw_only=True)
class Choice:
    """Every candidate of a query, pooled across planners and ranked by one objective."""

    paths: np.ndarray
    hideout_index: np.ndarray
    planner: np.ndarray  # (N,) str: who drew each
    ok: np.ndarray  # valid on the geometry and not blocked by the caller's extra rule (impassable zones)
    objective: np.ndarray
    length: np.ndarray
    order: list[int]  # best first: valid by objective, then length; invalid last
    rounds: int

    @property
    def best(self) -> int:
        return self.order[0]

    @property
    def answered_by(self) -> str:
        return str(self.planner[self.best])


def pool(proposals: Sequence[Proposal]) -> dict[str, Any]:
    return {"paths": np.concatenate([p.paths for p in proposals]),
            "hideout_index": np.concatenate([p.hideout_index for p in proposals]),
            "planner": np.concatenate([np.full(len(p), p.planner) for p in proposals]),
            "valid": np.concatenate([p.valid for p in proposals]),
            "rounds": max(p.rounds for p in proposals)}


def choose(proposals: Sequence[Proposal], objective: Objective,
           blocked: Callable[[np.ndarray], np.ndarray] | None = None) -> Choice:
    """The one ranking rule: every planner's candidates together, the lowest ``objective`` first among the valid
    ones (``blocked``: paths the caller rules out besides the geometry, e.g. through an impassable zone)."""
    both = pool(proposals)
    ok = both["valid"] & ~blocked(both["paths"]) if blocked is not None else both["valid"]
    cost, length = objective(both["paths"])
    return Choice(paths=both["paths"], hideout_index=both["hideout_index"], planner=both["planner"], ok=ok,
                  objective=cost, length=length, order=rank(cost, length, ok), rounds=both["rounds"])
