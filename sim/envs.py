"""Gymnasium views of the batched engine, from the evader's perspective (the pursuers run inside).

``EvaderEnv`` is one episode at a time; ``EvaderVectorEnv`` runs ``num_envs`` episodes in one engine with
Gymnasium's autoreset semantics. Both take actions either as (speed, heading) (``action_mode="polar"``) or as
the learned policies' 2-D vector (``action_mode="vector"``: norm clipped to 1, speed = v_max * norm).

Every domain is registered with Gymnasium (``gym.make("PrisonerEscape-v0")`` after ``import sim``, or
``gym.make("sim:PrisonerEscape-v0")``; ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` gives the
batched engine), in the vector action mode: a symmetric box in [-1, 1]², what learning libraries expect (the polar
box [0, v_max] x [-pi, pi] is for scripted policies, and the env checkers warn about it). The project's episode
metrics are in ``info["metrics"]`` on an episode's last step, beside Gymnasium's ``info["episode"]`` of its
statistics wrappers, which they would otherwise collide with.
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


class StraightWaypoints:
    """The default path: evenly spaced on the segment to a hideout drawn with the episode's seed. A class, not a
    closure, so that an env that holds one pickles."""

    def __init__(self, num_waypoints: int) -> None:
        self.num_waypoints = num_waypoints

    def __call__(self, start: np.ndarray, hideouts: np.ndarray, seed: int) -> np.ndarray:
        target = hideouts[np.random.default_rng(seed).integers(len(hideouts))]
        s = np.linspace(0.0, 1.0, self.num_waypoints)[:, None]
        return np.rint(start[None, :] * (1.0 - s) + target[None, :] * s)


def straight_waypoints(num_waypoints: int) -> WaypointProvider:
    """A stand-in path until the diffusion planner exists: evenly spaced on the segment to a random hideout."""
    return StraightWaypoints(num_waypoints)


def vector_to_polar(actions: np.ndarray, max_speed: float) -> np.ndarray:
    """Map learned-policy vectors a to (speed, heading): a / |a| when |a| > 1, speed = v_max |a| (spec §6)."""
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim == 1:
        return vector_to_polar(a[None, :], max_speed)[0]
    if a.shape[-1] != 2:
        raise ValueError(f"vector actions must have 2 components, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("actions must be finite (got NaN or infinity)")
    out = np.empty(a.shape)  # filled column by column: np.stack cost as much as the arithmetic for a served step
    np.multiply(np.minimum(np.hypot(a[:, 0], a[:, 1]), 1.0), max_speed, out=out[:, 0])
    np.arctan2(a[:, 1], a[:, 0], out=out[:, 1])
    return out


def _spaces(cfg: DomainConfig, engine: BatchedEngine, action_mode: ActionMode) -> tuple[gym.Space, gym.Space]:
    obs_space = gym.spaces.Box(-1.0, 1.0, shape=(engine.layout.size,), dtype=np.float32)
    if action_mode == "vector":
        act_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    else:
        act_space = gym.spaces.Box(np.array([0.0, -np.pi], dtype=np.float32),
                                   np.array([cfg.evader_speed, np.pi], dtype=np.float32), dtype=np.float32)
    return obs_space, act_space


class _EngineOwner:
    """What the single and the vector env share: engine construction, action mapping, waypoints, info, pickling."""

    engine: BatchedEngine
    action_mode: ActionMode
    _args: dict[str, Any]

    def __getstate__(self) -> dict[str, Any]:
        # The constructor's arguments, not the engine's arrays: the world (terrain, visibility) is rebuilt from its
        # config (cached on disk), so a pickled env is a few kB instead of tens of MB. Episodes in progress are not
        # carried over: the unpickled env starts afresh (reset it), as a new one would.
        return {"args": self._args}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["args"])  # type: ignore[misc]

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
    ``metrics`` (score, detections, success, time, closest_distance) on the final step.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, domain: str | DomainConfig = "prisoner_escape", view: View = "global",
                 reward: RewardKind = "rl", waypoints: bool | None = None,
                 waypoint_provider: WaypointProvider | None = None, action_mode: ActionMode = "polar",
                 distance_coef: float = 0.0, render_mode: str | None = None) -> None:
        self._args = {"domain": domain, "view": view, "reward": reward, "waypoints": waypoints,
                      "waypoint_provider": waypoint_provider, "action_mode": action_mode,
                      "distance_coef": distance_coef, "render_mode": render_mode}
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
            info["metrics"] = self.engine.metrics(0)
        return s.obs[0].copy(), float(s.reward[0]), bool(s.terminated[0]), bool(s.truncated[0]), info

    def _info(self) -> dict[str, Any]:
        return {k: (v[0].item() if v.ndim == 1 else v[0].copy()) for k, v in self._info_arrays().items()}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from .render import draw_state

        return draw_state(self.engine, 0, trail=np.asarray(self._trail))


class EvaderVectorEnv(_EngineOwner, VectorEnv):
    """``num_envs`` episodes stepped together by one batched engine, under Gymnasium's vector API as its own
    ``SyncVectorEnv`` of ``EvaderEnv`` s gives it (``tests/test_envs.py`` compares the two on the same seeds).

    Autoreset: NEXT_STEP by default (an ended sub-env is reset by the following ``step``, whose action for it is
    ignored), SAME_STEP (reset at once; the last observation in ``info["final_obs"]``, its info, metrics included,
    in ``info["final_info"]``), or DISABLED (an ended sub-env waits for ``reset(options={"reset_mask": mask})``).
    Every info key ``k`` has its mask ``_k``, as Gymnasium's vector envs give them. ``reset(seed=s)`` seeds sub-env i
    with s + i; a list seeds each.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, domain: str | DomainConfig = "prisoner_escape", num_envs: int = 1, view: View = "global",
                 reward: RewardKind = "rl", waypoints: bool | None = None,
                 waypoint_provider: WaypointProvider | None = None, action_mode: ActionMode = "polar",
                 distance_coef: float = 0.0, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, max_episode_steps: int | None = None) -> None:
        self._args = {"domain": domain, "num_envs": num_envs, "view": view, "reward": reward,
                      "waypoints": waypoints, "waypoint_provider": waypoint_provider, "action_mode": action_mode,
                      "distance_coef": distance_coef, "autoreset_mode": AutoresetMode(autoreset_mode).value,
                      "render_mode": render_mode, "max_episode_steps": max_episode_steps}
        if max_episode_steps is not None:  # gym.make_vec passes the registered TimeLimit: the engine's horizon
            cfg = get_domain(domain)
            if int(max_episode_steps) != cfg.horizon:
                domain = cfg.with_options(horizon=int(max_episode_steps))
        self._build(domain, num_envs, view, reward, waypoints, waypoint_provider, action_mode, distance_coef)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.config, self.engine, action_mode)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._pending = np.zeros(num_envs, dtype=bool)  # ended, not reset yet
        self._started = False

    def _seeds(self, seed: int | Sequence[int] | None) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            if not self._started:  # the first reset without a seed still draws fresh ones
                return [int(x) for x in np.random.SeedSequence().generate_state(n, dtype=np.uint32)]
            return [None] * n
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(n)]
        seeds = [None if x is None else int(x) for x in seed]
        if len(seeds) != n:
            raise ValueError(f"got {len(seeds)} seeds for {n} sub-envs")
        return seeds

    def _restart(self, idx: np.ndarray, seeds: Sequence[int | None]) -> None:
        if idx.size == 0:
            return
        if all(x is None for x in seeds):
            self.engine.reset(idx)
        else:
            self.engine.reset(idx, list(seeds))  # type: ignore[arg-type]
        self._assign_waypoints(idx, seeds)
        self.engine.state.reward[idx] = 0.0

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; the vector env takes 'reset_mask' only")
        seeds = self._seeds(seed)
        if mask is None:
            idx = np.arange(self.num_envs)
        else:
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must reset at least one sub-env")
            if not self._started:
                raise RuntimeError("the first reset() resets every sub-env: call it without reset_mask")
            idx = np.flatnonzero(mask)
        self._restart(idx, [seeds[i] for i in idx])
        self._pending[idx] = False
        self._started = True
        present = np.zeros(self.num_envs, dtype=bool)
        present[idx] = True
        return self.engine.obs.copy(), self._masked(self._info_arrays(), present)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        s = self.engine.state
        polar = self._polar(actions)
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._pending.any():
            raise RuntimeError(f"sub-envs {np.flatnonzero(self._pending).tolist()} have ended: reset them with "
                               "reset(options={'reset_mask': mask}) first (autoreset_mode DISABLED)")
        restart = np.flatnonzero(self._pending) if mode == AutoresetMode.NEXT_STEP else np.empty(0, dtype=int)
        self.engine.step_live(polar)
        self._restart(restart, [None] * restart.size)
        if restart.size:
            s.terminated[restart] = False
            s.truncated[restart] = False
        ended = s.done.copy()
        ended[restart] = False
        obs, rew, term, trunc = s.obs.copy(), s.reward.copy(), s.terminated.copy(), s.truncated.copy()
        info = self._masked(self._info_arrays())
        if ended.any():
            metrics = self._masked(self._metrics(ended), ended)
            if mode == AutoresetMode.SAME_STEP:
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = obs[i]
                final_info = {**self._masked(self._info_arrays(), ended), "metrics": metrics, "_metrics": ended}
                self._restart(np.flatnonzero(ended), [None] * int(ended.sum()))
                obs = s.obs.copy()
                info = {**self._masked(self._info_arrays()), "final_obs": final_obs, "_final_obs": ended.copy(),
                        "final_info": final_info, "_final_info": ended.copy()}
            else:
                info = {**info, "metrics": metrics, "_metrics": ended.copy()}
        self._pending = ended if mode != AutoresetMode.SAME_STEP else np.zeros(self.num_envs, dtype=bool)
        return obs, rew, term, trunc, info

    def _metrics(self, ended: np.ndarray) -> dict[str, np.ndarray]:
        rows = {int(i): self.engine.metrics(int(i)) for i in np.flatnonzero(ended)}
        return {k: np.array([rows[i][k] if i in rows else 0.0 for i in range(self.num_envs)])
                for k in ("score", "detections", "success", "time", "closest_distance")}

    def _masked(self, info: dict[str, np.ndarray], present: np.ndarray | None = None) -> dict[str, Any]:
        """Gymnasium's vector info: each key with its mask ``_key``, values of the sub-envs without it zeroed."""
        mask = np.ones(self.num_envs, dtype=bool) if present is None else present
        out: dict[str, Any] = {}
        for k, v in info.items():
            if present is not None:
                v = np.where(mask.reshape(-1, *([1] * (v.ndim - 1))), v, np.zeros_like(v))
            out[k] = v
            out[f"_{k}"] = mask.copy()
        return out

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per sub-env (``render_mode="rgb_array"``), as Gymnasium's vector envs give them."""
        if self.render_mode != "rgb_array":
            return None
        from .render import draw_state

        return tuple(draw_state(self.engine, i) for i in range(self.num_envs))


