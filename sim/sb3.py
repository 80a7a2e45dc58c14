"""Stable-Baselines3 over the batched engine: ``BatchedVecEnv``, an SB3 ``VecEnv`` of ``num_envs`` episodes
stepped together (SB3 refuses a Gymnasium ``VectorEnv``, so its users fell back to ``DummyVecEnv`` of single
envs, several times slower). Needs the ``rl`` extra (``pip install -e '.[rl]'``)::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from sim.sb3 import BatchedVecEnv

    env = VecMonitor(BatchedVecEnv("prisoner_escape", num_envs=64))
    PPO("MlpPolicy", env).learn(100_000)

SB3's conventions: actions in the vector mode (the symmetric box), an ended episode is reset in the same step,
its last observation in ``infos[i]["terminal_observation"]``, ``"TimeLimit.truncated"`` on a time-out, and the
project's metrics in ``infos[i]["metrics"]`` (``VecMonitor`` adds SB3's own ``"episode"``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from .domains import DomainConfig
from .envs import EvaderVectorEnv, View


class BatchedVecEnv(VecEnv):
    def __init__(self, domain: str | DomainConfig = "prisoner_escape", num_envs: int = 16, view: View = "global",
                 **kwargs: Any) -> None:
        kwargs.setdefault("action_mode", "vector")
        self.venv = EvaderVectorEnv(domain, num_envs=num_envs, view=view, autoreset_mode=AutoresetMode.SAME_STEP,
                                    **kwargs)
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds)  # type: ignore[arg-type]
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None, "step_async first"
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        done = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            final, metrics = info["final_info"], info["final_info"]["metrics"]
            for i in np.flatnonzero(done):
                infos[i] = {"terminal_observation": info["final_obs"][i], "TimeLimit.truncated": bool(trunc[i]
                                                                                                     and not term[i]),
                            "metrics": {k: float(v[i]) for k, v in metrics.items() if not k.startswith("_")},
                            "detections": int(final["detections"][i])}
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def render(self, mode: str | None = None) -> np.ndarray | None:
        frames = self.venv.render()
        return None if frames is None else frames[0]

    # The attribute plumbing SB3 asks of every VecEnv: there is one env object behind all the indices.
    def _indices(self, indices: int | Iterable[int] | None) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices: int | Iterable[int] | None = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: int | Iterable[int] | None = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: int | Iterable[int] | None = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(self.venv, method_name)(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: int | Iterable[int] | None = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

