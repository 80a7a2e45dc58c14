"""Train the diffusion path denoiser on the RRT* dataset (one file, top to bottom).

    python -m models.train_diffusion --domain prisoner_escape [--epochs 300] [--out models/checkpoints]

x0-prediction with an L1 loss on the inpainted prediction (method.md §2), Adam, gradient clipping, validation every
``val_every`` epochs on a fixed noise draw, early stopping on the validation loss, best weights kept. Writes
``<domain>_diffusion.safetensors`` + ``.json`` (manifest) and a CSV log of the losses.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from sim.domains import get_domain
from sim.world import get_world

from .checkpoint import checkpoint_dir, save_checkpoint
from .dataset import content_sha256, load_dataset
from .diffusion.geometry import PathGeometry
from .diffusion.network import DenoiserConfig, PathDenoiser
from .diffusion.planner import DiffusionPlanner
from .diffusion.schedule import DiffusionScheduler, SchedulerConfig


@dataclass
class Args:
    domain: str = "prisoner_escape"
    data: str = ""  # default: data/<domain>_paths.npz
    out: str = ""  # default: the package's models/checkpoints
    seed: int = 0
    epochs: int = 300
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    hidden: int = 128
    blocks: int = 3
    num_train_timesteps: int = 10
    val_every: int = 2
    patience: int = 15  # validations without improvement before stopping
    threads: int = 2
    max_minutes: float = 60.0
    loss: str = "l1"  # "l1" (the reference) or "mse" (what the DDPM posterior assumes: E[x0 | x_t])
    noise_scale: float = 3.0  # shipped sampler temperature: RRT*-level diversity (benchmarks/RESULTS.md)
    inference_steps: int = 5  # shipped default (benchmarks/RESULTS.md: validity and speed by step count)


def tensors_of(arrays: dict[str, np.ndarray], mask: np.ndarray, geometry: PathGeometry
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised paths (N, W, 2) and conditions (N, 8): start + hideouts (known first)."""
    x0 = geometry.normalise(arrays["waypoints"][mask].astype(np.float64))
    cond = np.concatenate([geometry.normalise(arrays["start"][mask][:, None].astype(np.float64)),
                           geometry.normalise(arrays["hideouts"][mask].astype(np.float64))], axis=1)
    return torch.from_numpy(x0).float(), torch.from_numpy(cond.reshape(len(cond), -1)).float()


def loss_on(model: PathDenoiser, scheduler: DiffusionScheduler, geometry: PathGeometry, x0: torch.Tensor,
            cond: torch.Tensor, generator: torch.Generator, kind: str = "l1") -> torch.Tensor:
    t = torch.randint(0, scheduler.num_train_timesteps, (len(x0),), generator=generator)
    noise = torch.randn(x0.shape, generator=generator)
    start, target = x0[:, 0].clone(), x0[:, -1].clone()
    xt = geometry.inpaint(scheduler.add_noise(x0, noise, t), start, target)
    pred = geometry.inpaint(model(xt, t, cond).clone(), start, target)
    err = pred - x0
    return err.abs().mean() if kind == "l1" else err.pow(2).mean()


