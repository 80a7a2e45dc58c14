"""Diffusion planner: schedule, constraints, sampling, checkpoints, dataset."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import torch

import models
from models.checkpoint import CHECKPOINT_DIR, CheckpointError, save_checkpoint, sha256_file
from models.dataset import build, downsample, load_dataset
from models.diffusion.geometry import PathGeometry
from models.diffusion.network import DenoiserConfig, PathDenoiser
from models.diffusion.planner import DiffusionPlanner
from models.diffusion.schedule import DiffusionScheduler, SchedulerConfig, cosine_alphas_cumprod
from sim.domains import NARCO_INTERDICTION, PRISONER_ESCAPE
from sim.world import get_world

M = np.array([1600.0, 1800.0])


def test_schedule_matches_the_spec() -> None:
    a = cosine_alphas_cumprod(10)
    betas = 1 - a / torch.cat([torch.ones(1, dtype=a.dtype), a[:-1]])
    np.testing.assert_allclose(betas.numpy(), [0.0279, 0.0755, 0.1244, 0.1772, 0.2373, 0.3099, 0.4040, 0.5370,
                                               0.7438, 0.9990], atol=1e-4)
    np.testing.assert_allclose(a.sqrt().numpy(), [0.9859, 0.9480, 0.8871, 0.8047, 0.7027, 0.5838, 0.4507, 0.3067,
                                                  0.1552, 0.0049], atol=1e-4)
    s = DiffusionScheduler(SchedulerConfig(num_train_timesteps=10))
    np.testing.assert_allclose(s._sigma[::-1], [0, 0.144, 0.243, 0.327, 0.407, 0.488, 0.578, 0.687, 0.831, 0.987],
                               atol=2e-3)
    s.set_timesteps(4)
    assert s.timesteps.tolist() == [9, 6, 3, 0]
    x0 = torch.randn(5, 10, 2)
    assert torch.equal(s.step(x0, 3, torch.randn(5, 10, 2)), x0)  # the last step returns the prediction
    with pytest.raises(ValueError, match="num_inference_steps"):
        s.set_timesteps(11)



def test_scheduler_settings_live_in_one_config() -> None:
    """The manifest's sampling settings become one SchedulerConfig; the scheduler reads steps and noise from it."""
    config = SchedulerConfig.from_manifest({"inference_steps": 5, "noise_scale": 3.0}, 10)
    assert (config.num_train_timesteps, config.inference_steps, config.noise_scale) == (10, 5, 3.0)
    assert SchedulerConfig.from_manifest({}, 10) == SchedulerConfig(10, 10, 1.0)
    assert SchedulerConfig.from_manifest({"inference_steps": 5}, 10, num_inference_steps=4).inference_steps == 4
    s = DiffusionScheduler(config)
    assert s.timesteps.tolist() == [9, 7, 4, 2, 0] and s.noise_scale == 3.0
    x0, x, z = torch.randn(3, 10, 2), torch.randn(3, 10, 2), torch.randn(3, 10, 2)
    widened = s.step(x0, 0, x, noise=z) - s.step(x0, 0, x, noise=torch.zeros_like(z))
    torch.testing.assert_close(widened, 3.0 * s._sigma[0] * z)
    with pytest.raises(ValueError, match="training timesteps"):
        DiffusionPlanner(PathDenoiser(DenoiserConfig(hidden=8, blocks=1)), None, SchedulerConfig(20))  # type: ignore[arg-type]
    shipped = models.load_planner("prisoner_escape")
    assert shipped.scheduler.config == SchedulerConfig(10, 5, 3.0)  # the shipped manifest's settings
    assert models.load_planner("prisoner_escape", num_inference_steps=10).scheduler.timesteps.numel() == 10

@pytest.fixture(scope="module")
def geometry() -> PathGeometry:
    return PathGeometry.for_domain(PRISONER_ESCAPE, get_world(PRISONER_ESCAPE))


def test_inpaint_and_projection(geometry: PathGeometry) -> None:
    x = torch.zeros(2, 10, 2)
    start = torch.tensor([[0.9, 0.9], [0.5, 0.5]])
    target = torch.tensor([[-0.9, -0.9], [-0.5, 0.0]])
    x[0, 8] = torch.tensor([-0.85, -0.9])  # within 0.1 of the target: snapped
    geometry.inpaint(x, start, target)
    assert torch.equal(x[:, 0], start) and torch.equal(x[:, -1], target) and torch.equal(x[0, 8], target[0])
    centre = torch.from_numpy(geometry.normalise(M)).float()
    y = torch.stack([centre + 0.01, torch.tensor([1.5, -3.0]), torch.tensor([0.0, 0.0])])[None].repeat(1, 1, 1)
    geometry.project(y)
    cells = geometry.cells(y[0].numpy())
    assert math.dist(cells[0], M) == pytest.approx(geometry.projection_radius, abs=1e-3)  # pushed out radially
    assert geometry.projection_radius == 165.0  # outside the 160-cell deflection band
    assert geometry.cells(y[0, 1].numpy()).tolist() == pytest.approx([2427.0, 0.0])  # clamped into the map


