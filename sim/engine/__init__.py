"""The batched engine: state arrays over B episodes, advanced together by numba kernels.

This layer knows no Gymnasium; ``sim.envs`` wraps it. It validates every action before it reaches a kernel.
"""

from __future__ import annotations

import time
from collections import namedtuple
from collections.abc import Callable
from typing import Literal

import numpy as np

from ..domains.config import DomainConfig
from ..world import World, get_world
from . import kernels
from .kernel_choice import PARALLEL_MIN_BATCH as PARALLEL_MIN_BATCH
from .kernel_choice import KernelChoice
from .layout import ObservationLayout
from .rng import seed_state

RewardKind = Literal["none", "rl", "piece"]
REWARD_KINDS: dict[str, int] = {"none": kernels.REWARD_NONE, "rl": kernels.REWARD_RL, "piece": kernels.REWARD_PIECE}


WorldArrays = namedtuple("WorldArrays", [
    "visibility", "blocked", "land", "land_distance", "has_land", "width", "height", "circles", "cameras",
    "camera_cv", "camera_beta", "start_camera", "cv_at_detector", "known_cameras", "known_hideouts",
    "unknown_hideouts", "n_known_drawn", "n_unknown_drawn", "spawn_box", "evader_speed", "horizon", "reach_radius",
    "hideout_latch", "capture_radius", "det_gain", "det_offset", "local_eta", "local_view", "with_waypoints",
    "obs_scale", "land_rays", "land_ray_cap", "evader_avoids_land", "latency", "circle_deflection", "rendezvous",
    "rendezvous_radius", "spawn_cells", "det_falloff",
])
PursuerArrays = namedtuple("PursuerArrays", [
    "max_speed", "beta", "evader_beta", "evader_speed", "avoids_land", "dest_anywhere", "spawn_anywhere",
    "battery", "recharge", "can_capture", "detects_recharging",
])
HeuristicParams = namedtuple("HeuristicParams", [
    "arrival_radius", "redraw_box", "spiral_unit", "spiral_corners", "spiral_speed_cap", "chase_speed",
    "meet_speed", "chase_margin", "meet_margin", "land_margin", "inverted_spiral", "x_only_ahead",
])
RewardParams = namedtuple("RewardParams", [
    "goal_bonus", "detection_penalty", "obstacle_penalty", "land_penalty", "timeout_penalty", "bonus_every_near",
    "waypoint_threshold", "waypoint_reward", "distance_scale", "distance_norm",
])
State = namedtuple("State", [
    "rng", "t", "done", "terminated", "truncated", "latch", "success", "captured", "reached", "detections",
    "closest_sum", "closest", "score", "reward", "land_hit", "evader_pos", "last_action", "hideouts",
    "hideout_known", "pursuer_pos", "pursuer_vel", "q_kind", "q_a", "q_fast", "q_slow", "q_head", "q_len",
    "start_camera", "start_camera_cv", "hist", "hist_n", "pobs", "pobs_t", "pobs_has", "wp_index", "waypoints",
    "detected_camera", "detected_pursuer", "pursuer_radius", "detected_hs", "evader_sees", "obs", "visited",
])


