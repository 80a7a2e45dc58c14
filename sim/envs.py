"""Gymnasium views of the batched engine, from the evader's perspective (the pursuers run inside).

``EvaderEnv`` is one episode at a time; ``EvaderVectorEnv`` runs ``num_envs`` episodes in one engine with
Gymnasium's autoreset semantics. Both take actions either as (speed, heading) (``action_mode="polar"``) or as
the learned policies' 2-D vector (``action_mode="vector"``: norm clipped to 1, speed = v_max * norm).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .domains import DomainConfig, get_domain
from .engine import BatchedEngine, RewardKind

View = Literal["global", "local"]
ActionMode = Literal["polar", "vector"]
# (start (2,), hideouts (k, 2), seed) -> waypoints (num_waypoints, 2) in cells.
WaypointProvider = Callable[[np.ndarray, np.ndarray, int], np.ndarray]


def straight_waypoints(num_waypoints: int) -> WaypointProvider:
    """A stand-in path until the diffusion planner exists: evenly spaced on the segment to a random hideout."""

    def provider(start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        target = hideouts[np.random.default_rng(seed).integers(len(hideouts))]
        s = np.linspace(0.0, 1.0, num_waypoints)[:, None]
        return np.rint(start[None, :] * (1.0 - s) + target[None, :] * s)

    return provider


def vector_to_polar(actions: np.ndarray, max_speed: float) -> np.ndarray:
    """Map learned-policy vectors a to (speed, heading): a / |a| when |a| > 1, speed = v_max |a| (spec §6)."""
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim == 1:
        return vector_to_polar(a[None, :], max_speed)[0]
    if a.shape[-1] != 2:
        raise ValueError(f"vector actions must have 2 components, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("actions must be finite (got NaN or infinity)")
    norm = np.minimum(np.hypot(a[:, 0], a[:, 1]), 1.0)
    return np.stack([max_speed * norm, np.arctan2(a[:, 1], a[:, 0])], axis=1)


def _spaces(cfg: DomainConfig, engine: BatchedEngine, action_mode: ActionMode) -> tuple[gym.Space, gym.Space]:
    obs_space = gym.spaces.Box(-1.0, 1.0, shape=(engine.layout.size,), dtype=np.float32)
    if action_mode == "vector":
        act_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    else:
        act_space = gym.spaces.Box(np.array([0.0, -np.pi], dtype=np.float32),
                                   np.array([cfg.evader_speed, np.pi], dtype=np.float32), dtype=np.float32)
    return obs_space, act_space


class _EngineOwner:
    """What the single and the vector env share: engine construction, action mapping, waypoints, info."""

    engine: BatchedEngine
    action_mode: ActionMode

    def _build(self, domain: str | DomainConfig, num_envs: int, view: View, reward: RewardKind,
               waypoints: bool | None, waypoint_provider: WaypointProvider | None, action_mode: ActionMode,
               distance_coef: float) -> None:
        cfg = get_domain(domain)
        if action_mode not in ("polar", "vector"):
            raise ValueError(f"action_mode must be 'polar' or 'vector', got {action_mode!r}")
        with_wp = bool(waypoints) if waypoints is not None else (reward == "piece" or waypoint_provider is not None)
        self.config = cfg
        self.engine = BatchedEngine(cfg, num_envs, view=view, reward=reward, waypoints=with_wp)
        self.engine.distance_coef = distance_coef
        self.action_mode = action_mode
        self.waypoint_provider = waypoint_provider or straight_waypoints(cfg.num_waypoints)
        self._wp_rng = [np.random.default_rng() for _ in range(num_envs)]

    @property
    def distance_coef(self) -> float:
        """c_d of the 'piece' reward (annealed by the trainer; 0 at evaluation)."""
        return self.engine.distance_coef

    @distance_coef.setter
    def distance_coef(self, value: float) -> None:
        self.engine.distance_coef = float(value)

    def _polar(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.engine.batch_size, 2):
            raise ValueError(f"actions must have shape ({self.engine.batch_size}, 2), got {np.shape(actions)}")
        return vector_to_polar(a, self.config.evader_speed) if self.action_mode == "vector" else a

    def _assign_waypoints(self, idx: np.ndarray, seeds: Sequence[int | None],
                          explicit: np.ndarray | None = None) -> None:
        if not self.engine.with_waypoints:
            if explicit is not None:
                raise ValueError("options['waypoints'] given but the env was made without waypoints")
            return
        s = self.engine.state
        paths = []
        for i, seed in zip(idx, seeds, strict=True):
            if seed is not None:
                self._wp_rng[i] = np.random.default_rng(seed)
                path_seed = int(seed)
            else:
                path_seed = int(self._wp_rng[i].integers(2**31))
            if explicit is not None:
                paths.append(explicit)
            else:
                paths.append(self.waypoint_provider(s.evader_pos[i].copy(), s.hideouts[i].copy(), path_seed))
        self.engine.set_waypoints(idx, np.stack(paths))

    def _info_arrays(self) -> dict[str, Any]:
        s = self.engine.state
        info: dict[str, Any] = {
            "t": s.t.copy(),
            "detected": s.detected_hs.copy(),
            "detected_by_camera": s.detected_camera.copy(),
            "closest_distance": s.closest.copy(),
            "hideout_reached": s.reached.copy(),
            "score": s.score.copy(),
            "detections": s.detections.copy(),
            "evader_position": s.evader_pos.copy(),
        }
        for u, p in enumerate(self.config.pursuers):
            info[f"detected_by_{p.name}"] = s.detected_pursuer[:, u].copy()
        if self.engine.with_waypoints:
            info["waypoint_index"] = s.wp_index.copy()
        return info


class EvaderEnv(_EngineOwner, gym.Env):
    """One episode of a domain as a Gymnasium environment.

    ``info`` carries: ``t``, ``detected`` (by a helicopter/search party or plane/boat this step),
    ``detected_by_<unit>``, ``detected_by_camera``, ``closest_distance`` (to the nearest mobile pursuer),
    ``hideout_reached`` (index into the episode's hideouts, -1 if none), ``score`` and ``detections`` so far; and
    ``episode`` (the spec's metrics) on the final step.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, domain: str | DomainConfig = "prisoner_escape", view: View = "global",
                 reward: RewardKind = "rl", waypoints: bool | None = None,
                 waypoint_provider: WaypointProvider | None = None, action_mode: ActionMode = "polar",
                 distance_coef: float = 0.0, render_mode: str | None = None) -> None:
        self._build(domain, 1, view, reward, waypoints, waypoint_provider, action_mode, distance_coef)
        self.observation_space, self.action_space = _spaces(self.config, self.engine, action_mode)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._trail: list[tuple[float, float]] = []
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None and not self._started:
            seed = int(self.np_random.integers(2**62))
        self._started = True
        options = options or {}
        unknown = set(options) - {"waypoints"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; supported: ['waypoints']")
        self.engine.reset([0], None if seed is None else [seed])
        explicit = None if options.get("waypoints") is None else np.asarray(options["waypoints"], dtype=np.float64)
        self._assign_waypoints(np.array([0]), [seed], explicit)
        self._trail = [tuple(self.engine.state.evader_pos[0])]
        return self.engine.obs[0].copy(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self.engine.state.done[0]:
            raise RuntimeError("the episode has ended; call reset() before stepping again")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {a.shape}")
        self.engine.step(self._polar(a[None, :]))
        s = self.engine.state
        self._trail.append(tuple(s.evader_pos[0]))
        info = self._info()
        if s.done[0]:
            info["episode"] = self.engine.metrics(0)
        return s.obs[0].copy(), float(s.reward[0]), bool(s.terminated[0]), bool(s.truncated[0]), info

    def _info(self) -> dict[str, Any]:
        return {k: (v[0].item() if v.ndim == 1 else v[0].copy()) for k, v in self._info_arrays().items()}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from .render import draw_state

        return draw_state(self.engine, 0, trail=np.asarray(self._trail))


class EvaderVectorEnv(_EngineOwner, VectorEnv):
    """``num_envs`` episodes stepped together by one batched engine.

    Autoreset follows Gymnasium: NEXT_STEP by default (an ended sub-env is reset by the following ``step``, whose
    action for it is ignored), or SAME_STEP (reset at once; the last observation is in ``info['final_obs']`` and
    its info in ``info['final_info']``). ``reset(seed=s)`` seeds sub-env i with s + i; a list seeds each.
    """

    def __init__(self, domain: str | DomainConfig = "prisoner_escape", num_envs: int = 1, view: View = "global",
                 reward: RewardKind = "rl", waypoints: bool | None = None,
                 waypoint_provider: WaypointProvider | None = None, action_mode: ActionMode = "polar",
                 distance_coef: float = 0.0, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP) -> None:
        self._build(domain, num_envs, view, reward, waypoints, waypoint_provider, action_mode, distance_coef)
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode DISABLED is not supported; use NEXT_STEP or SAME_STEP")
        self.metadata = {"autoreset_mode": mode}
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.config, self.engine, action_mode)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._pending = np.zeros(num_envs, dtype=bool)
        self._started = False

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; the vector env takes none")
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
            if not self._started:
                seeds = [int(x) for x in np.random.SeedSequence().generate_state(n, dtype=np.uint32)]
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != n:
                raise ValueError(f"got {len(seeds)} seeds for {n} sub-envs")
        idx = np.arange(n)
        if all(s is None for s in seeds):
            self.engine.reset(idx)
        else:
            self.engine.reset(idx, [s for s in seeds])  # type: ignore[misc]
        self._assign_waypoints(idx, seeds)
        self._pending[:] = False
        self._started = True
        return self.engine.obs.copy(), self._info_arrays()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        s = self.engine.state
        polar = self._polar(actions)
        if self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP:
            restart = np.flatnonzero(self._pending)
            self.engine.step_live(polar)
            if restart.size:
                self.engine.reset(restart)
                self._assign_waypoints(restart, [None] * restart.size)
                s.reward[restart] = 0.0
            self._pending = s.done.copy()
            info = self._info_arrays()
            return s.obs.copy(), s.reward.copy(), s.terminated.copy(), s.truncated.copy(), info
        self.engine.step_live(polar)
        ended = np.flatnonzero(s.done)
        obs, rew, term, trunc = s.obs.copy(), s.reward.copy(), s.terminated.copy(), s.truncated.copy()
        info = self._info_arrays()
        if ended.size:
            info["final_obs"] = obs.copy()
            info["final_info"] = {k: v.copy() for k, v in info.items() if k != "final_obs"}
            info["_final"] = s.done.copy()
            info["episode"] = {k: np.array([self.engine.metrics(int(i))[k] for i in range(self.num_envs)])
                               for k in ("score", "detections", "success", "time", "closest_distance")}
            self.engine.reset(ended)
            self._assign_waypoints(ended, [None] * ended.size)
            obs = s.obs.copy()
        return obs, rew, term, trunc, info


def make(domain: str | DomainConfig = "prisoner_escape", view: View = "global", reward: RewardKind = "rl",
         **kwargs: Any) -> EvaderEnv:
    """One-episode Gymnasium env of a domain (see ``EvaderEnv``)."""
    return EvaderEnv(domain, view=view, reward=reward, **kwargs)


def make_vec(domain: str | DomainConfig = "prisoner_escape", num_envs: int = 1, view: View = "global",
             reward: RewardKind = "rl", **kwargs: Any) -> EvaderVectorEnv:
    """A Gymnasium VectorEnv of ``num_envs`` episodes over the batched engine (see ``EvaderVectorEnv``)."""
    return EvaderVectorEnv(domain, num_envs=num_envs, view=view, reward=reward, **kwargs)
