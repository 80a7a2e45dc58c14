"""The low level: the actor's contract, the shipped checkpoints, training smoke runs, the costmap builder
and selection on it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import sim
from models.costmap import (
    accumulate,
    finish,
    load_costmap,
    obstacle_grid,
    risk_events,
)
from models.path_scoring import path_costs, select
from models.sac import Actor, FeatureSpec
from models.small_batch_actor import SmallBatchPass
from models.train_sac import main
from models.trained_actor import MIN_ROWS, actor_path, load_actor, policy_noise

PE = sim.get_domain("prisoner_escape")


@pytest.mark.parametrize("waypoints", [True, False])
def test_actor_maps_any_finite_input_to_valid_actions(waypoints: bool) -> None:
    torch.manual_seed(0)
    spec = FeatureSpec.for_domain(PE, waypoints=waypoints)
    n = spec.obs_dim
    x = torch.cat([torch.randn(64, n), 1e6 * torch.randn(64, n), torch.zeros(1, n),
                   torch.full((1, n), float("nan")), torch.full((1, n), float("inf"))])
    for stochastic in (True, False):
        actor = Actor(spec, 64, stochastic)
        a, logp = actor(x)
        assert a.shape == (131, 2) and torch.isfinite(a).all() and (a.abs() <= 1).all() and torch.isfinite(logp).all()
        d1, _ = actor(x, deterministic=True)
        d2, _ = actor(x, deterministic=True)
        assert torch.equal(d1, d2)


def test_untrained_low_level_already_heads_for_the_waypoint() -> None:
    """The residual prior: before any training the mean action points at the current waypoint."""
    env = sim.make_vec("prisoner_escape", num_envs=16, reward="piece", action_mode="vector")
    obs, _ = env.reset(seed=4)
    actor = Actor(FeatureSpec.for_domain(PE, waypoints=True), 64, stochastic=True)
    with torch.no_grad():
        a = actor(torch.from_numpy(obs), deterministic=True)[0].numpy()
    w = obs[:, env.engine.layout.slice("waypoint")]
    cos = (a * w).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(w, axis=1)
    assert (cos > 0.97).all() and (np.linalg.norm(a, axis=1) > 0.8).all()


def test_policy_noise_is_per_episode_step_and_batch_invariant() -> None:
    alone = policy_noise(np.array([7]), np.array([3]))
    batch = policy_noise(np.array([1, 7, 7]), np.array([3, 3, 4]))
    assert np.array_equal(alone[0], batch[1]) and not np.array_equal(batch[1], batch[2])
    z = policy_noise(np.arange(20000), np.arange(20000) % 400)
    assert np.abs(z.mean(0)).max() < 0.05 and np.abs(z.std(0) - 1).max() < 0.05


@pytest.mark.parametrize("view", ["global", "local"])
def test_shipped_low_level_loads_and_acts_deterministically(view: str) -> None:
    assert actor_path("prisoner_escape", view).exists(), "the SAC low level must be shipped"
    policy = load_actor("prisoner_escape", view)
    assert policy.trained and policy.with_waypoint and not policy.actor.training
    env = sim.make_vec("prisoner_escape", num_envs=8, view=view, reward="piece")
    obs, _ = env.reset(seed=11)
    a1, a2 = policy.act_vectors(obs), policy.act_vectors(obs.copy())
    assert np.array_equal(a1, a2) and (np.hypot(*a1.T) <= 1 + 1e-9).all()
    noise = policy_noise(np.arange(8), np.zeros(8))
    s1, s2 = policy.act_vectors(obs, noise), policy.act_vectors(obs, noise)
    assert np.array_equal(s1, s2) and not np.array_equal(s1, a1)
    # one row alone gives the same action as in the batch, to the bit
    assert np.array_equal(policy.act_vectors(obs[3:4], noise[3:4]), s1[3:4])


def _spread_observations(view: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` observations 40 steps into episodes of random headings (pursuers near and far), and their noise."""
    env = sim.make_vec("prisoner_escape", num_envs=n, view=view, reward="piece")
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, *_ = env.step(np.stack([rng.uniform(0, 15, n), rng.uniform(-np.pi, np.pi, n)], axis=1))
    return obs, policy_noise(np.arange(n), np.full(n, 40))