def test_validity_catches_a_segment_through_the_mountain(geometry: PathGeometry) -> None:
    good = np.stack([np.linspace(2300, 300, 10), np.linspace(2300, 300, 10)], axis=1)  # the diagonal misses it
    bad = np.stack([np.linspace(1600, 1600, 10), np.linspace(2300, 1300, 10)], axis=1)  # straight through it
    paths = np.stack([good, bad])
    ok = geometry.valid(paths, paths[:, 0], paths[:, -1])
    assert ok.tolist() == [True, False]
    wrong_end = geometry.valid(good[None], good[0] + 5, good[-1])
    assert not wrong_end[0]


def _tiny_planner(geometry: PathGeometry, seed: int = 0) -> DiffusionPlanner:
    torch.manual_seed(seed)
    return DiffusionPlanner(PathDenoiser(DenoiserConfig(hidden=32, blocks=1)), geometry,
                            SchedulerConfig(10, num_inference_steps=10))


def _dense_clearance(paths: np.ndarray) -> np.ndarray:
    s = np.linspace(0, 9, 100)
    i = np.minimum(s.astype(int), 8)
    f = (s - i)[None, :, None]
    dense = paths[:, i] * (1 - f) + paths[:, i + 1] * f
    return np.hypot(dense[..., 0] - M[0], dense[..., 1] - M[1]).min(axis=1)


def test_sampler_constraints_hold_on_random_conditions(geometry: PathGeometry) -> None:
    planner = _tiny_planner(geometry)  # untrained: the constraints must hold whatever the network says
    rng = np.random.default_rng(0)
    for trial in range(5):
        start = rng.uniform([2078, 2078], [2427, 2427]).round()
        hideouts = np.array(PRISONER_ESCAPE.hideouts_known[:1] + PRISONER_ESCAPE.hideouts_unknown[trial:trial + 2])
        out = planner.sample(start, hideouts, 31, seed=trial)
        assert out.paths.shape == (31, 10, 2) and out.valid.shape == (31,)
        assert np.bincount(out.hideout_index).tolist() == [10, 10, 11]
        np.testing.assert_array_equal(out.paths[:, 0], np.repeat(start[None], 31, 0))
        np.testing.assert_array_equal(out.paths[:, -1], hideouts[out.hideout_index])
        assert (out.paths >= 0).all() and (out.paths <= 2427).all()
        clear = _dense_clearance(out.paths)
        assert (clear[out.valid] > 140).all()  # every path called valid is valid
        assert (clear[~out.valid] <= 140).all()  # and none is called invalid for nothing
        assert 1 <= out.rounds <= 11


def test_same_seed_same_paths(geometry: PathGeometry) -> None:
    planner = _tiny_planner(geometry)
    hideouts = np.array([(323, 1623), (376, 1190)], dtype=float)
    a = planner.sample((2300, 2200), hideouts, 20, seed=7)
    b = planner.sample((2300, 2200), hideouts, 20, seed=7)
    c = planner.sample((2300, 2200), hideouts, 20, seed=8)
    np.testing.assert_array_equal(a.paths, b.paths)
    assert not np.array_equal(a.paths, c.paths)
    one = planner.sample((2300, 2200), hideouts[:1], 5, seed=1)
    assert (one.hideout_index == 0).all()
    five = np.array([(323, 1623), (376, 1190), (909, 510), (80, 2274), (1145, 182)], dtype=float)
    many = planner.sample((2300, 2200), five, 23, seed=3)  # more hideouts than the model's condition holds
    assert np.bincount(many.hideout_index).tolist() == [4, 4, 4, 4, 7]
    np.testing.assert_array_equal(many.paths[:, -1], five[many.hideout_index])
    with pytest.raises(ValueError, match="hideouts"):
        planner.sample((2300, 2200), np.zeros((0, 2)), 5)


