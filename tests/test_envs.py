"""Gymnasium API: env_checker, spaces, autoreset, waypoints, errors."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim


@pytest.mark.parametrize("domain", ["prisoner_escape", "narco_interdiction"])
@pytest.mark.parametrize(("view", "reward", "mode"), [("global", "rl", "polar"), ("local", "piece", "vector")])
def test_env_checker_passes(domain, view, reward, mode) -> None:
    """Gymnasium's checker with its warnings as errors: the vector action mode passes clean; the polar one warns
    about its asymmetric box and nothing else (it is for scripted policies; learners get the vector mode)."""
    env = gym.make(sim.ENV_IDS[domain], view=view, reward=reward, action_mode=mode, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    said = [str(w.message) for w in seen]
    if mode == "vector":
        assert said == []
    else:
        assert len(said) == 1 and "symmetric and normalized" in said[0]
    size = env.observation_space.shape[0]
    base = 25 if domain == "prisoner_escape" else 35
    assert size == base + (2 if reward == "piece" else 0)


def test_episode_runs_to_the_end_with_metrics_in_info() -> None:
    env = sim.make("prisoner_escape", reward="rl")
    obs, info = env.reset(seed=1_000_001)
    assert env.observation_space.contains(obs)
    assert info["detected_by_camera"] and info["hideout_reached"] == -1
    hideouts = env.engine.state.hideouts[0].copy()
    total, done, detections = 0.0, False, 0
    while not done:
        obs, r, term, trunc, info = env.step(np.array([15.0, -2.3]))
        # The 'rl' reward of prisoner_escape.md §14 from what the step reports: +50 within 61 of a hideout, -1 for
        # a counted detection, -1 within 150 of the mountain centre (1600, 1800), -50 at the timeout.
        p = info["evader_position"]
        want = 50.0 * (np.hypot(*(hideouts - p).T).min() <= 61) - (info["detections"] - detections) \
            - (np.hypot(p[0] - 1600, p[1] - 1800) <= 150) - 50.0 * trunc
        assert r == want, info
        total, detections, done = total + r, info["detections"], term or trunc
        assert env.observation_space.contains(obs)
    m = info["metrics"]
    assert set(m) == {"score", "detections", "success", "time", "closest_distance"}
    assert m["detections"] == info["detections"]
    # This episode ends in a hideout after the latch step: +50 twice, and one -1 per detection (score + 50).
    assert m["success"] == 1.0 and total == 100.0 - m["detections"] == m["score"] + 50.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([15.0, 0.0]))


def test_step_before_reset_and_bad_shapes() -> None:
    env = sim.make("prisoner_escape")
    with pytest.raises(RuntimeError):
        env.step(np.array([1.0, 0.0]))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(seed=0, options={"bogus": 1})


def test_vector_actions_map_to_speed_and_heading() -> None:
    np.testing.assert_allclose(sim.vector_to_polar(np.array([[3.0, 4.0], [0.3, 0.0]]), 15.0),
                               [[15.0, np.arctan2(4, 3)], [4.5, 0.0]])


def test_explicit_waypoints_show_in_the_observation() -> None:
    env = sim.make("prisoner_escape", reward="piece")
    obs, info = env.reset(seed=3)
    start = info["evader_position"]
    path = np.stack([np.linspace(start[0], 300, 10), np.linspace(start[1], 300, 10)], axis=1)
    obs, info = env.reset(seed=3, options={"waypoints": path})
    assert obs[env.engine.layout.slice("waypoint")] == pytest.approx((path[1] - start) / 2428, abs=1e-6)
    assert info["waypoint_index"] == 1


def test_vector_env_next_step_autoreset() -> None:
    venv = sim.make_vec("prisoner_escape", num_envs=4, reward="rl")
    obs, info = venv.reset(seed=10)
    assert obs.shape == (4, 25) and venv.observation_space.contains(obs)
    # Episode 2 is staged next to a hideout so it ends first.
    s = venv.engine.state
    s.evader_pos[2] = s.hideouts[2, 0]
    acts = np.tile([0.0, 0.0], (4, 1))
    _, _, term, _, _ = venv.step(acts)
    assert not term[2]
    _, rew, term, _, _ = venv.step(acts)
    assert term[2] and rew[2] > 0 and not term[[0, 1, 3]].any()
    _, rew, term, _, info = venv.step(acts)  # the reset happens now
    assert info["t"][2] == 0 and rew[2] == 0 and not term[2] and info["t"][0] == 3


def test_vector_env_same_step_autoreset_and_seeding_matches_single_env() -> None:
    venv = sim.make_vec("prisoner_escape", num_envs=3, reward="rl", autoreset_mode="SameStep")
    obs, _ = venv.reset(seed=[7, 8, 9])
    single = sim.make("prisoner_escape", reward="rl")
    o1, _ = single.reset(seed=8)
    np.testing.assert_array_equal(obs[1], o1)
    s = venv.engine.state
    s.evader_pos[0] = s.hideouts[0, 1]
    acts = np.tile([0.0, 0.0], (3, 1))
    venv.step(acts)
    _, _, term, _, info = venv.step(acts)
    assert term[0] and info["_final_obs"].tolist() == [True, False, False] and info["final_obs"][1] is None
    assert info["final_info"]["metrics"]["success"][0] == 1.0 and info["final_info"]["_metrics"][0]
    assert venv.engine.state.t[0] == 0  # already reset