ENV_IDS: dict[str, str] = {}  # domain name -> its Gymnasium id


def env_id(domain: str) -> str:
    """``prisoner_escape`` -> ``PrisonerEscape-v0``: Gymnasium's naming, versioned."""
    return "".join(part.capitalize() for part in domain.split("_")) + "-v0"


def register_envs() -> dict[str, str]:
    """Register every domain with Gymnasium (run at ``import sim``): the single env with a TimeLimit of the
    domain's horizon and the env checker, the batched engine as its ``vector_entry_point``; vector actions."""
    from .domains import DOMAINS

    for name, cfg in DOMAINS.items():
        ident = env_id(name)
        if ident not in gym.registry:
            gym.register(ident, entry_point="sim.envs:EvaderEnv", vector_entry_point="sim.envs:EvaderVectorEnv",
                         max_episode_steps=cfg.horizon, kwargs={"domain": name, "action_mode": "vector"})
        ENV_IDS[name] = ident
    return ENV_IDS


def make(domain: str | DomainConfig = "prisoner_escape", view: View = "global", reward: RewardKind = "rl",
         **kwargs: Any) -> EvaderEnv:
    """One-episode Gymnasium env of a domain (see ``EvaderEnv``)."""
    return EvaderEnv(domain, view=view, reward=reward, **kwargs)


def make_vec(domain: str | DomainConfig = "prisoner_escape", num_envs: int = 1, view: View = "global",
             reward: RewardKind = "rl", **kwargs: Any) -> EvaderVectorEnv:
    """A Gymnasium VectorEnv of ``num_envs`` episodes over the batched engine (see ``EvaderVectorEnv``)."""
    return EvaderVectorEnv(domain, num_envs=num_envs, view=view, reward=reward, **kwargs)