def test_checkpoint_round_trip_and_refusals(tmp_path, geometry: PathGeometry) -> None:
    model = PathDenoiser(DenoiserConfig(hidden=32, blocks=1))
    weights = tmp_path / "prisoner_escape_diffusion.safetensors"
    save_checkpoint(weights, model, {"kind": "diffusion", "domain": "prisoner_escape", "model": model.config.to_dict()})
    loaded = models.load_planner("prisoner_escape", checkpoint=weights)
    for k, v in model.state_dict().items():
        assert torch.equal(loaded.model.state_dict()[k], v)  # bit for bit
    with pytest.raises(CheckpointError, match="trained for 'prisoner_escape'"):
        models.load_planner("narco_interdiction", checkpoint=weights)
    manifest = json.loads(weights.with_suffix(".json").read_text())
    # A manifest whose config does not fit the weights.
    bad_cfg = tmp_path / "cfg" / weights.name
    bad_cfg.parent.mkdir()
    shutil.copy(weights, bad_cfg)
    bad_cfg.with_suffix(".json").write_text(json.dumps({**manifest, "model": {**manifest["model"], "hidden": 64}}))
    with pytest.raises(CheckpointError, match="does not fit"):
        models.load_planner("prisoner_escape", checkpoint=bad_cfg)
    # Flipped bytes: refused by the hash.
    corrupt = tmp_path / "bad" / weights.name
    corrupt.parent.mkdir()
    shutil.copy(weights, corrupt)
    shutil.copy(weights.with_suffix(".json"), corrupt.with_suffix(".json"))
    raw = bytearray(corrupt.read_bytes())
    raw[-10] ^= 0xFF
    corrupt.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="corrupted"):
        models.load_planner("prisoner_escape", checkpoint=corrupt)
    corrupt.with_suffix(".json").unlink()
    with pytest.raises(CheckpointError, match="no manifest"):
        models.load_planner("prisoner_escape", checkpoint=corrupt)
    with pytest.raises(CheckpointError, match="does not exist"):
        models.load_planner("prisoner_escape", checkpoint=tmp_path / "missing.safetensors")


@pytest.mark.parametrize("domain", ["prisoner_escape", "narco_interdiction"])
def test_shipped_planner_samples_valid_paths(domain: str) -> None:
    planner = models.load_planner(domain)
    manifest = json.loads((CHECKPOINT_DIR / f"{domain}_diffusion.json").read_text())
    assert manifest["sha256"] == sha256_file(CHECKPOINT_DIR / f"{domain}_diffusion.safetensors")
    cfg = PRISONER_ESCAPE if domain == "prisoner_escape" else NARCO_INTERDICTION
    from models.dataset import episode_conditions

    starts, hideouts, _ = episode_conditions(cfg, np.arange(50_000, 50_010))
    valid = [planner.sample(s, h, 30, seed=i).first_round_valid.mean() for i, (s, h) in enumerate(zip(
        starts, hideouts, strict=True))]
    assert np.mean(valid) > 0.95


def test_downsample_keeps_endpoints_and_spacing() -> None:
    raw = np.stack([np.linspace(0, 1000, 57), 300 * np.sin(np.linspace(0, 3, 57)) + 500], axis=1)
    raw[0] = (3.7, 500.2)
    out = downsample(raw, 10)
    assert out.shape == (10, 2) and (out == np.trunc(out)).all()
    assert out[0].tolist() == [3.0, 500.0] and out[-1].tolist() == np.trunc(raw[-1]).tolist()
    gaps = np.hypot(*np.diff(out, axis=0).T)
    assert gaps.std() / gaps.mean() < 0.05  # equal arc length (to truncation)
    short = downsample(raw[:4], 10)  # fewer than 10 nodes: all kept
    assert short[0].tolist() == [3.0, 500.0] and short.shape == (10, 2)


def test_dataset_is_deterministic_and_resumes(tmp_path) -> None:
    a = build("prisoner_escape", 6, 2, tmp_path / "a", workers=1, shard=4)
    b = build("prisoner_escape", 6, 2, tmp_path / "b", workers=1, shard=4)
    da, meta = load_dataset(a)
    db, _ = load_dataset(b)
    for k in da:
        np.testing.assert_array_equal(da[k], db[k])
    assert meta["planner"]["range"] == 50.0 and meta["train"] == 6
    assert da["split"].tolist() == ["train"] * 6 + ["val"] * 2
    geometry = PathGeometry.for_domain(PRISONER_ESCAPE, get_world(PRISONER_ESCAPE))
    targets = da["hideouts"][np.arange(8), da["target"]]
    assert geometry.valid(da["waypoints"].astype(float), da["start"], targets).mean() >= 0.75
    shard = next((tmp_path / "a" / "prisoner_escape_shards").iterdir())
    stamp = shard.stat().st_mtime_ns
    build("prisoner_escape", 6, 2, tmp_path / "a", workers=1, shard=4)  # resumes: finished shards are kept
    assert shard.stat().st_mtime_ns == stamp


