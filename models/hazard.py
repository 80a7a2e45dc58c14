"""The hazard costmap: expected detected steps per step spent in each pixel, estimated from rollouts of the served
hierarchy, and a path's expected detections read off it.

    python -m models.hazard --domain prisoner_escape [--episodes 1500] [--view global]

Why not the paper's costmap (``models.costmap``, Algorithm 3): it sums a Gaussian at every near-detection event, so
a pixel is hot where rollouts went often, whether or not they were seen there, and 0 where none went, which reads
as "safe". Here the visits are the denominator. Per pixel p the rollouts give d_p detected steps out of v_p steps;
the rate is the Gamma-Poisson posterior mean with pooling over neighbours,

    rate_p = (D_p + m · r0) / (V_p + m),    D = G_s * d,  V = G_s * v,  r0 = sum(d) / sum(v),

where G_s is a Gaussian blur of s pixels (the smoothness prior: nearby pixels share their evidence) and m
pseudo-steps at the map-wide rate r0 (the pooling: a pixel seen a few times is pulled towards r0). s and m are
chosen by how well they predict detections from paths the planners draw: after each round by held-out episodes
(``choose_pooling``), and finally, among the best few of those, by paths of the three kinds the service answers
with, planned on each candidate and replayed from their start 50 times, against their mean (``choose_on_replays``;
the table, with the per-step log-likelihood beside it, is in the manifest). ``V`` is kept beside the rate: the
visits behind each pixel, so a reader can tell "safe" from "not known".

A path's expected detections is the rate along it, one pixel per step: the mean rate at its 100 dense points (the
reading of ``models.path_scoring``) times its length times the steps the follower takes per cell, measured on the
same rollouts (``steps_per_cell``). A path's objective adds ``TIME_PRICE`` per expected step.

The rollouts come in rounds: the diffusion hierarchy (one diffusion path to a random hideout, the SAC follower),
then twice the classical planner's routes on the hazard of the rounds before, so that the routes the service
answers with are rolled out too and the rate where they run is measured, not assumed: a route planned on a hazard
runs where its estimate is low, by chance as well as by right, and only playing it shows which.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from tqdm import tqdm

from sim.domains import domain_arg, get_domain
from sim.engine import BatchedEngine
from sim.world import get_world

from .checkpoint import CheckpointError, checkpoint_dir, load_weights, save_checkpoint
from .costmap import RESOLUTION, grid_shape, obstacle_grid
from .costmap_planner import SearchCache, blocked_pixels, polyline_length
from .diffusion.geometry import PathGeometry
from .planners import Measure, RouteSurface

# [O] Once reports arrive, the shipped counts weigh at most this many pooled steps a pixel (``RawCounts.rate``):
# chosen by ``benchmarks/live_reports.py --choose`` on validation seeds (RESULTS, "A risk that predicts risk").
REPORT_TRUST = 1.0

# [O] A price of 0.01 per expected step on top of the expected detections: the score counts a detected step as 1
# and time only through the time-out, so the price only breaks near-ties towards the shorter path (a 100-step
# detour must save a detected step to be worth it).
TIME_PRICE = 0.01


@dataclass(frozen=True)
class HazardConfig:
    """Everything the build depends on (one dataclass, as the manifest records it)."""

    domain: str = "prisoner_escape"
    view: str = "global"
    episodes: int = 1500  # per round
    rounds: tuple[str, ...] = ("diffusion_rl", "classical", "classical")
    seed0: int = 0  # round k plays seeds seed0 + k * episodes ..
    held_out: int = 300  # per round, more episodes (seeds 7,000,001 + k * held_out ..) that choose the pooling
    batch: int = 250
    resolution: float = RESOLUTION
    blur: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0)  # pixels: the candidates for s
    prior_steps: tuple[float, ...] = (0.1, 1.0, 10.0, 100.0, 1000.0)  # the candidates for m
    # the final choice of (s, m): paths of the three kinds the service answers with (conditions from seed
    # 9,500,001, apart from the calibration's 9,000,001+), each replayed this many times
    validation_paths: int = 105
    validation_rollouts: int = 50
    shortlist: int = 4  # poolings replayed (the best by the held-out episodes)
    threads: int = 2


HELD_OUT_SEEDS = 7_000_001  # apart from the benchmarks' held-out 8,000,001+, on which nothing is chosen
VALIDATION_SEEDS = 9_500_001  # the conditions of the replayed paths that choose the pooling
VALIDATION_REPLICAS = 40_000_001  # their rollouts' seeds (the calibration's are 30,000,001+)


@dataclass
class VisitCounts:
    """Per pixel, the steps spent there and how many of them were detected; and the follower's pace."""

    visits: np.ndarray
    detected: np.ndarray
    steps: int = 0
    path_cells: float = 0.0  # total length of the followed paths, cells
    episodes: int = 0
    success: float = 0.0
    detections: float = 0.0
    per_round: list[dict[str, Any]] = field(default_factory=list)
    paths: list[np.ndarray] = field(default_factory=list)  # per batch, the waypoints followed (B, W, 2)
    outcomes: list[np.ndarray] = field(default_factory=list)  # per batch, each episode's detections (B,)

    @classmethod
    def empty(cls, shape: tuple[int, int]) -> VisitCounts:
        return cls(np.zeros(shape), np.zeros(shape))

    def add(self, other: VisitCounts) -> None:
        self.visits += other.visits
        self.detected += other.detected
        self.steps += other.steps
        self.path_cells += other.path_cells
        self.episodes += other.episodes
        self.success += other.success
        self.detections += other.detections
        self.paths += other.paths
        self.outcomes += other.outcomes

    @property
    def steps_per_cell(self) -> float:
        return self.steps / max(self.path_cells, 1e-9)


