"""Libraries nobody here wrote, on the simulator (the ``rl`` extra): Stable-Baselines3's env checker and PPO and
SAC learning through ``sim.sb3.BatchedVecEnv``, and TorchRL's spec check and rollouts through its own
``GymWrapper`` of the batched engine."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import sim
from sim.sb3 import BatchedVecEnv

SHORT = sim.get_domain("prisoner_escape").with_options(horizon=30)  # episodes end within a short test


@pytest.mark.parametrize("domain", ["prisoner_escape", "narco_interdiction"])
def test_sb3_checks_the_registered_env_clean(domain: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(sim.ENV_IDS[domain]).unwrapped)


def test_the_sb3_vec_env_steps_as_sb3_expects_and_matches_the_single_envs() -> None:
    ours = BatchedVecEnv(SHORT, num_envs=3)
    theirs = DummyVecEnv([lambda: gym.wrappers.TimeLimit(sim.make(SHORT, action_mode="vector"), 10_000)] * 3)
    ours.seed(21)
    theirs.seed(21)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(35):
        act = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        o1, r1, d1, i1 = ours.step(act)
        o2, r2, d2, i2 = theirs.step(act)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_allclose(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            if "terminal_observation" in b:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
                assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
                assert a["metrics"] == b["metrics"]
                ended += 1
    assert ended == 3  # every sub-env timed out once, at step 30


@pytest.mark.parametrize("algo", [PPO, SAC])
def test_sb3_learns_through_the_batched_engine(algo) -> None:
    env = VecMonitor(BatchedVecEnv(SHORT, num_envs=8))
    kw = {"n_steps": 32, "batch_size": 64} if algo is PPO else {"learning_starts": 64, "batch_size": 64}
    model = algo("MlpPolicy", env, seed=0, device="cpu", **kw)
    model.learn(8 * 32 * 2)
    assert len(model.ep_info_buffer) >= 8  # VecMonitor saw the episodes end, as SB3 counts them
    assert all(e["l"] == 30 or e["r"] > 0 for e in model.ep_info_buffer)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (8, 2) and np.abs(action).max() <= 1.0


@pytest.mark.parametrize("domain", ["prisoner_escape", "narco_interdiction"])
@pytest.mark.parametrize("mode", ["Disabled", "SameStep"])
def test_torchrl_wraps_the_batched_engine(mode: str, domain: str) -> None:
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    short = sim.get_domain(domain).with_options(horizon=30)
    env = GymWrapper(sim.make_vec(short, num_envs=4, action_mode="vector", autoreset_mode=mode))
    check_env_specs(env)
    rollout = env.rollout(40, break_when_any_done=False)
    assert tuple(rollout.batch_size) == (4, 40)
    assert int(rollout["next", "done"].sum()) >= 4  # every sub-env's 30-step episode ended inside the rollout
    single = GymWrapper(gym.make(sim.ENV_IDS[domain]))
    check_env_specs(single)


def test_gymnasiums_video_recorders_record_the_single_and_the_vector_env(tmp_path) -> None:
    from gymnasium.wrappers import RecordVideo
    from gymnasium.wrappers.vector import RecordVideo as VectorRecordVideo

    short = sim.get_domain("prisoner_escape").with_options(horizon=20)
    vector = VectorRecordVideo(sim.make_vec(short, num_envs=2, render_mode="rgb_array", action_mode="vector"),
                               video_folder=str(tmp_path / "vector"), episode_trigger=lambda _: True)
    vector.reset(seed=0)
    for _ in range(22):
        vector.step(np.zeros((2, 2), np.float32))
    vector.close()
    single = RecordVideo(sim.make(short, render_mode="rgb_array", action_mode="vector"),
                         video_folder=str(tmp_path / "single"), episode_trigger=lambda _: True)
    single.reset(seed=0)
    for _ in range(20):
        single.step(np.zeros(2, np.float32))
    single.close()
    for folder in ("vector", "single"):
        videos = sorted((tmp_path / folder).glob("*.mp4"))
        assert videos and all(v.stat().st_size > 5_000 for v in videos), folder


def test_torchrl_trains_ppo_through_its_wrapper_of_the_batched_engine() -> None:
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "rl_libraries", Path(__file__).resolve().parent.parent / "benchmarks" / "rl_libraries.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)  # type: ignore[union-attr]
    rate, losses = bench.torchrl_ppo(num_envs=8, frames=1024, per_batch=512)
    assert len(losses) == 2 and all(np.isfinite(losses)) and rate > 0