def test_diffusion_only_method_through_the_benchmark_plugin() -> None:
    from sim.runner import prepare, run_episodes

    seeds = [1_000_001, 1_000_002, 1_000_003]
    episodes = run_episodes("prisoner_escape", "global", "diffusion_only", seeds, plugins=["models.learned_methods"])
    assert all(e["success"] == 1.0 for e in episodes)
    engine, _ = prepare("prisoner_escape", "global", "diffusion_only", seeds[:1], plugins=["models.learned_methods"])
    planner = models.shipped_planner("prisoner_escape")
    s = engine.state
    target = s.hideouts[0][np.random.default_rng(seeds[0]).integers(3)]
    expected = planner.sample(s.evader_pos[0], target[None], 1, seed=seeds[0]).paths[0]
    np.testing.assert_array_equal(s.waypoints[0], expected)  # the episode follows its seeded diffusion path


def test_batched_requests_match_single_requests() -> None:
    planner = models.load_planner("prisoner_escape")
    reqs = [((2300.0, 2200.0), np.array([(323.0, 1623.0), (376.0, 1190.0), (909.0, 510.0)]), 30, 1),
            ((2100.0, 2400.0), np.array([(1145.0, 182.0)]), 1, 2),
            ((2400.0, 2100.0), np.array([(80.0, 2274.0), (279.0, 477.0)]), 12, 3)]
    together = planner.sample_many(reqs)
    for (start, hideouts, n, seed), got in zip(reqs, together, strict=True):
        alone = planner.sample(start, hideouts, n, seed=seed)
        np.testing.assert_array_equal(got.hideout_index, alone.hideout_index)
        np.testing.assert_array_equal(got.paths, alone.paths)  # bit for bit: batching changes nothing
        assert got.valid.all() and alone.valid.all()


def test_scripted_denoiser_is_the_eager_one_bit_for_bit() -> None:
    """Sampling runs the TorchScript graph; training and the reference are the eager module: same bits, for small
    and large batches, with and without per-sample condition rows."""
    torch.manual_seed(3)
    model = PathDenoiser(DenoiserConfig()).eval()
    graph = model.scripted()
    with torch.inference_mode():
        for b, g in ((1, 1), (5, 2), (50, 3), (800, 48)):
            x, cond = torch.randn(b, 10, 2), torch.randn(g, 8)
            t = torch.randint(0, 10, (g,))
            groups = None if g == 1 else torch.arange(b) * g // b
            assert torch.equal(graph(x, t, cond, groups), model(x, t, cond, groups)), (b, g)
        model.inp_x.weight.add_(1.0)  # shared parameters: an update shows in the graph
        x, t, cond = torch.randn(20, 10, 2), torch.zeros(1, dtype=torch.long), torch.randn(1, 8)
        assert torch.equal(graph(x, t, cond, None), model(x, t, cond, None))


def test_repair_skips_only_segments_that_cannot_ask_to_move(geometry: PathGeometry) -> None:
    """The repair skips the dense points of segments farther than the radius from every centre; the result must be
    the unpruned loop's, bit for bit, on paths that cross the mountain, graze it and miss it."""
    rng = np.random.default_rng(2)
    cells = rng.uniform(0, 2427, size=(600, 10, 2))
    cells[:200] = M + rng.normal(0, 250, size=(200, 10, 2))  # around the mountain
    x = torch.from_numpy(geometry.normalise(cells).astype(np.float32))
    pruned, full = geometry.repair(x.clone()), geometry.repair(x.clone(), prune=False)
    assert torch.equal(pruned, full)
    assert not torch.equal(full, x)  # the paths did need repairs


def _project_with_torch(geometry: PathGeometry, x: torch.Tensor) -> torch.Tensor:
    """The projection written as torch operations on the whole batch (how it was before the kernel): the oracle the
    kernel is held to, bit for bit."""
    upper = torch.from_numpy(geometry.upper).to(x.dtype)
    torch.maximum(torch.minimum(x, upper), torch.tensor(-1.0, dtype=x.dtype), out=x)
    scale = torch.tensor(geometry.scale / 2.0, dtype=x.dtype)
    for cx, cy in geometry.circles:
        centre = torch.tensor([cx, cy], dtype=x.dtype) / (scale * 2.0) * 2.0 - 1.0
        d = (x - centre) * scale
        r = d.norm(dim=2, keepdim=True)
        pushed = centre + d / r.clamp_min(1e-6) * geometry.projection_radius / scale
        x.copy_(torch.where(r < geometry.projection_radius, pushed, x))
    return x


