"""RRT* path dataset for the diffusion planner (method.md §1).

    python -m models.dataset --domain prisoner_escape --train 10000 --val 1000 [--out data] [--workers 2]

One path per seed (train: seeds 0 … train-1, validation: the next val seeds): the episode's start and hideouts come
from the simulator's own reset for that seed, the target is one of its hideouts drawn uniformly, OMPL RRT* (path
length cost, the dataset column of baselines.md §2) plans the path, and it is down-sampled to the waypoint count
(every 4th node, cubic spline by chord length, equal arc-length spacing, integer cells, exact endpoints).

Work is done in shards of ``--shard`` seeds under ``OUT/<domain>_shards/``; a finished shard is never redone, so an
interrupted run resumes where it stopped. The result is one compressed ``OUT/<domain>_paths.npz``, and beside it
``OUT/<domain>_paths.json``: the command, the build time, the file's sha256 and the provenance. The file holds only
what was planned (no clock, no command line, fixed zip entry times), so the same seeds rebuild it byte for byte,
whatever the worker count or the shard size.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from tqdm import tqdm

from sim.domains import DomainConfig, domain_arg, get_domain
from sim.engine import BatchedEngine
from sim.policies.rrt_star import RRTStarSettings, plan_rrt_star
from sim.world import get_world

from .checkpoint import sha256_file
from .provenance import provenance
from .task_engines import TaskEngine, portable_world, task_engine, world_here

DATASET_VERSION = "1"


def planner_settings(cfg: DomainConfig) -> RRTStarSettings:
    """The dataset's RRT* (baselines.md §2, 'diffusion dataset'; Narco: narco_interdiction.md §3.7)."""
    if cfg.circles:
        c = cfg.circles[0]
        return RRTStarSettings(range=50.0, goal_bias=0.1, goal_tolerance=50.0, terrain_weight=0.0,
                               obstacle_center=c.center, obstacle_radius=150.0,
                               bounds=(0.0, cfg.width - 1.0, 0.0, cfg.height - 1.0))
    # Narco's step of 100 cells; [O] a smaller world gets a step of 1/25 of its long side (at least 10), so a tree
    # still threads a harbour entrance of a few hundred cells.
    step = min(100.0, max(10.0, max(cfg.width, cfg.height) / 25.0))
    return RRTStarSettings(range=step, goal_bias=0.1, goal_tolerance=step, terrain_weight=0.0,
                           obstacle_center=(0.0, 0.0), obstacle_radius=0.0,
                           bounds=(0.0, cfg.width - 1.0, 0.0, cfg.height - 1.0), land_clearance=20.0)


def downsample(path: np.ndarray, count: int = 10) -> np.ndarray:
    """RRT* nodes -> ``count`` integer waypoints (method.md §1)."""
    path = np.asarray(path, dtype=np.float64)
    start, goal = path[0].copy(), path[-1].copy()
    kept = path[::4].copy() if len(path) >= count else path.copy()
    kept[-1] = goal  # the last kept node becomes the exact goal
    chord = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(kept, axis=0).T))])
    keep = np.concatenate([[True], np.diff(chord) > 1e-9])  # a spline needs strictly increasing knots
    kept, chord = kept[keep], chord[keep]
    if len(kept) < 2:
        return np.repeat(np.trunc(start)[None], count, axis=0)
    if len(kept) == 2:
        dense_s = np.linspace(0.0, 1.0, 1000)
        dense = kept[0] + dense_s[:, None] * (kept[1] - kept[0])
    else:
        spline = CubicSpline(chord, kept, axis=0)
        dense = spline(np.linspace(0.0, chord[-1], 2000))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
    s = np.linspace(0.0, arc[-1], count)
    out = np.stack([np.interp(s, arc, dense[:, 0]), np.interp(s, arc, dense[:, 1])], axis=1)
    out = np.trunc(out)
    out[0] = np.trunc(start)
    out[-1] = np.trunc(goal)
    return out