@pytest.mark.parametrize("view", ["global", "local"])
def test_an_action_has_the_same_bits_alone_and_in_a_batch_of_any_size(view: str) -> None:
    """README: a step's result is bit for bit the same whether or not it was batched. The service batches up to
    256 steps (DRP_STEP_BATCH_SIZE) and the benchmark 25 episodes: every size up to 32 (where MKL's kernel choice
    changes) and every 9th up to 256, at shifting offsets, on one torch thread and two, with and without noise,
    must give each row the bits it gets alone."""
    policy = load_actor("prisoner_escape", view)
    n = 256
    obs, noise = _spread_observations(view, n)
    threads = torch.get_num_threads()
    try:
        for n_threads in (1, 2):
            torch.set_num_threads(n_threads)
            for z in (noise, None):
                alone = np.concatenate([policy.act_vectors(obs[i:i + 1], None if z is None else z[i:i + 1])
                                        for i in range(n)])
                for size in [*range(1, 33), *range(33, n + 1, 9), n]:
                    at = (7 * size) % (n + 1 - size)
                    rows = slice(at, at + size)
                    got = policy.act_vectors(obs[rows], None if z is None else z[rows])
                    assert np.array_equal(got, alone[rows]), (n_threads, z is None, size)
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize(("domain", "view", "role"), [("prisoner_escape", "global", "low_level"),
                                                      ("prisoner_escape", "local", "sac_only"),
                                                      ("narco_interdiction", "local", "ddpg_only")])
def test_small_batch_pass_is_used_exactly_where_it_gives_the_graphs_bits(domain: str, view: str, role: str) -> None:
    """RESULTS: fewer than MIN_ROWS rows act through the numba pass where it was verified at load. Either way the
    decision must be right: a verified pass gives the padded graph's bits on realistic observations (other than
    the probes it was verified on), for every small size, with and without noise; a refused one really differs."""
    policy = load_actor(domain, view, role)
    unverified = SmallBatchPass(policy.actor, MIN_ROWS)
    if policy.small is None:
        assert not unverified.agrees(policy.graph_action)
        return
    env = sim.make_vec(domain, num_envs=120, view=view, reward="piece" if role == "low_level" else "rl")
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(30):  # pursuers near and far, waypoints behind and ahead
        obs, *_ = env.step(np.stack([rng.uniform(0, env.config.evader_speed, 120), rng.uniform(-np.pi, np.pi, 120)], 1))
    noise = policy_noise(np.arange(120), np.full(120, 30))
    for size in range(1, MIN_ROWS):
        for at in range(0, 120 - size, 17):
            rows = slice(at, at + size)
            for z in (noise[rows], None):
                assert np.array_equal(policy.small(obs[rows], z), policy.graph_action(obs[rows], z)), \
                    (size, at, z is None)


@pytest.mark.parametrize("change", ["one block", "blocks of 64", "a weight"])
def test_small_batch_pass_that_rounds_differently_is_refused(change: str) -> None:
    """The load-time check catches a pass that rounds otherwise than the graph: sums in other blocks than MKL's
    (as on a CPU whose sgemm accumulates differently), or the first input's weights off by a thousandth."""
    policy = load_actor("prisoner_escape", "global")
    wrong = SmallBatchPass(policy.actor, MIN_ROWS)
    assert wrong.agrees(policy.graph_action) == (policy.small is not None)
    if change == "a weight":
        wrong.w0t[0] *= np.float32(1.001)  # the first input's weights into every hidden unit
    else:
        wrong.block = 256 if change == "one block" else 64
    assert not wrong.agrees(policy.graph_action)


@pytest.mark.parametrize("view", ["global", "local"])
def test_traced_actor_is_the_eager_actor_bit_for_bit(view: str) -> None:
    """RESULTS: the served actor is one traced graph, bit-identical to the eager ``Actor`` that training runs:
    the stochastic action for given noise, and zero noise for the deterministic one (the mean's tanh)."""
    policy = load_actor("prisoner_escape", view)
    obs, noise = _spread_observations(view, 256)
    for rows in (1, 16, 25, 64, 256):
        x, z = torch.from_numpy(obs[:rows]), torch.from_numpy(noise[:rows])
        with torch.inference_mode():
            assert torch.equal(policy.graph(x, z), policy.actor(x, noise=z)[0]), rows
            assert torch.equal(policy.graph(x, torch.zeros_like(z)), policy.actor(x, deterministic=True)[0]), rows


def test_checkpoint_of_another_kind_is_refused(tmp_path) -> None:
    from models import CheckpointError

    with pytest.raises(CheckpointError, match="not 'ddpg'"):
        load_actor("prisoner_escape", "global", "ddpg_only", checkpoint=actor_path("prisoner_escape"))



def test_every_training_argument_is_documented_in_help(capsys) -> None:
    """Each ``Args`` field has a docstring, and ``--help`` shows it beside the field's flag."""
    import dataclasses

    from models.train_sac import Args, field_docs

    docs = field_docs(Args)
    assert set(docs) == {f.name for f in dataclasses.fields(Args)} and all(docs.values())
    with pytest.raises(SystemExit):
        main(["--help"])
    shown = "".join(capsys.readouterr().out.split())  # argparse re-wraps the help text (and breaks at hyphens)
    for name, doc in docs.items():
        assert f"--{name.replace('_', '-')}" in shown and "".join(doc.split()) in shown, name