def _f64(a: object, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    return arr.reshape(shape) if shape is not None else arr


def world_arrays(world: World, local_view: bool, with_waypoints: bool) -> WorldArrays:
    cfg = world.config
    cams = _f64([(c.x, c.y) for c in world.cameras], (-1, 2))
    cam_cv = np.array([world.visibility[int(x), int(y)] for x, y in cams], dtype=np.float64)
    known = _f64([(c.x, c.y) for c in world.cameras if c.known], (-1, 2))
    circles = _f64([(c.center[0], c.center[1], c.deflect_inner, c.deflect_outer, c.redraw, c.spiral, c.penalty)
                    for c in cfg.circles], (-1, 7))
    land, land_distance = world.land, world.land_distance
    if land is None and not cfg.circle_deflection and cfg.circles:
        land, land_distance = world.blocked, world.blocked_distance  # the mask itself becomes impassable
    has_land = land is not None
    if land is None or land_distance is None:
        land, land_distance = np.zeros((1, 1), dtype=np.uint8), np.zeros((1, 1), dtype=np.float32)
    return WorldArrays(
        visibility=world.visibility, blocked=world.blocked, land=land, land_distance=land_distance,
        has_land=has_land, width=float(cfg.width), height=float(cfg.height), circles=circles, cameras=cams,
        camera_cv=cam_cv, camera_beta=float(cfg.camera_beta), start_camera=bool(cfg.start_camera),
        cv_at_detector=bool(cfg.cv_at_detector), known_cameras=known,
        known_hideouts=_f64(cfg.hideouts_known, (-1, 2)), unknown_hideouts=_f64(cfg.hideouts_unknown, (-1, 2)),
        n_known_drawn=int(cfg.n_known_drawn), n_unknown_drawn=int(cfg.n_unknown_drawn),
        spawn_box=np.asarray(cfg.spawn_box, dtype=np.int64), evader_speed=float(cfg.evader_speed),
        horizon=float(cfg.horizon), reach_radius=float(cfg.reach_radius), hideout_latch=bool(cfg.hideout_latch),
        capture_radius=float(cfg.capture_radius), det_gain=float(cfg.detection_gain),
        det_offset=float(cfg.detection_offset), local_eta=float(cfg.local_eta), local_view=bool(local_view),
        with_waypoints=bool(with_waypoints), obs_scale=_f64(cfg.obs_scale), land_rays=int(cfg.land_rays),
        land_ray_cap=float(cfg.land_ray_cap), evader_avoids_land=bool(cfg.evader_avoids_land),
        latency=bool(cfg.pursuer_latency), circle_deflection=bool(cfg.circle_deflection),
        rendezvous=_f64(cfg.rendezvous, (-1, 2)), rendezvous_radius=float(cfg.rendezvous_radius),
        spawn_cells=np.ascontiguousarray(world.spawn_cells, dtype=np.int64), det_falloff=bool(cfg.detection_falloff),
    )


def pursuer_arrays(cfg: DomainConfig) -> PursuerArrays:
    ps = cfg.pursuers
    return PursuerArrays(
        max_speed=_f64([p.max_speed for p in ps]), beta=_f64([p.beta for p in ps]),
        evader_beta=_f64([p.evader_beta for p in ps]), evader_speed=_f64([p.evader_speed for p in ps]),
        avoids_land=np.array([p.avoids_land for p in ps], dtype=np.int8),
        dest_anywhere=np.array([p.destinations == "anywhere" for p in ps], dtype=np.bool_),
        spawn_anywhere=np.array([p.spawn == "anywhere" for p in ps], dtype=np.bool_),
        battery=np.array([p.battery or 0 for p in ps], dtype=np.int64),
        recharge=np.array([p.recharge for p in ps], dtype=np.int64),
        can_capture=np.array([p.can_capture for p in ps], dtype=np.bool_),
        detects_recharging=np.array([p.detects_while_recharging for p in ps], dtype=np.bool_),
    )


def heuristic_params(cfg: DomainConfig) -> HeuristicParams:
    h = cfg.heuristic
    return HeuristicParams(
        float(h.arrival_radius), int(h.redraw_box), float(h.spiral_unit), int(h.spiral_corners),
        float(h.spiral_speed_cap), float(h.chase_speed), float(h.meet_speed), float(h.chase_margin),
        float(h.meet_margin), float(h.land_margin), bool(h.inverted_spiral_condition), bool(h.x_only_ahead_test),
    )


def reward_params(cfg: DomainConfig) -> RewardParams:
    r = cfg.reward
    return RewardParams(
        float(r.goal_bonus), float(r.detection_penalty), float(r.obstacle_penalty), float(r.land_penalty),
        float(r.timeout_penalty), bool(r.bonus_on_every_near_step), float(r.waypoint_threshold),
        float(r.waypoint_reward), float(r.distance_scale), float(r.distance_norm),
    )


def new_state(cfg: DomainConfig, batch: int, obs_size: int) -> State:
    b, p, h, q = batch, cfg.num_pursuers, cfg.n_known_drawn + cfg.n_unknown_drawn, kernels.QUEUE_CAPACITY
    z = np.zeros
    return State(
        rng=z(b, np.uint64), t=z(b, np.int64), done=np.ones(b, np.bool_), terminated=z(b, np.bool_),
        truncated=z(b, np.bool_), latch=z(b, np.bool_), success=z(b, np.bool_), captured=z(b, np.bool_),
        reached=np.full(b, -1, np.int64), detections=z(b, np.int64), closest_sum=z(b), closest=z(b), score=z(b),
        reward=z(b), land_hit=z(b, np.bool_), evader_pos=z((b, 2)), last_action=z((b, 2)), hideouts=z((b, h, 2)),
        hideout_known=z((b, h)), pursuer_pos=z((b, p, 2)), pursuer_vel=z((b, p, 2)), q_kind=z((b, p, q), np.int8),
        q_a=z((b, p, q, 2)), q_fast=z((b, p, q)), q_slow=z((b, p, q)), q_head=z((b, p), np.int64),
        q_len=z((b, p), np.int64), start_camera=z((b, 2)), start_camera_cv=z(b), hist=z((b, 2, 3)),
        hist_n=z(b, np.int64), pobs=z((b, 2)), pobs_t=z(b, np.int64), pobs_has=z(b, np.bool_),
        wp_index=np.ones(b, np.int64), waypoints=z((b, cfg.num_waypoints, 2)), detected_camera=z(b, np.bool_),
        detected_pursuer=z((b, p), np.bool_), pursuer_radius=z((b, p)), detected_hs=z(b, np.bool_),
        evader_sees=z((b, p), np.bool_),
        obs=z((b, obs_size), np.float32),
        # whether the evader has been within the rendezvous radius of a rendezvous point this episode (only read
        # when the domain has rendezvous points)
        visited=z(b, np.bool_),
    )


class BatchedEngine:
    """B episodes of one domain advanced together.

    Actions are (speed, heading) in cells/step and radians. ``step`` validates them: NaN or infinite values, a
    negative speed or a wrong shape raise ``ValueError``; speeds above the evader's maximum are clipped (the spec's
    L = min(speed, v_max)) and headings are wrapped into [-pi, pi]. Stepping an episode that has ended raises
    ``RuntimeError``: reset it first.
    """

    def __init__(self, config: DomainConfig, batch_size: int, view: Literal["global", "local"] = "global",
                 reward: RewardKind = "none", waypoints: bool = False, world: World | None = None) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if view not in ("global", "local"):
            raise ValueError(f"view must be 'global' or 'local', got {view!r}")
        if reward not in REWARD_KINDS:
            raise ValueError(f"reward must be one of {sorted(REWARD_KINDS)}, got {reward!r}")
        if reward == "piece" and not waypoints:
            raise ValueError("reward='piece' needs waypoints=True (it rewards reaching the current waypoint)")
        self.config = config
        self.world = world if world is not None else get_world(config)
        self.batch_size = batch_size
        self.view = view
        self.reward_kind = reward
        self.with_waypoints = waypoints
        self.layout = ObservationLayout.for_domain(config, waypoints=waypoints, num_cameras_known=sum(
            c.known for c in self.world.cameras))
        self.W = world_arrays(self.world, local_view=(view == "local"), with_waypoints=waypoints)
        self.P = pursuer_arrays(config)
        self.H = heuristic_params(config)
        self.R = reward_params(config)
        self.state = new_state(config, batch_size, self.layout.size)
        self.distance_coef = 0.0
        self.kernels = KernelChoice(batch_size)  # serial or parallel, by measured speed
        self._step = {False: kernels.step_serial, True: kernels.step_parallel}
        self._reset = {False: kernels.reset_serial, True: kernels.reset_parallel}
        self._reward_code = REWARD_KINDS[reward]

    def fix_kernels(self, step: Callable[..., None], reset: Callable[..., None]) -> None:
        """Run exactly these step and reset kernels from now on, whatever the measured choice (the tests that
        compare kernels, and the benchmark that times each)."""
        self._step = {False: step, True: step}
        self._reset = {False: reset, True: reset}

    # ------------------------------------------------------------------ lifecycle
    def reset(self, indices: np.ndarray | list[int] | None = None, seeds: np.ndarray | list[int] | None = None,
              starts: np.ndarray | None = None, hideouts: np.ndarray | None = None) -> None:
        """Start new episodes at ``indices`` (default: all). With ``seeds`` each episode is seeded afresh;
        without, it continues its own random stream (as Gymnasium's reset(seed=None) does).

        ``starts`` ((n, 2) cells) with ``hideouts`` ((n, k, 2), 1 <= k <= the domain's hideout count) place the
        episodes: the evader starts there and the hideouts are those (the last repeated to fill the episode's
        slots), while the pursuers spawn from the stream as usual. What playing one plan many times needs: the
        same start and targets, fresh pursuers and luck in each episode."""
        idx = np.arange(self.batch_size) if indices is None else np.asarray(indices, dtype=np.int64).ravel()
        if idx.size and (idx.min() < 0 or idx.max() >= self.batch_size):
            raise IndexError(f"episode index out of range [0, {self.batch_size})")
        if seeds is None:
            states = self.state.rng[idx].copy()
        else:
            seed_list = np.asarray(seeds).ravel()
            if seed_list.size != idx.size:
                raise ValueError(f"got {seed_list.size} seeds for {idx.size} episodes")
            states = np.array([seed_state(int(s)) for s in seed_list], dtype=np.uint64)
        at, targets = self._placement(idx.size, starts, hideouts)
        self._reset[self.kernels.parallel](self.W, self.P, self.H, self.state, idx.astype(np.int64), states, at,
                                           targets)

    def _placement(self, n: int, starts: np.ndarray | None, hideouts: np.ndarray | None,
                   ) -> tuple[np.ndarray, np.ndarray]:
        """The reset kernels' ``starts`` and ``targets``: empty (draw them) or checked and padded to every slot."""
        slots = self.state.hideouts.shape[1]
        if starts is None and hideouts is None:
            return np.zeros((0, 2)), np.zeros((0, slots, 2))
        if starts is None or hideouts is None:
            raise ValueError("starts and hideouts place an episode together: give both or neither")
        at = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
        to = np.asarray(hideouts, dtype=np.float64)
        to = to.reshape(at.shape[0], -1, 2) if to.size else to.reshape(at.shape[0], 0, 2)
        if at.shape[0] != n:
            raise ValueError(f"got {at.shape[0]} starts for {n} episodes")
        if not 1 <= to.shape[1] <= slots:
            raise ValueError(f"an episode holds 1 to {slots} hideouts, got {to.shape[1]}")
        both = np.concatenate([at, to.reshape(-1, 2)])
        if not np.isfinite(both).all():
            raise ValueError("starts and hideouts must be finite")
        inside = (both[:, 0] >= 0) & (both[:, 0] <= self.config.width) & (both[:, 1] >= 0) & (
            both[:, 1] <= self.config.height)
        if not inside.all():
            raise ValueError(f"starts and hideouts must lie on the map [0, {self.config.width}] x "
                             f"[0, {self.config.height}]")
        pad = np.repeat(to[:, -1:], slots - to.shape[1], axis=1)
        return np.ascontiguousarray(at), np.ascontiguousarray(np.concatenate([to, pad], axis=1))

    def set_waypoints(self, indices: np.ndarray | list[int], waypoints: np.ndarray) -> None:
        """Give episodes their waypoint paths ((n, num_waypoints, 2) cells); the current index restarts at 1."""
        if not self.with_waypoints:
            raise RuntimeError("this engine was built without waypoints (waypoints=True)")
        idx = np.asarray(indices, dtype=np.int64).ravel()
        wp = np.asarray(waypoints, dtype=np.float64).reshape(idx.size, -1, 2)
        if wp.shape[1] != self.config.num_waypoints:
            raise ValueError(f"waypoints must have {self.config.num_waypoints} points, got {wp.shape[1]}")
        if not np.isfinite(wp).all():
            raise ValueError("waypoints must be finite")
        self.state.waypoints[idx] = wp
        self.state.wp_index[idx] = 1
        kernels.refresh_obs(self.W, self.P, self.state, idx)

    def check_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.batch_size, 2):
            raise ValueError(f"actions must have shape ({self.batch_size}, 2) as (speed, heading), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("actions must be finite (got NaN or infinity)")
        if (a[:, 0] < 0).any():
            raise ValueError("speed must be >= 0 (it is clipped to the evader's maximum above)")
        a = a.copy()
        a[:, 0] = np.minimum(a[:, 0], self.config.evader_speed)
        a[:, 1] = np.arctan2(np.sin(a[:, 1]), np.cos(a[:, 1]))
        return a

    def step(self, actions: np.ndarray) -> None:
        """Advance every live episode by one step. Ended episodes must be reset before they step again;
        ``step_live`` skips them instead."""
        if self.state.done.any():
            ended = np.flatnonzero(self.state.done)[:5].tolist()
            raise RuntimeError(f"episodes {ended} have ended; reset them before stepping")
        self.step_live(actions)

    def step_live(self, actions: np.ndarray) -> None:
        """Advance the live episodes; ended ones are left as they are (reward 0)."""
        a = self.check_actions(actions)
        parallel = self.kernels.next()
        t0 = time.perf_counter()
        self._step[parallel](self.W, self.P, self.H, self.R, self.state, a, self._reward_code,
                             float(self.distance_coef))
        self.kernels.took(parallel, time.perf_counter() - t0)

    # ------------------------------------------------------------------ views
    @property
    def obs(self) -> np.ndarray:
        return self.state.obs

    def metrics(self, index: int) -> dict[str, float]:
        """The spec's per-episode metrics (prisoner_escape.md §15) for an ended (or running) episode."""
        s = self.state
        t = int(s.t[index])
        return {
            "score": float(s.score[index]),
            "detections": int(s.detections[index]),
            "success": float(s.success[index]),
            "time": t,
            "closest_distance": float(s.closest_sum[index] / t) if t > 0 else 0.0,
        }