def episode_conditions(cfg: DomainConfig, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start (n, 2), hideouts (n, 3, 2) (known first) from the simulator's reset, and a uniform target index."""
    engine = BatchedEngine(cfg, len(seeds))
    engine.reset(seeds=seeds)
    k = engine.state.hideouts.shape[1]
    targets = np.array([np.random.default_rng([int(s), 7]).integers(k) for s in seeds], dtype=np.int64)
    return engine.state.evader_pos.copy(), engine.state.hideouts.copy(), targets


RETRY_ITERATIONS = 5


def plan_shard(domain: str, seeds: list[int], world_files: dict[str, bytes] | None = None) -> dict[str, np.ndarray]:
    """Plan and down-sample one path per seed: the shard's arrays. A task (``models.task_engines``): it writes
    nothing, so a retried one costs only its time. ``world_files``: the world's own files, for a worker elsewhere."""
    domain = world_here(domain, world_files)
    cfg = get_domain(domain)
    world = get_world(cfg)
    settings = planner_settings(cfg)
    seed_arr = np.asarray(seeds, dtype=np.int64)
    starts, hideouts, targets = episode_conditions(cfg, seed_arr)
    waypoints = np.zeros((len(seeds), cfg.num_waypoints, 2), dtype=np.int32)
    nodes = np.zeros(len(seeds), dtype=np.int32)
    for i, seed in enumerate(seeds):
        goal = hideouts[i, targets[i]]
        raw = plan_rrt_star(starts[i], goal, settings, seed=int(seed) % (2**32 - 1),
                            land_distance=world.land_distance)
        if raw is None:  # a narrow lane found late: the same seed again with RETRY_ITERATIONS times the iterations
            longer = replace(settings, max_iterations=settings.max_iterations * RETRY_ITERATIONS)
            raw = plan_rrt_star(starts[i], goal, longer, seed=int(seed) % (2**32 - 1),
                                land_distance=world.land_distance)
        if raw is None:
            raise RuntimeError(f"RRT* found no path for seed {seed} within {settings.max_iterations} and then "
                               f"{settings.max_iterations * RETRY_ITERATIONS} iterations: a lane between obstacles "
                               "may be barely wider than the planners' clearance (docs/worlds.md)")
        waypoints[i] = downsample(raw, cfg.num_waypoints).astype(np.int32)
        nodes[i] = len(raw)
    return {"seeds": seed_arr, "start": starts.astype(np.int32), "hideouts": hideouts.astype(np.int32),
            "target": targets, "waypoints": waypoints, "rrt_nodes": nodes}


def make_shard(domain: str, seeds: list[int], path: str) -> int:
    """Plan one shard and write it to ``path`` (npz). Returns the number of paths."""
    write_npz(Path(path), plan_shard(domain, seeds), compress=False)
    return len(seeds)


def write_npz(path: Path, arrays: dict[str, np.ndarray], compress: bool) -> None:
    """What ``np.savez`` writes, with the entries in name order and a fixed time stamp (numpy stamps each entry
    with the clock), atomically: the same arrays give the same bytes."""
    tmp = path.with_name(path.name + ".tmp")
    kind = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(tmp, "w", compression=kind) as archive:
        for name in sorted(arrays):
            entry = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            entry.compress_type = kind
            with archive.open(entry, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arrays[name]), allow_pickle=False)
    os.replace(tmp, path)