def test_smoke_run_trains_saves_and_resumes(tmp_path) -> None:
    common = ["--num-envs", "4", "--learning-starts", "64", "--batch-size", "32", "--buffer-size", "2000",
              "--hidden", "32", "--checkpoint-every", "128", "--out", str(tmp_path), "--threads", "1"]
    assert main([*common, "--total-steps", "256", "--detection-penalty", "2"]) == 0
    weights = tmp_path / "prisoner_escape_sac_global.safetensors"
    manifest = json.loads(weights.with_suffix(".json").read_text())
    assert manifest["kind"] == "sac" and manifest["metrics"]["env_steps"] == 256 and manifest["obs_dim"] == 27
    state = load_file(str(weights))
    assert all(torch.isfinite(v).all() for v in state.values())
    assert main([*common, "--total-steps", "384", "--resume"]) == 0
    assert json.loads(weights.with_suffix(".json").read_text())["metrics"]["env_steps"] == 384
    first = json.loads(weights.with_suffix(".json").read_text())
    tuned = tmp_path / "tuned"  # a fine-tune from it: its own count, and the lineage of what it started from
    assert main([*common[:-4], "--out", str(tuned), "--threads", "1", "--total-steps", "128", "--init-from",
                 str(weights), "--cd-start", "0.6", "--cd-end", "0.6"]) == 0
    fine = json.loads((tuned / "prisoner_escape_sac_global.json").read_text())
    assert fine["metrics"]["env_steps"] == 128 and fine["metrics"]["total_env_steps"] == 128 + 384
    assert fine["init_from"]["sha256"] == first["sha256"] and fine["init_from"]["env_steps"] == 384
    rows = (tmp_path / "prisoner_escape_sac_global_log.csv").read_text().splitlines()
    assert rows[0].startswith("env_steps") and (tmp_path / "prisoner_escape_sac_global_curve.png").exists()
    trained = load_actor("prisoner_escape", "global", checkpoint=weights)
    assert trained.act_vectors(np.zeros((2, 27), np.float32)).shape == (2, 2)
    ddpg = ["--algo", "ddpg", "--reward", "rl", "--waypoints", "none"]
    assert main([*common, *ddpg, "--total-steps", "192"]) == 0
    path = tmp_path / "prisoner_escape_ddpg_rl_global.safetensors"
    assert json.loads(path.with_suffix(".json").read_text())["obs_dim"] == 25
    assert not load_actor("prisoner_escape", "global", "ddpg_only", checkpoint=path).with_waypoint


def test_costmap_builder_puts_mass_where_a_planted_pursuer_stands() -> None:
    engine = sim.BatchedEngine(PE, 3, waypoints=False)
    engine.reset(seeds=[1, 2, 3])
    s = engine.state
    s.pursuer_pos[:] = 0.0
    s.pursuer_pos[1, 0] = s.evader_pos[1] + (6.0, 8.0)  # 10 cells from the evader of episode 1 only
    events = risk_events(s.evader_pos, s.pursuer_pos, None, epsilon=20.0)
    assert np.array_equal(events, s.evader_pos[1:2])
    blind = risk_events(s.evader_pos, s.pursuer_pos, np.zeros((3, 2), bool), epsilon=20.0)
    assert len(blind) == 0  # the local view counts only pursuers the evader sees
    world = sim.get_world(PE)
    grid = finish(accumulate(np.repeat(events, 5, axis=0), PE, sigma=24.0), obstacle_grid(PE, world))
    x, y = s.evader_pos[1]
    rows = grid.shape[0]
    peak = np.unravel_index(np.argmax(np.where(obstacle_grid(PE, world) > 0, -1, grid)), grid.shape)
    assert abs(peak[1] * 2428 / 242 - x) <= 15 and abs((rows - 1 - peak[0]) * 2428 / 242 - y) <= 15
    assert grid.max() == 1.0 and grid[peak] == pytest.approx(1.0, abs=0.05)
    far = grid[rows - 1 - int(y / 10 + 40) % rows, int(x / 10 + 40) % grid.shape[1]]
    assert far < 0.01 or far == 1.0  # nothing 400 cells away, unless an obstacle pixel


