"""The simulator as Gymnasium's own tools expect it: registered ids with a TimeLimit and the env checker,
Gymnasium's statistics wrappers beside the project's metrics, the vector API exactly as ``SyncVectorEnv`` gives
it (same seeds, same actions, same answers, in every autoreset mode), partial resets, rendering, and pickling."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import RecordEpisodeStatistics
from gymnasium.wrappers.vector import RecordEpisodeStatistics as VectorEpisodeStatistics

import sim

# Prisoner Escape with 40-step episodes: every sub-env ends within a short test, by time-out if not before
SHORT = sim.get_domain("prisoner_escape").with_options(horizon=40)


@pytest.mark.parametrize("domain", ["prisoner_escape", "narco_interdiction"])
def test_every_domain_is_registered_with_a_time_limit_and_the_env_checker(domain: str) -> None:
    ident = sim.ENV_IDS[domain]
    assert ident == {"prisoner_escape": "PrisonerEscape-v0", "narco_interdiction": "NarcoInterdiction-v0"}[domain]
    env = gym.make(ident)
    cfg = sim.get_domain(domain)
    assert env.spec is not None and env.spec.max_episode_steps == cfg.horizon
    wrappers = []
    e = env
    while isinstance(e, gym.Wrapper):
        wrappers.append(type(e).__name__)
        e = e.env
    assert {"TimeLimit", "PassiveEnvChecker", "OrderEnforcing"} <= set(wrappers)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)  # the learning action mode
    assert gym.make(f"sim:{ident}").spec.id == ident  # importing sim on the way
    vec = gym.make_vec(ident, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(vec.unwrapped, sim.EvaderVectorEnv) and vec.num_envs == 4
    assert vec.unwrapped.engine.config.name == domain


@pytest.mark.parametrize("domain", ["prisoner_escape", "narco_interdiction"])
def test_gymnasium_statistics_wrappers_and_the_projects_metrics_live_side_by_side(domain: str) -> None:
    env = RecordEpisodeStatistics(gym.make(sim.ENV_IDS[domain]))
    env.reset(seed=1_000_001)
    total, done, info = 0.0, False, {}
    rng = np.random.default_rng(0)
    while not done:
        _, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        total, done = total + r, term or trunc
    assert info["episode"]["r"] == pytest.approx(total) and info["episode"]["l"] == info["metrics"]["time"]
    assert info["metrics"]["score"] == info["score"]

    for mode in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        short = sim.get_domain(domain).with_options(horizon=40)
        venv = sim.make_vec(short, num_envs=3, action_mode="vector", autoreset_mode=mode)
        wrapped = VectorEpisodeStatistics(venv)
        wrapped.reset(seed=5)
        ended = 0
        for _ in range(90):
            _, _, term, trunc, info = wrapped.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
            if "episode" in info:
                assert info["_episode"].sum() == (term | trunc).sum()
                ended += int(info["_episode"].sum())
        assert ended >= 3, mode


def _answers(env, seeds: list[int], steps: int, rng: np.random.Generator) -> list:
    out = [env.reset(seed=seeds)]
    for _ in range(steps):
        out.append(env.step(rng.uniform(-1, 1, (len(seeds), 2)).astype(np.float32)))
    return out


def _same(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), (where, sorted(set(a) ^ set(b)))
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert len(a) == len(b), where
        for x, y in zip(a, b, strict=True):
            assert (x is None) == (y is None), where
            if x is not None:
                np.testing.assert_array_equal(x, y, err_msg=where)
    elif isinstance(a, tuple | list):
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{k}]")
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_the_vector_env_answers_as_gymnasiums_sync_vector_env(mode: AutoresetMode) -> None:
    seeds = [11, 12, 13]
    batched = sim.make_vec(SHORT, num_envs=3, action_mode="vector", autoreset_mode=mode)
    singles = [sim.make(SHORT, action_mode="vector") for _ in seeds]
    reference = SyncVectorEnv([lambda e=e: e for e in singles], autoreset_mode=mode)
    ours = _answers(batched, seeds, 45, np.random.default_rng(3))  # every sub-env ends once, at step 40
    theirs = _answers(reference, seeds, 45, np.random.default_rng(3))
    assert reference.autoreset_mode == batched.autoreset_mode == batched.metadata["autoreset_mode"]
    for k, (a, b) in enumerate(zip(ours, theirs, strict=True)):
        _same(a, b, f"{mode.value} answer {k}")
    assert any("final_obs" in a[-1] or "metrics" in a[-1] for a in ours[1:])  # episodes did end in the run


def test_disabled_autoreset_waits_for_a_partial_reset_as_gymnasium_says() -> None:
    venv = sim.make_vec("prisoner_escape", num_envs=2, action_mode="vector", autoreset_mode="Disabled")
    venv.reset(seed=[1, 2])
    s = venv.engine.state  # sub-env 0 alone ends: moved onto its hideout
    s.evader_pos[0] = s.hideouts[0, 0]
    _, _, term, _, info = venv.step(np.zeros((2, 2), np.float32))
    _, _, term, _, info = venv.step(np.zeros((2, 2), np.float32)) if not term[0] else (None, None, term, None, info)
    assert term[0] and info["_metrics"].tolist() == [True, False] and info["metrics"]["success"][0] == 1.0
    with pytest.raises(RuntimeError, match="reset_mask"):
        venv.step(np.zeros((2, 2), np.float32))
    t1 = int(s.t[1])
    obs, info = venv.reset(seed=[99, 0], options={"reset_mask": np.array([True, False])})
    assert int(s.t[0]) == 0 and int(s.t[1]) == t1  # only the masked sub-env restarted
    assert info["_t"].tolist() == [True, False]
    np.testing.assert_array_equal(obs[0], sim.make("prisoner_escape", action_mode="vector").reset(seed=99)[0])
    venv.step(np.zeros((2, 2), np.float32))  # steps again
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0])})


def test_envs_pickle_small_and_come_back_equal() -> None:
    single = sim.make("narco_interdiction", view="local", action_mode="vector")
    vector = sim.make_vec("prisoner_escape", num_envs=4, autoreset_mode="SameStep")
    for env in (single, vector):
        blob = pickle.dumps(env)
        assert len(blob) < 10_000, len(blob)  # the constructor's arguments, not the world's arrays
        back = pickle.loads(blob)
        np.testing.assert_array_equal(env.reset(seed=3)[0], back.reset(seed=3)[0])
    assert pickle.loads(pickle.dumps(vector)).autoreset_mode == AutoresetMode.SAME_STEP


def test_the_vector_env_renders_a_frame_per_sub_env() -> None:
    venv = sim.make_vec("prisoner_escape", num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (800, 800, 3) and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])  # two episodes, two pictures
    assert sim.make_vec("prisoner_escape", num_envs=2).render() is None