def build(domain: str, train: int, val: int, out: Path, workers: int = 1, shard: int = 250,
          first_seed: int = 0, argv: Sequence[str] = (), deadline_s: float | None = None,
          engine: TaskEngine | None = None) -> Path:
    """Plan ``train + val`` paths into ``OUT/<domain>_paths.npz``, the shards on ``engine`` (default: the one
    ``DRP_FIT_ENGINE`` names, local processes unless it says ray). ``deadline_s``: no shard but the first is started
    after this many seconds; the dataset is then the shards finished from the first seed on, split in the same
    proportion (a smaller dataset of the same seeds, as if it had been asked for)."""
    cfg = get_domain(domain)  # a name, a world file or a bundle folder; the files carry its name
    name = cfg.name
    shard_dir = out / f"{name}_shards"
    shard_dir.mkdir(parents=True, exist_ok=True)
    total = train + val
    jobs = []
    for k in range(0, total, shard):
        seeds = list(range(first_seed + k, first_seed + min(k + shard, total)))
        file = shard_dir / f"{seeds[0]:07d}_{seeds[-1]:07d}.npz"
        if not file.exists():
            jobs.append((seeds, file))
    bar = tqdm(total=total, initial=total - sum(len(s) for s, _ in jobs), desc=f"RRT* {name}", unit="path")
    t0 = time.perf_counter()
    late = (lambda: time.perf_counter() - t0 > deadline_s) if deadline_s is not None else (lambda: False)
    tasks = engine or task_engine(workers)
    shipped = portable_world(domain) if tasks.name != "local" else None

    def written(k: int, arrays: dict[str, np.ndarray]) -> None:
        write_npz(jobs[k][1], arrays, compress=False)  # here, once, atomically: a retried task wrote nothing
        bar.update(len(jobs[k][0]))

    tasks.run(plan_shard, [(domain, seeds, shipped) for seeds, _ in jobs], written, late)
    bar.close()
    ranges = [(first_seed + k, first_seed + min(k + shard, total) - 1) for k in range(0, total, shard)]
    files = [shard_dir / f"{a:07d}_{b:07d}.npz" for a, b in ranges]
    finished = next((i for i, f in enumerate(files) if not f.exists()), len(files))
    if finished < len(files):  # stopped at the deadline: the finished shards from the first seed on
        if finished == 0:
            raise RuntimeError(f"no RRT* shard finished within the deadline of {deadline_s:.0f} s")
        kept = sum(b - a + 1 for a, b in ranges[:finished])
        val = max(1, round(kept * val / total)) if val else 0
        train, total = kept - val, kept
        files = files[:finished]
    parts = [np.load(f) for f in files]
    data = {key: np.concatenate([p[key] for p in parts]) for key in parts[0].files}
    split = np.array(["train"] * train + ["val"] * val)
    world = get_world(cfg)
    meta = {
        "dataset_version": DATASET_VERSION, "domain": name, "domain_version": cfg.version,
        "terrain_sha256": world.checksum(), "train": train, "val": val, "first_seed": first_seed,
        "seeds": "train: first_seed .. first_seed+train-1, val: the next val seeds",
        "planner": {"library": "ompl", "algorithm": "RRTstar", **asdict(planner_settings(cfg))},
        "downsampling": "every 4th node, cubic spline by chord length, equal arc length, trunc, exact endpoints",
    }
    target = out / f"{name}_paths.npz"
    arrays = {"split": split, **data}
    write_npz(target, {"meta": np.array(json.dumps(meta, sort_keys=True)), **arrays}, compress=True)
    target.with_suffix(".json").write_text(json.dumps({
        "kind": "dataset", "domain": name, "file": target.name, "sha256": sha256_file(target),
        "content_sha256": content_sha256(arrays, meta), "train": train, "val": val,
        "command": "python -m models.dataset " + " ".join(argv),
        "build_seconds": round(time.perf_counter() - t0, 1), "provenance": provenance(cfg)}, indent=2) + "\n")
    return target


def load_dataset(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """Arrays and metadata of a dataset file."""
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k != "meta"}
        meta = json.loads(str(f["meta"]))
    return arrays, meta


# How a file was made, not what it holds (files written before the manifest beside them held these in ``meta``): a
# rebuild of the same seeds with another worker count or on a faster machine must hash the same.
RUN_KEYS = frozenset({"build_seconds", "command"})


def content_sha256(arrays: dict[str, np.ndarray], meta: dict) -> str:
    """sha256 of what a dataset holds: every array (name, dtype, shape, bytes) and the settings in ``meta``, without
    the run's timing and command line. It does not depend on how the file was compressed (zlib's output may change
    between versions), and it works on files written before it existed."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(json.dumps([name, a.dtype.str, list(a.shape)]).encode())
        digest.update(a.tobytes())
    settings = {k: v for k, v in meta.items() if k not in RUN_KEYS}
    digest.update(json.dumps(settings, sort_keys=True).encode())
    return digest.hexdigest()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.dataset", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default="prisoner_escape", type=domain_arg,
                        help="a shipped world (worlds/), a world file or a fitted bundle folder")
    parser.add_argument("--train", type=int, default=10_000)
    parser.add_argument("--val", type=int, default=1_000)
    parser.add_argument("--out", type=Path, default=Path("data"))
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--shard", type=int, default=250)
    parser.add_argument("--first-seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.train < 1 or args.val < 0 or args.shard < 1:
        parser.error("--train and --shard must be >= 1, --val >= 0")
    path = build(args.domain, args.train, args.val, args.out, args.workers, args.shard, args.first_seed,
                 sys.argv[1:] if argv is None else argv)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