def test_shipped_costmap_and_selection() -> None:
    grid, resolution, manifest = load_costmap("prisoner_escape")
    assert grid.shape == (243, 243) and resolution == 10 and grid.min() >= 0 and grid.max() == 1.0
    assert manifest["metrics"]["episodes"] >= 300 and manifest["metrics"]["events"] > 1000
    # Selection: lowest cost among valid candidates; a hot zone over the chosen path moves the choice.
    from models import shipped_planner

    out = shipped_planner("prisoner_escape").sample(np.array([2300.0, 2200.0]),
                                                     np.array([[323.0, 1623.0], [376.0, 1190.0], [909.0, 510.0]]),
                                                     30, seed=0)
    k = select(out.paths, out.valid, grid, resolution)
    cost, _ = path_costs(out.paths, grid, resolution)
    assert out.valid[k] and cost[k] == cost[out.valid].min()
    hot = grid.copy()
    cx, cy = out.paths[k][5]
    yy, xx = np.mgrid[0:243, 0:243]
    hot[np.hypot(xx * 10 + 5 - cx, (242 - yy) * 10 + 5 - cy) <= 200] = 1.0
    k2 = select(out.paths, out.valid, hot, resolution)
    assert k2 != k and np.hypot(*(out.paths[k2] - (cx, cy)).T).min() > 100


@pytest.mark.parametrize("view", ["global", "local"])
def test_every_table1_method_runs_from_the_shipped_checkpoints(view: str) -> None:
    from sim.runner import run_episodes

    for method in ("a_star", "rrt_star", "vo", "ddpg", "sac", "diffusion_only", "diffusion_rl", "diffusion_rl_map"):
        (episode,) = run_episodes("prisoner_escape", view, method, [1_000_001], plugins=["models.learned_methods"])
        assert episode["time"] > 0 and episode["score"] == 50 * (2 * episode["success"] - 1) - episode["detections"]


def test_path_cost_is_the_spec_formula() -> None:
    """method.md §6 written out by hand for one path: 100 points uniform in waypoint index, truncated, read at
    (col = x // 10, row = 242 - y // 10); cost = sum of the pixel values × the dense path's length."""
    rng = np.random.default_rng(3)
    grid = rng.random((243, 243))
    path = rng.uniform(0, 2427, (10, 2))
    s = np.linspace(0, 9, 100)
    dense = np.trunc(np.stack([np.interp(s, np.arange(10), path[:, 0]), np.interp(s, np.arange(10), path[:, 1])], 1))
    length = sum(np.hypot(*(dense[k + 1] - dense[k])) for k in range(99))
    want = sum(grid[242 - int(y // 10), int(x // 10)] for x, y in dense) * length
    cost, got_length = path_costs(path[None], grid, 10.0)
    assert cost[0] == pytest.approx(want, rel=1e-12) and got_length[0] == pytest.approx(length, rel=1e-12)


def test_path_scoring_kernel_is_the_numpy_formula_to_the_bit() -> None:
    """``path_pixels``/``path_costs`` run as numba kernels; the reference is the vectorised numpy formula they
    replaced (the Table I and ablation numbers were made with it), for whole and fractional resolutions."""
    from models.diffusion.geometry import densify
    from models.path_scoring import path_pixels

    rng = np.random.default_rng(4)
    for resolution in (10.0, 12.5, 7.3):
        paths = rng.uniform(-300, 2700, size=(500, 10, 2))
        paths[:200] = np.round(paths[:200])
        grid = rng.random((int(2428 / resolution) + 1, int(2428 / resolution) + 1))
        cells = np.trunc(densify(paths))
        rows, cols = grid.shape
        col = np.clip((cells[..., 0] // resolution).astype(int), 0, cols - 1)
        row = np.clip(rows - 1 - (cells[..., 1] // resolution).astype(int), 0, rows - 1)
        length = np.hypot(*np.diff(cells, axis=1).transpose(2, 0, 1)).sum(axis=1)
        got_row, got_col, got_length = path_pixels(paths, grid.shape, resolution)
        np.testing.assert_array_equal(got_row, row)
        np.testing.assert_array_equal(got_col, col)
        np.testing.assert_array_equal(got_length, length)
        cost, _ = path_costs(paths, grid, resolution)
        np.testing.assert_array_equal(cost, grid[row, col].sum(axis=1) * length)


def test_rank_orders_valid_by_cost_then_length_then_index() -> None:
    from models.path_scoring import rank

    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(1, 60))
        cost = rng.choice([0.0, 1.0, 2.5, 7.0], n)  # many ties
        length = rng.choice([100.0, 150.0, 200.0], n)
        ok = rng.random(n) < 0.7
        expected = sorted(range(n), key=lambda k: (not ok[k], cost[k] if ok[k] else float("inf"), length[k], k))
        assert rank(cost, length, ok) == expected
