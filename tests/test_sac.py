"""SAC/DDPG training code (issue 6 groundwork): a tiny-budget smoke run and the actor's contract."""

from __future__ import annotations

import json

import torch
from safetensors.torch import load_file

from models.train_sac import Actor, main


def test_actor_maps_any_finite_input_to_valid_actions() -> None:
    torch.manual_seed(0)
    for stochastic in (True, False):
        actor = Actor(27, 64, stochastic)
        x = torch.cat([torch.randn(64, 27), 1e6 * torch.randn(64, 27), torch.full((1, 27), float("nan"))])
        a, logp = actor(x)
        assert a.shape == (129, 2) and torch.isfinite(a).all() and (a.abs() <= 1).all() and torch.isfinite(logp).all()
        d1, _ = actor(x, deterministic=True)
        d2, _ = actor(x, deterministic=True)
        assert torch.equal(d1, d2)


def test_smoke_run_trains_saves_and_resumes(tmp_path) -> None:
    common = ["--num-envs", "4", "--learning-starts", "64", "--batch-size", "32", "--buffer-size", "2000",
              "--hidden", "32", "--checkpoint-every", "128", "--out", str(tmp_path), "--threads", "1"]
    assert main([*common, "--total-steps", "256"]) == 0
    weights = tmp_path / "prisoner_escape_sac_global.safetensors"
    manifest = json.loads(weights.with_suffix(".json").read_text())
    assert manifest["kind"] == "sac" and manifest["metrics"]["env_steps"] == 256 and manifest["obs_dim"] == 27
    state = load_file(str(weights))
    assert all(torch.isfinite(v).all() for v in state.values())
    assert main([*common, "--total-steps", "384", "--resume"]) == 0
    assert json.loads(weights.with_suffix(".json").read_text())["metrics"]["env_steps"] == 384
    rows = (tmp_path / "prisoner_escape_sac_global_log.csv").read_text().splitlines()
    assert rows[0].startswith("env_steps") and (tmp_path / "prisoner_escape_sac_global_curve.png").exists()
    ddpg = ["--algo", "ddpg", "--reward", "rl", "--waypoints", "none"]
    assert main([*common, *ddpg, "--total-steps", "192"]) == 0
    assert json.loads((tmp_path / "prisoner_escape_ddpg_global.json").read_text())["obs_dim"] == 25