def test_sampling_kernels_are_the_torch_operations_bit_for_bit(geometry: PathGeometry) -> None:
    """Sampling inpaints and projects in numba kernels; training inpaints with torch (differentiable). Both must
    give the same float32 bits, on paths around the mountain, near the target and off the map."""
    rng = np.random.default_rng(4)
    cells = rng.uniform(-300, 2700, size=(500, 10, 2))
    cells[:250] = M + rng.normal(0, 200, size=(250, 10, 2))
    x = torch.from_numpy(geometry.normalise(cells).astype(np.float32))
    start = torch.from_numpy(rng.uniform(-1, 1, size=(500, 2)).astype(np.float32))
    target = x[:, 7] + torch.from_numpy(rng.normal(0, 0.06, size=(500, 2)).astype(np.float32))  # some snap
    with torch.enable_grad():
        reference = geometry.inpaint(x.clone().requires_grad_() + 0, start, target).detach()  # the torch path
    kernel = geometry.inpaint(x.clone(), start, target)
    assert torch.equal(kernel, reference)
    assert (kernel == target[:, None]).all(dim=2)[:, 1:-1].any()  # waypoints did snap
    projected = geometry.project(kernel.clone())
    assert torch.equal(projected, _project_with_torch(geometry, kernel.clone()))
    assert not torch.equal(projected, kernel)  # some waypoints were inside the disc or off the map


def test_a_fused_sampling_step_is_the_scheduler_step_between_the_constraints(geometry: PathGeometry) -> None:
    """``constrained_step`` runs the prediction's inpainting, the scheduler's step (its noise included) and the
    result's inpainting and projection in one kernel: the same float32 bits as the torch step between the two
    kernels, on every step of the shipped schedule, around the mountain and off the map."""
    scheduler = models.load_planner("prisoner_escape").scheduler
    rng = np.random.default_rng(9)
    noisy = 0
    for i in range(len(scheduler.timesteps)):
        cells = rng.uniform(-300, 2700, size=(300, 10, 2))
        cells[:150] = M + rng.normal(0, 200, size=(150, 10, 2))
        x = torch.from_numpy(geometry.normalise(cells).astype(np.float32))
        x0 = x + torch.from_numpy(rng.normal(0, 0.2, size=x.shape).astype(np.float32))
        start = torch.from_numpy(rng.uniform(-1, 1, size=(300, 2)).astype(np.float32))
        target = x0[:, 6] + torch.from_numpy(rng.normal(0, 0.06, size=(300, 2)).astype(np.float32))
        noise = torch.randn(x.shape, generator=torch.Generator().manual_seed(i)) if scheduler.needs_noise(i) else None
        noisy += noise is not None
        want = geometry.project(geometry.inpaint(scheduler.step(geometry.inpaint(x0.clone(), start, target), i,
                                                                x.clone(), noise=noise), start, target))
        got = geometry.constrained_step(x0.clone(), x.clone(), noise, scheduler, i, start, target)
        assert torch.equal(got, want), i
        assert not torch.equal(got, x)
    assert 0 < noisy < len(scheduler.timesteps)  # steps with noise and the last, without


def test_bf16_products_stay_close_to_fp32_and_valid(monkeypatch: pytest.MonkeyPatch) -> None:
    """bf16 rounds only the blocks' products: the paths move by cells, not hundreds, and stay valid; the fp32
    planner's graph is untouched (its model keeps fp32 weights)."""
    fp32 = models.load_planner("prisoner_escape", precision="fp32")
    bf16 = models.load_planner("prisoner_escape", precision="bf16")
    start, hideouts = (2300.0, 2200.0), np.array([(323.0, 1623.0), (376.0, 1190.0), (909.0, 510.0)])
    a, b = fp32.sample(start, hideouts, 50, seed=4), bf16.sample(start, hideouts, 50, seed=4)
    gap = np.abs(a.paths - b.paths)
    assert b.valid.all() and 0 < gap.mean() < 5.0, gap.mean()
    assert all(blk.fc1.weight.dtype == torch.float32 for blk in fp32.model.blocks)
    assert bf16.precision == "bf16" and fp32.precision == "fp32"
    monkeypatch.setenv("DRP_PLANNER_PRECISION", "auto")
    monkeypatch.setattr("models.diffusion.planner.native_bf16", lambda: True)
    assert models.load_planner("prisoner_escape").precision == "bf16"
    monkeypatch.setattr("models.diffusion.planner.native_bf16", lambda: False)
    assert models.load_planner("prisoner_escape").precision == "fp32"
    with pytest.raises(ValueError, match="precision"):
        models.load_planner("prisoner_escape", precision="fp8")