def sample_validity(planner: DiffusionPlanner, arrays: dict[str, np.ndarray], mask: np.ndarray, n: int = 100,
                    per: int = 30) -> float:
    """Fraction of paths valid on the first sampling round, over n validation conditions."""
    idx = np.flatnonzero(mask)[:n]
    ok = sum(int(planner.sample(arrays["start"][i], arrays["hideouts"][i], per, seed=int(i)).first_round_valid.sum())
             for i in idx)
    return ok / (len(idx) * per)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.train_diffusion", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    args = Args(**vars(parser.parse_args(argv)))
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    cfg = get_domain(args.domain)  # a name, a world file or a bundle folder
    name = cfg.name
    world = get_world(cfg)
    geometry = PathGeometry.for_domain(cfg, world)
    data_path = Path(args.data or f"data/{name}_paths.npz")
    arrays, meta = load_dataset(data_path)
    if meta["domain"] != name:
        raise SystemExit(f"{data_path} holds {meta['domain']} paths, not {name}")
    train_x, train_c = tensors_of(arrays, arrays["split"] == "train", geometry)
    val_x, val_c = tensors_of(arrays, arrays["split"] == "val", geometry)

    config = DenoiserConfig(num_waypoints=cfg.num_waypoints, cond_dim=train_c.shape[1],
                            hidden=args.hidden, blocks=args.blocks, num_train_timesteps=args.num_train_timesteps)
    model = PathDenoiser(config)
    scheduler = DiffusionScheduler(SchedulerConfig(args.num_train_timesteps))
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    out = Path(args.out) if args.out else checkpoint_dir(args.domain)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / f"{name}_diffusion_log.csv"
    gen = torch.Generator().manual_seed(args.seed)
    best, best_state, best_epoch, stale = float("inf"), None, 0, 0
    history = []
    t0 = time.perf_counter()
    bar = tqdm(range(1, args.epochs + 1), desc=f"diffusion {name}", unit="epoch")
    for epoch in bar:
        model.train()
        perm = torch.randperm(len(train_x), generator=gen)
        total = 0.0
        for k in range(0, len(perm), args.batch_size):
            b = perm[k:k + args.batch_size]
            loss = loss_on(model, scheduler, geometry, train_x[b], train_c[b], gen, args.loss)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), args.grad_clip)
            optimizer.step()
            total += float(loss.detach()) * len(b)
        train_loss = total / len(train_x)
        if epoch % args.val_every == 0 or epoch == args.epochs:
            model.eval()
            with torch.no_grad():
                val_loss = float(loss_on(model, scheduler, geometry, val_x, val_c, torch.Generator().manual_seed(1),
                                         args.loss))
            history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss})
            if val_loss < best:
                best, best_epoch, stale = val_loss, epoch, 0
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            else:
                stale += 1
            bar.set_postfix(train=f"{train_loss:.4f}", val=f"{val_loss:.4f}", best=f"{best:.4f}@{best_epoch}")
            if stale >= args.patience or (time.perf_counter() - t0) / 60 > args.max_minutes:
                break
    train_seconds = time.perf_counter() - t0
    assert best_state is not None
    model.load_state_dict(best_state)
    with log_path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["epoch", "train_loss", "val_loss"])
        writer.writeheader()
        writer.writerows(history)
    sampling = SchedulerConfig(args.num_train_timesteps, args.inference_steps, args.noise_scale)
    planner = DiffusionPlanner(model, geometry, sampling, domain=name)
    validity = sample_validity(planner, arrays, arrays["split"] == "val")
    manifest = {
        "kind": "diffusion", "domain": name, "format": "safetensors", "model": config.to_dict(),
        "inference_steps": args.inference_steps, "noise_scale": args.noise_scale,
        "geometry": {"obstacle_clearance": geometry.obstacle_clearance, "projection_radius": geometry.projection_radius,
                     "land_clearance": geometry.land_clearance},
        "train_args": dataclasses.asdict(args),
        "command": "python -m models.train_diffusion " + " ".join(sys.argv[1:] if argv is None else argv),
        # the content's hash: a rebuild of the same seeds reproduces it (the file's bytes hold the build time)
        "data": {"file": data_path.name, "content_sha256": content_sha256(arrays, meta), "seed_ranges": meta["seeds"],
                 "train": int((arrays["split"] == "train").sum()), "val": int((arrays["split"] == "val").sum()),
                 "first_seed": meta["first_seed"], "planner": meta["planner"],
                 "terrain_sha256": meta["terrain_sha256"]},
        "training_seconds": round(train_seconds, 1), "torch": torch.__version__,
        "metrics": {"best_val_loss": best, "best_epoch": best_epoch, "epochs_run": history[-1]["epoch"],
                    "final_train_loss": history[-1]["train_loss"],
                    "val_sample_validity_first_round": validity,
                    "parameters": sum(p.numel() for p in model.parameters())},
    }
    manifest = save_checkpoint(out / f"{name}_diffusion.safetensors", model, manifest)
    print(json.dumps(manifest["metrics"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