@dataclass(frozen=True)
class Hazard:
    """A hazard costmap: ``rate`` (rows, cols) detected steps per step, ``visits`` the pooled steps behind each
    pixel, ``resolution`` cells per pixel, ``steps_per_cell`` the follower's pace."""

    rate: np.ndarray
    visits: np.ndarray
    resolution: float
    steps_per_cell: float
    counts: RawCounts | None = None  # what the rate was estimated from: reports add to it (``RawCounts.rate``)

    @property
    def measure(self) -> Measure:
        return Measure.hazard(self.steps_per_cell, TIME_PRICE)

    def route_surface(self, geometry: PathGeometry, cache: SearchCache | None = None) -> RouteSurface:
        """The classical planner's surface on this hazard: it integrates expected detections plus the time price."""
        return self.measure.surface(self.rate, blocked_pixels(geometry, self.rate.shape, self.resolution),
                                    self.resolution, cache)

    def expected_detections(self, paths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(expected detections, length in cells) of each of ``paths`` (N, W, 2)."""
        return self.measure.integral(paths, self.rate, self.resolution)

    def objective(self, paths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(expected detections + TIME_PRICE per expected step, length): what the planners minimise."""
        return self.measure.objective(paths, self.rate, self.resolution)


def pixel_index(points: np.ndarray, shape: tuple[int, int], resolution: float) -> np.ndarray:
    """Flat pixel index of each point (n, 2) in cells, ``models.costmap``'s convention, clipped into the grid."""
    rows, cols = shape
    col = np.clip((points[:, 0] // resolution).astype(np.int64), 0, cols - 1)
    row = np.clip(rows - 1 - (points[:, 1] // resolution).astype(np.int64), 0, rows - 1)
    return row * cols + col


Rollout = Callable[[list[int]], tuple[Any, Any]]  # seeds -> (engine, policy), as ``sim.runner.prepare`` gives


def count_visits(prepare: Rollout, seeds: list[int], shape: tuple[int, int], resolution: float, batch: int,
                 label: str) -> VisitCounts:
    """Play the episodes ``prepare`` sets up, ``batch`` at a time, counting steps and detected steps per pixel."""
    out = VisitCounts.empty(shape)
    n = shape[0] * shape[1]
    for a in tqdm(range(0, len(seeds), batch), desc=f"hazard rollouts: {label}", unit="batch",
                  total=math.ceil(len(seeds) / batch)):
        engine, policy = prepare(seeds[a:a + batch])
        s = engine.state
        if engine.with_waypoints:
            out.path_cells += float(polyline_length(s.waypoints).sum())
            out.paths.append(s.waypoints.copy())
        visits = np.zeros(n)
        detected = np.zeros(n)
        while not s.done.all():
            live = np.flatnonzero(~s.done)
            before = s.detections[live].copy()
            engine.step_live(policy.act(engine.obs))
            where = pixel_index(s.evader_pos[live], shape, resolution)
            visits += np.bincount(where, minlength=n)
            detected += np.bincount(where, weights=(s.detections[live] - before).astype(np.float64), minlength=n)
        out.visits += visits.reshape(shape)
        out.detected += detected.reshape(shape)
        out.steps += int(s.t.sum())
        out.episodes += len(s.t)
        out.success += float(s.success.sum())
        out.detections += float(s.detections.sum())
        if engine.with_waypoints:
            out.outcomes.append(s.detections.astype(np.float64))
    return out


def blurred(grid: np.ndarray, blur: float) -> np.ndarray:
    """A Gaussian blur of ``blur`` pixels (3 sigma each side), zero beyond the map; the grid itself at 0."""
    if blur <= 0:
        return grid
    k = int(math.ceil(3 * blur)) * 2 + 1
    return cv2.GaussianBlur(grid, (k, k), blur, borderType=cv2.BORDER_CONSTANT)


def pooled_rate(counts: VisitCounts, blur: float, prior_steps: float) -> tuple[np.ndarray, np.ndarray]:
    """(rate, pooled visits): the Gamma-Poisson posterior mean of each pixel's rate (module docstring)."""
    d, v = counts.detected, counts.visits
    r0 = d.sum() / max(v.sum(), 1.0)
    d, v = blurred(d, blur), blurred(v, blur)
    return (d + prior_steps * r0) / (v + prior_steps), v


def estimated(total: VisitCounts, blur: float, prior_steps: float, obstacles: np.ndarray,
              resolution: float) -> Hazard:
    """The hazard of ``total``'s counts at this pooling, at its rollouts' pace, with the counts kept."""
    counts = RawCounts(total.visits.copy(), total.detected.copy(), blur, prior_steps, obstacles > 0)
    rate, visits = counts.rate()
    return Hazard(rate, visits, resolution, total.steps_per_cell, counts)


@dataclass(frozen=True)
class RawCounts:
    """Per pixel, the steps and detected steps a hazard was estimated from, the pooling it used and the obstacle
    pixels it marks 1: everything ``rate`` needs to estimate it again with more steps (reports)."""

    visits: np.ndarray
    detected: np.ndarray
    blur: float
    prior_steps: float
    obstacles: np.ndarray  # bool

    def rate(self, visits: np.ndarray | None = None, detected: np.ndarray | None = None,
             trust: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(rate, pooled visits) from these counts plus ``visits`` and ``detected`` (more steps, e.g. reports),
        obstacles 1. With nothing added, exactly the hazard the counts were saved with. ``trust``: where steps are
        added, these counts weigh at most that many pooled steps (their rate kept, their confidence capped), so
        that new evidence of a changed world is not outvoted by a large old build; elsewhere they weigh in full."""
        if visits is None or detected is None:
            rate, pooled = pooled_rate(VisitCounts(self.visits, self.detected), self.blur, self.prior_steps)
        elif trust is None:
            rate, pooled = pooled_rate(VisitCounts(self.visits + visits, self.detected + detected), self.blur,
                                       self.prior_steps)
        else:
            r0 = (self.detected.sum() + detected.sum()) / max(self.visits.sum() + visits.sum(), 1.0)
            base_v, base_d = blurred(self.visits, self.blur), blurred(self.detected, self.blur)
            new_v, new_d = blurred(visits, self.blur), blurred(detected, self.blur)
            weight = np.where(new_v >= 1.0, np.minimum(1.0, trust / np.maximum(base_v, 1e-12)), 1.0)
            pooled = weight * base_v + new_v
            rate = (weight * base_d + new_d + self.prior_steps * r0) / (pooled + self.prior_steps)
        return np.where(self.obstacles, 1.0, rate), pooled


def log_likelihood(rate: np.ndarray, held: VisitCounts) -> float:
    """Mean per-step Bernoulli log-likelihood of held-out detections under ``rate`` (at most one per step)."""
    p = np.clip(rate, 1e-6, 1 - 1e-6)
    d, v = held.detected, held.visits
    return float((d * np.log(p) + (v - d) * np.log1p(-p)).sum() / max(v.sum(), 1.0))


def choose_pooling(counts: VisitCounts, held: VisitCounts, blurs: tuple[float, ...], priors: tuple[float, ...],
                   resolution: float) -> tuple[float, float, list[dict[str, float]]]:
    """The (blur, prior steps) whose hazard predicts the held-out episodes' detections best (least mean squared
    error of each episode's prediction from its path against its count: the use the hazard is put to), and the
    whole table, with the per-step log-likelihood beside it."""
    paths, outcome = np.concatenate(held.paths), np.concatenate(held.outcomes)
    table = []
    for b in blurs:
        for m in priors:
            rate, visits = pooled_rate(counts, b, m)
            predicted, _ = Hazard(rate, visits, resolution, counts.steps_per_cell).expected_detections(paths)
            table.append({"blur": b, "prior_steps": m, "mse": float(((predicted - outcome) ** 2).mean()),
                          "log_likelihood": log_likelihood(rate, held)})
    best = min(table, key=lambda r: r["mse"])
    return best["blur"], best["prior_steps"], table


# ---------------------------------------------------------------------------------------------- the rounds
def round_rollout(cfg: HazardConfig, kind: str, hazard: Hazard | None) -> Rollout:
    """How round ``kind`` sets up its episodes: a method of the simulator, or ``classical`` (the classical
    planner's cheapest route on ``hazard``, followed by the SAC low level)."""
    from sim.runner import prepare

    from .learned_methods import hazard_waypoints

    if kind != "classical":
        return lambda seeds: prepare(cfg.domain, cfg.view, kind, seeds, plugins=[f"{__package__}.learned_methods"])
    if hazard is None:
        raise ValueError("the classical round needs a hazard from an earlier round")
    route = hazard_waypoints(cfg.domain, ("classical",), hazard=hazard)
    return lambda seeds: followed(cfg.domain, cfg.view, seeds, lambda i, start, hideouts, seed: route(
        start, hideouts, seed))


PathOf = Callable[[int, np.ndarray, np.ndarray, int], np.ndarray]  # (row, start, hideouts, seed) -> waypoints


def followed(domain: str, view: str, seeds: list[int] | np.ndarray, path_of: PathOf,
             starts: np.ndarray | None = None, hideouts: np.ndarray | None = None) -> tuple[BatchedEngine, Any]:
    """Episodes of ``seeds`` (placed at ``starts`` and ``hideouts`` when given), each following the path
    ``path_of`` gives for its row, start and hideouts, with the SAC low level (sampled actions): (engine, policy)."""
    from .learned_methods import SacFollower

    seeds = np.asarray(seeds, dtype=np.int64)
    engine = BatchedEngine(get_domain(domain), len(seeds), view=view, waypoints=True)  # type: ignore[arg-type]
    engine.reset(seeds=seeds, starts=starts, hideouts=hideouts)
    s = engine.state
    engine.set_waypoints(np.arange(len(seeds)), np.stack([path_of(i, s.evader_pos[i].copy(), s.hideouts[i].copy(),
                                                                  int(seed)) for i, seed in enumerate(seeds)]))
    policy = SacFollower(engine)
    policy.reset(engine, np.arange(len(seeds)), seeds)
    return engine, policy


def choose_on_replays(cfg: HazardConfig, total: VisitCounts, table: list[dict[str, float]], obstacles: np.ndarray,
                      ) -> tuple[float, float, list[dict[str, float]]]:
    """Of the poolings the held-out episodes rank best (``cfg.shortlist``), the one whose hazard predicts replayed
    paths' mean detections best. One episode's count is mostly luck (once seen, the pursuers converge), so single
    episodes cannot tell close poolings apart; a path's mean over many rollouts can. Each candidate's paths are
    planned on its own hazard, because a route planned on a hazard runs where its estimate is lowest, by chance as
    well as by right (a rough pooling's classical routes were detected 30 % more than it predicted): the choice
    must pay for that. The rollouts share their seeds across candidates, so the comparison is paired."""
    seeds = list(range(VALIDATION_SEEDS, VALIDATION_SEEDS + cfg.validation_paths))
    for row in sorted(table, key=lambda r: r["mse"])[:cfg.shortlist]:
        hazard = estimated(total, row["blur"], row["prior_steps"], obstacles, cfg.resolution)
        starts, hideouts, paths, _ = held_out_paths(cfg.domain, hazard, seeds)
        observed = play(cfg.domain, cfg.view, starts, hideouts, paths, cfg.validation_rollouts, VALIDATION_REPLICAS,
                        batch=cfg.batch * 2).mean(axis=1)
        row["replay_mse"] = float(((hazard.expected_detections(paths)[0] - observed) ** 2).mean())
    best = min((r for r in table if "replay_mse" in r), key=lambda r: r["replay_mse"])
    return best["blur"], best["prior_steps"], table


def build(cfg: HazardConfig) -> tuple[Hazard, dict[str, Any]]:
    """Every round's rollouts, each with held-out episodes of its own kind; the pooling chosen on those after every
    round (the next round's routes are planned on that hazard); the hazard of all of them and its metrics."""
    dom = get_domain(cfg.domain)
    shape = grid_shape(dom, cfg.resolution)
    obstacles = obstacle_grid(dom, get_world(dom), cfg.resolution)
    total, held = VisitCounts.empty(shape), VisitCounts.empty(shape)
    hazard: Hazard | None = None
    blur, prior, table = cfg.blur[0], cfg.prior_steps[0], []
    for k, kind in enumerate(cfg.rounds):
        rollout = round_rollout(cfg, kind, hazard)
        seeds = list(range(cfg.seed0 + k * cfg.episodes, cfg.seed0 + (k + 1) * cfg.episodes))
        part = count_visits(rollout, seeds, shape, cfg.resolution, cfg.batch, f"round {k + 1}, {kind}")
        kept = list(range(HELD_OUT_SEEDS + k * cfg.held_out, HELD_OUT_SEEDS + (k + 1) * cfg.held_out))
        held.add(count_visits(rollout, kept, shape, cfg.resolution, cfg.batch, f"round {k + 1}, held out"))
        total.add(part)
        total.per_round.append({"round": kind, "seeds": [seeds[0], seeds[-1]], "held_out": [kept[0], kept[-1]],
                                "steps": part.steps, "steps_per_cell": part.steps_per_cell,
                                "success": part.success / part.episodes,
                                "detections": part.detections / part.episodes})
        blur, prior, table = choose_pooling(total, held, cfg.blur, cfg.prior_steps, cfg.resolution)
        hazard = estimated(total, blur, prior, obstacles, cfg.resolution)
    assert hazard is not None, "HazardConfig.rounds is empty"
    chosen_by = "least mean squared error of the held-out episodes' predicted detections"
    if cfg.validation_paths:
        blur, prior, table = choose_on_replays(cfg, total, table, obstacles)
        hazard = estimated(total, blur, prior, obstacles, cfg.resolution)
        chosen_by = (f"of the {cfg.shortlist} best on the held-out episodes, the least mean squared error against "
                     f"{cfg.validation_paths} paths planned on each and replayed {cfg.validation_rollouts} times "
                     f"(conditions from seed {VALIDATION_SEEDS:,})")
    free = obstacles == 0
    metrics = {"episodes": total.episodes, "steps": total.steps, "steps_per_cell": hazard.steps_per_cell,
               "map_rate": float(total.detected.sum() / max(total.visits.sum(), 1.0)),
               "success": total.success / max(total.episodes, 1),
               "detections": total.detections / max(total.episodes, 1), "rounds": total.per_round,
               "pooling": {"blur": blur, "prior_steps": prior, "chosen_by": chosen_by, "table": table},
               "share_of_free_pixels_visited_100": float((hazard.visits[free] >= 100).mean()),
               "rate_free": {"mean": float(hazard.rate[free].mean()), "max": float(hazard.rate[free].max())}}
    return hazard, metrics


# ---------------------------------------------------------------------------------------------- replayed paths
# The paths the service answers with, in turn: one diffusion path to a random hideout, the cheapest of 30 diffusion
# paths on the hazard (Diffusion-RL-Map's choice), and the classical route on the hazard.
KINDS = ("diffusion", "diffusion_map", "classical")


def held_out_paths(domain: str, hazard: Hazard, seeds: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                           list[str]]:
    """(starts, hideouts, paths, kinds) of the held-out conditions: each seed's start and hideouts as the
    simulator draws them, and a path of the next kind in ``KINDS``."""
    from . import diffusion_waypoints
    from .learned_methods import hazard_waypoints

    cfg = get_domain(domain)
    engine = BatchedEngine(cfg, len(seeds))
    engine.reset(seeds=np.asarray(seeds, dtype=np.int64))
    starts, hideouts = engine.state.evader_pos.copy(), engine.state.hideouts.copy()
    providers = {"diffusion": diffusion_waypoints(cfg.model_domain),  # one sample to a random hideout
                 "diffusion_map": hazard_waypoints(domain, ("diffusion",), hazard=hazard),
                 "classical": hazard_waypoints(domain, ("classical",), hazard=hazard)}
    kinds = [KINDS[k % len(KINDS)] for k in range(len(seeds))]
    paths = [providers[kind](starts[k], hideouts[k], seed)
             for k, (kind, seed) in enumerate(zip(tqdm(kinds, desc="paths to replay", unit="path"), seeds,
                                                   strict=True))]
    return starts, hideouts, np.stack(paths), kinds


def play(domain: str, view: str, starts: np.ndarray, hideouts: np.ndarray, paths: np.ndarray, rollouts: int,
         first_seed: int, batch: int = 500) -> np.ndarray:
    """(paths, rollouts) detections: every path followed ``rollouts`` times by the SAC low level, from its start
    with fresh pursuers and luck each time (rollout r of path k plays seed first_seed + k * rollouts + r)."""
    n = len(paths)
    which = np.repeat(np.arange(n), rollouts)
    seeds = first_seed + np.arange(n * rollouts, dtype=np.int64)
    out = np.zeros(n * rollouts)
    for a in tqdm(range(0, len(which), batch), desc=f"rollouts of {n} paths x {rollouts}", unit="batch"):
        rows = which[a:a + batch]
        engine, policy = followed(domain, view, seeds[a:a + batch], lambda i, *_, rows=rows: paths[rows[i]],
                                  starts[rows], hideouts[rows])
        while not engine.state.done.all():
            engine.step_live(policy.act(engine.obs))
        out[a:a + len(rows)] = engine.state.detections
    return out.reshape(n, rollouts)



# ---------------------------------------------------------------------------------------------- storage
class _HazardModule(torch.nn.Module):
    """What a hazard checkpoint holds: the counts (float32 holds whole numbers exactly to 2^24 steps a pixel), the
    obstacle pixels, and the rate as float32 for readers and comparisons; the float64 rate the service serves is
    estimated again from the counts when loading (``RawCounts.rate``), so reports add to exactly what shipped."""

    def __init__(self, hazard: Hazard) -> None:
        super().__init__()
        if hazard.counts is None:
            raise ValueError("a hazard is saved with the counts it was estimated from")
        c = hazard.counts
        if c.visits.max(initial=0) >= 2**24:
            raise ValueError("more than 2^24 steps in one pixel: float32 would round the counts")
        arrays = {"grid": hazard.rate.astype(np.float32), "raw_visits": c.visits.astype(np.float32),
                  "raw_detected": c.detected.astype(np.float32), "obstacles": c.obstacles.astype(np.uint8)}
        for name, a in arrays.items():
            self.register_buffer(name, torch.from_numpy(np.ascontiguousarray(a)))


def hazard_path(domain: str) -> Path:
    """Per domain and per variant, as the paper's costmap: new cameras change where the evader is seen."""
    return checkpoint_dir(domain) / f"{get_domain(domain).name}_hazard.safetensors"


def save_hazard(path: Path, hazard: Hazard, manifest: dict[str, Any]) -> dict[str, Any]:
    pooling = {} if hazard.counts is None else {"blur": hazard.counts.blur, "prior_steps": hazard.counts.prior_steps}
    return save_checkpoint(path, _HazardModule(hazard), {
        **manifest, "kind": "hazard", "shape": list(hazard.rate.shape), "resolution": hazard.resolution,
        "steps_per_cell": hazard.steps_per_cell, "time_price": TIME_PRICE, "units": "detected steps per step",
        "pooling": pooling})


def load_hazard(domain: str, path: str | Path | None = None) -> tuple[Hazard, dict[str, Any]]:
    """The shipped hazard of a domain and its manifest; CheckpointError if missing or bad."""
    path = Path(path) if path is not None else hazard_path(domain)
    tensors, manifest = load_weights(path, kind="hazard", domain=get_domain(domain).name)
    resolution = float(manifest["resolution"])
    want = grid_shape(get_domain(domain), resolution)
    if not {"grid", "raw_visits", "raw_detected", "obstacles"} <= tensors.keys() or not manifest.get("pooling"):
        raise CheckpointError(f"hazard {path.name} has no counts to estimate its rate from")
    counts = RawCounts(tensors["raw_visits"].numpy().astype(np.float64),
                       tensors["raw_detected"].numpy().astype(np.float64), float(manifest["pooling"]["blur"]),
                       float(manifest["pooling"]["prior_steps"]), tensors["obstacles"].numpy() > 0)
    rate, visits = counts.rate()
    if rate.shape != want or np.abs(rate - tensors["grid"].numpy()).max() > 1e-6:
        raise CheckpointError(f"hazard {path.name}: its counts do not give its grid (shape {want} expected)")
    return Hazard(rate, visits, resolution, float(manifest["steps_per_cell"]), counts), manifest


def draw(hazard: Hazard, domain: str, png: Path, title: str) -> None:
    """The rate (log scale), greyed where fewer than 30 pooled steps stand behind it, with the cameras."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    cfg = get_domain(domain)
    world = get_world(cfg)
    fig, ax = plt.subplots(figsize=(7, 6.2))
    rate = np.clip(hazard.rate, 1e-4, 1.0)
    im = ax.imshow(rate, cmap="magma", norm=LogNorm(1e-4, 1.0), extent=(0, cfg.width, 0, cfg.height))
    few = np.ma.masked_where(hazard.visits >= 30, np.ones_like(rate))
    ax.imshow(few, cmap="Greys", vmin=0, vmax=2, alpha=0.55, extent=(0, cfg.width, 0, cfg.height))
    cams = np.array([(c.x, c.y) for c in world.cameras])
    if len(cams):
        ax.scatter(cams[:, 0], cams[:, 1], marker="x", c="cyan", s=30, label="cameras")
        ax.legend(loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046, label="detected steps per step (grey: < 30 steps seen)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m models.hazard", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="prisoner_escape", type=domain_arg)
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--episodes", type=int, default=HazardConfig.episodes, help="episodes per round")
    p.add_argument("--rounds", default=",".join(HazardConfig.rounds),
                   help="comma-separated: a simulator method, or 'classical' (routes on the hazard so far)")
    p.add_argument("--held-out", type=int, default=HazardConfig.held_out)
    p.add_argument("--batch", type=int, default=HazardConfig.batch)
    p.add_argument("--validation-paths", type=int, default=HazardConfig.validation_paths,
                   help="replayed paths that make the final choice of pooling (0: the held-out episodes do)")
    p.add_argument("--validation-rollouts", type=int, default=HazardConfig.validation_rollouts)
    p.add_argument("--threads", type=int, default=HazardConfig.threads)
    p.add_argument("--out", type=Path, default=None, help="folder (default: beside the domain's costmap)")
    a = p.parse_args(argv)
    cfg = HazardConfig(domain=a.domain, view=a.view, episodes=a.episodes, rounds=tuple(a.rounds.split(",")),
                       held_out=a.held_out, batch=a.batch, validation_paths=a.validation_paths,
                       validation_rollouts=a.validation_rollouts, threads=a.threads)
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    hazard, metrics = build(cfg)
    dom = get_domain(cfg.domain)
    out = a.out / hazard_path(cfg.domain).name if a.out else hazard_path(cfg.domain)
    manifest = save_hazard(out, hazard, {
        "domain": dom.name, "view": cfg.view, "config": asdict(cfg), "models_from": dom.model_domain,
        "command": "python -m models.hazard " + " ".join(sys.argv[1:] if argv is None else argv),
        "rollout_seeds": [cfg.seed0, cfg.seed0 + len(cfg.rounds) * cfg.episodes - 1],
        "policy": "the SAC low level (sampled actions) on diffusion paths, then on classical routes",
        "training_seconds": round(time.perf_counter() - t0, 1), "metrics": metrics})
    draw(hazard, cfg.domain, out.with_suffix(".png"),
         f"{dom.name}: hazard from {metrics['episodes']} rollouts (blur {metrics['pooling']['blur']:g} px, "
         f"prior {metrics['pooling']['prior_steps']:g} steps)")
    print({k: manifest[k] for k in ("weights", "sha256")},
          {k: v for k, v in metrics.items() if k not in ("pooling", "rounds")}, metrics["pooling"]["blur"],
          metrics["pooling"]["prior_steps"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
