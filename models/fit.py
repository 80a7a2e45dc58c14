"""Fit the paper's whole hierarchy to a world file, into one bundle folder.

    python -m models.fit worlds/harbour.toml --out bundles/harbour --budget-minutes 45

Stages, in order (``--stages`` picks some; each reads what the earlier ones wrote):

1. ``check``: the world file and its built layers (``sim.world.checks``); a bad world stops here, before training.
2. ``dataset``: OMPL RRT* paths from the spawn region to the hideouts (parallel over ``--workers``, resumable by
   shard), sized from a timed probe to the stage's share of the budget.
3. ``diffusion``: the diffusion planner on those paths (early stopping, a time cap).
4. ``sac``: the SAC low level, global and local view side by side (one process per core), resumable.
5. ``costmap``: the learned costmap (Algorithm 3) from rollouts of the hierarchy, and the hazard the service ranks
   by (``models.hazard``) with its calibration (``models.hazard_calibration``), sized from the same episode count.
6. ``evaluate``: the scripted baselines against the learned methods on held seeds (8,000,001 onward).
7. ``report``: ``report.md`` with pictures: the world, sample paths, learning curves, the costmap, the table.

Each stage records in ``fit.json`` the sha256 of its inputs (the world, its settings, the files it reads) and is
skipped when they have not changed and its outputs exist; an interrupted stage resumes where it stopped. The bundle
holds a copy of the world file (``world.toml``) and its rasters, so ``--domain bundles/NAME`` and the service
(``DRP_BUNDLES_DIR``) find the world and its models together.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from sim.domains import BUNDLE_WORLD, DomainConfig, WorldFileError, load_world
from sim.domains.world_file import asset_names, read_world_data
from sim.world import get_world
from sim.world.checks import checked_world, world_problems

from .checkpoint import sha256_file

STAGES = ("check", "dataset", "diffusion", "sac", "costmap", "evaluate", "report")
# [O] Shares of the wall-clock budget on 2 cores: the low level is most of the work (the paper's too); RRT* paths
# and the planner are cheap at these sizes; the costmap's rollouts and the evaluation take a few minutes each.
SHARES = {"dataset": 0.12, "diffusion": 0.08, "sac": 0.62, "costmap": 0.06, "evaluate": 0.08}
# [O] c_d's floor: 0.05 (Prisoner's spec) let the low level leave its path and hide (benchmarks/RESULTS.md, "Why
# Diffusion-RL fails"); Narco's 0.2 keeps it on the path.
CD_END = 0.2
SAC_STEPS_PER_SECOND = 1300.0  # one training process on one busy core of the dev machine (benchmarks/RESULTS.md)
EVAL_SEEDS = 8_000_001  # the held-out seed set of the tables: nothing is ever chosen on it
EVAL_METHODS = ("a_star", "rrt_star", "vo", "diffusion_only", "diffusion_rl", "diffusion_rl_map")


@dataclass
class FitPlan:
    """What each stage will do, from the budget (or fixed by flags, e.g. for a test's tiny fit)."""

    paths: int = 0  # RRT* paths; 0 = from the budget
    diffusion_minutes: float = 0.0
    sac_steps: int = 0  # per view; 0 = from the budget
    costmap_episodes: int = 600
    eval_episodes: int = 100
    num_envs: int = 64


class Bundle:
    """The bundle folder and its record of finished stages (``fit.json``)."""

    def __init__(self, out: Path, config: DomainConfig) -> None:
        self.out = out
        self.config = config  # the world as loaded from the bundle (registered under its name)
        self.name = config.name
        self.record_path = out / "fit.json"
        self.record: dict[str, Any] = json.loads(self.record_path.read_text()) if self.record_path.exists() \
            else {"stages": {}}

    def up_to_date(self, stage: str, inputs: str) -> bool:
        done = self.record["stages"].get(stage)
        return bool(done and "finished" in done and done["inputs_sha256"] == inputs
                    and all((self.out / f).exists() for f in done.get("outputs", [])))

    def start(self, stage: str, inputs: str, scratch: list[str], fresh: bool) -> None:
        """Record that ``stage`` runs on ``inputs``. What an earlier run of it left (``scratch``: globs of its
        outputs and partial work) is kept for resuming only if that run had the same inputs; else, or when
        ``fresh``, it is deleted first, so no shard or checkpoint of an older world or planner is resumed."""
        before = self.record["stages"].get(stage)
        resumed = not fresh and before is not None and before["inputs_sha256"] == inputs
        if not resumed:
            for pattern in scratch:
                for path in self.out.glob(pattern):
                    shutil.rmtree(path) if path.is_dir() else path.unlink()
        self.record["stages"][stage] = {"inputs_sha256": inputs, "started": _now(),
                                        "runs": stage_runs(before) if resumed else []}
        self.save()

    def finish(self, stage: str, inputs: str, seconds: float, outputs: list[str], metrics: dict[str, Any]) -> None:
        """Record a finished run of ``stage``; its ``seconds`` add up every run on the same inputs (a resumed
        stage's earlier runs did part of its work)."""
        runs = [*self.record["stages"].get(stage, {}).get("runs", []),
                {"command": self.record.get("command", ""), "seconds": round(seconds, 1), "finished": _now()}]
        self.record["stages"][stage] = {"inputs_sha256": inputs, "seconds": round(sum(r["seconds"] for r in runs), 1),
                                        "runs": runs, "outputs": outputs, "metrics": metrics,
                                        "finished": runs[-1]["finished"]}
        self.save()

    def save(self) -> None:
        tmp = self.record_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.record, indent=2) + "\n")
        os.replace(tmp, self.record_path)

    def sha(self, *files: str) -> str:
        """sha256 over the named bundle files (the inputs a stage reads)."""
        digest = hashlib.sha256()
        for f in files:
            digest.update(f.encode())
            digest.update(sha256_file(self.out / f).encode())
        return digest.hexdigest()


def stage_runs(record: dict[str, Any] | None) -> list[dict[str, Any]]:
    """A stage's runs so far; a record written before runs were kept counts as one run of its seconds."""
    if not record:
        return []
    if "runs" in record:
        return list(record["runs"])
    return [{"command": "", "seconds": record["seconds"], "finished": record.get("finished", "")}] \
        if "seconds" in record else []


def earlier_commands(record: dict[str, Any]) -> list[dict[str, str]]:
    """The fit commands run on a bundle so far (a record from before they were kept holds only its last one)."""
    if "commands" in record:
        return list(record["commands"])
    return [{"command": record["command"], "started": "before every command was kept"}] \
        if record.get("command") else []


def stage_time(stages: dict[str, Any]) -> float:
    """The fit's stage time: every stage's seconds over all its runs, but for SAC the longer of the two views'
    training clocks (its manifests count every resume; the views train side by side) when that is longer."""
    total = 0.0
    for name, stage in stages.items():
        seconds = float(stage.get("seconds", 0.0))
        if name == "sac":
            clocks = [float(v.get("training_seconds") or 0.0) for v in (stage.get("metrics", {}).get(view, {})
                                                                       for view in ("global", "local"))]
            seconds = max([seconds, *clocks])
        total += seconds
    return total


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _hash(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def copy_world(world_file: Path, out: Path) -> str:
    """The world file (as ``world.toml``) and the rasters it names, into the bundle; the world's sha256."""
    data, _ = read_world_data(world_file)
    out.mkdir(parents=True, exist_ok=True)
    assets = asset_names(data)
    for rel in assets:
        src = (world_file.parent / rel).resolve()
        if src.is_file():  # a bad path is reported by the world check, naming its key
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, out / rel)
    # the merged table, so a world that extends a shipped one still reads the same from its bundle
    (out / BUNDLE_WORLD).write_text(_to_toml(data))
    return _hash(data, [sha256_file(out / a) for a in assets if (out / a).exists()])


def _to_toml(data: dict[str, Any], prefix: str = "") -> str:
    """A small TOML writer for world tables (values: numbers, strings, booleans, arrays, tables)."""
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict) and not (
        isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += f"\n[{key}]\n" + _to_toml(v, key + ".")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                out += f"\n[[{key}]]\n" + _to_toml(item, key + ".")
    return out


# ------------------------------------------------------------------------------------------------ stages
def stage_check(bundle: Bundle) -> dict[str, Any]:
    cfg = bundle.config
    problems = world_problems(cfg, get_world(cfg))
    if problems:
        raise WorldFileError(bundle.out / BUNDLE_WORLD, [(k, None, m) for k, m in problems])
    return {"width": cfg.width, "height": cfg.height, "pursuers": len(cfg.pursuers),
            "hideouts": len(cfg.hideouts_known) + len(cfg.hideouts_unknown), "cameras": len(get_world(cfg).cameras)}


def stage_dataset(bundle: Bundle, plan: FitPlan, budget_s: float, workers: int) -> dict[str, Any]:
    from .dataset import build, make_shard
    from .task_engines import task_engine

    engine = task_engine(workers)  # local processes, or a Ray cluster's CPUs (DRP_FIT_ENGINE=ray)
    workers = engine.workers
    paths, deadline = plan.paths, None
    if paths == 0:  # time a few paths, then fill the stage's share of the budget, which is also its deadline
        probe = bundle.out / "data" / "probe.npz"
        probe.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        make_shard(str(bundle.out), list(range(10_000_000, 10_000_010)), str(probe))
        probed = time.perf_counter() - t0
        paths = int(np.clip(SHARES["dataset"] * budget_s * workers / (probed / 10), 300, 10_000))
        deadline = max(SHARES["dataset"] * budget_s - probed, 1.0)  # the probe's time counts against the share
    val = max(min(50, paths // 5), paths // 10, 1)  # a tenth, at least 50 when there are 250 or more
    target = build(str(bundle.out), paths - val, val, bundle.out / "data", workers=workers, shard=100,
                   deadline_s=deadline, engine=engine)
    made = json.loads(target.with_suffix(".json").read_text())  # fewer paths than planned when the deadline came first
    return {"paths": made["train"] + made["val"], "planned": paths, "train": made["train"], "val": made["val"],
            "stopped_at_deadline": made["train"] + made["val"] < paths, "file": str(target.relative_to(bundle.out)),
            "engine": engine.name, "engine_workers": workers}


def stage_diffusion(bundle: Bundle, plan: FitPlan, budget_s: float, threads: int) -> dict[str, Any]:
    from . import train_diffusion, training_support

    name = bundle.name
    minutes = plan.diffusion_minutes or SHARES["diffusion"] * budget_s / 60
    train_diffusion.main(["--domain", str(bundle.out), "--data", str(bundle.out / "data" / f"{name}_paths.npz"),
                          "--out", str(bundle.out), "--max-minutes", f"{minutes:.2f}", "--threads", str(threads)])
    manifest = json.loads((bundle.out / f"{name}_diffusion.json").read_text())
    training_support.main(["--domain", str(bundle.out), "--dataset", str(bundle.out / "data" / f"{name}_paths.npz")])
    return manifest["metrics"]


def stage_sac(bundle: Bundle, plan: FitPlan, budget_s: float, workers: int) -> dict[str, Any]:
    """Both views at once, one process per core; the parent shows their summed progress."""
    name = bundle.name
    steps = plan.sac_steps or int(SHARES["sac"] * budget_s * SAC_STEPS_PER_SECOND * min(workers, 2) / 2)
    steps = max(steps, plan.num_envs * 4)
    logs = bundle.out / "logs"
    logs.mkdir(exist_ok=True)
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    procs = []
    for view in ("global", "local"):
        cmd = [sys.executable, "-m", "models.train_sac", "--domain", str(bundle.out), "--view", view,
               "--total-steps", str(steps), "--num-envs", str(plan.num_envs), "--threads", "1",
               "--out", str(bundle.out), "--resume", "--cd-end", str(CD_END),
               "--checkpoint-every", str(max(50 * plan.num_envs, steps // 20))]
        if not plan.sac_steps:  # sized from the budget: its share is a deadline, whatever the machine's speed
            cmd += ["--max-minutes", f"{SHARES['sac'] * budget_s / 60 / (1 if workers >= 2 else 2):.2f}"]
        with (logs / f"sac_{view}.log").open("a") as log:
            procs.append((view, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)))
        if workers < 2:
            procs[-1][1].wait()
    bar = tqdm(total=2 * steps, desc=f"SAC {name} (global + local)", unit="step")
    while True:
        done = sum(_last_steps(bundle.out / f"{name}_sac_{view}_log.csv") for view in ("global", "local"))
        bar.update(min(done, 2 * steps) - bar.n)
        if all(p.poll() is not None for _, p in procs):
            break
        time.sleep(2.0)
    bar.close()
    failed = [view for view, p in procs if p.returncode != 0]
    if failed:
        raise RuntimeError(f"SAC training failed for {failed}; see {logs}/sac_<view>.log")
    out: dict[str, Any] = {"env_steps_per_view": steps}
    for view in ("global", "local"):
        rows = list(csv.DictReader((bundle.out / f"{name}_sac_{view}_log.csv").open()))
        out[view] = {k: float(rows[-1][k]) for k in ("success", "detections", "return_mean")} if rows else {}
        # the training clock over every resume of the run (this stage's own seconds count only this invocation)
        manifest = json.loads((bundle.out / f"{name}_sac_{view}.json").read_text())
        out[view]["training_seconds"] = manifest.get("training_seconds")
        out[view]["env_steps"] = manifest["metrics"]["env_steps"]  # fewer than planned when its deadline came first
        out[view]["stopped_at_deadline"] = bool(manifest["metrics"].get("stopped_at_deadline", False))
    return out


def _last_steps(log: Path) -> int:
    lines = log.read_text().strip().splitlines() if log.exists() else []  # empty until the first row is flushed
    return int(lines[-1].split(",")[0]) if lines and lines[-1][:1].isdigit() else 0


def stage_costmap(bundle: Bundle, plan: FitPlan, threads: int) -> dict[str, Any]:
    from . import costmap, hazard, hazard_calibration

    n = plan.costmap_episodes
    common = ["--domain", str(bundle.out), "--out", str(bundle.out), "--threads", str(threads)]
    costmap.main([*common, "--episodes", str(n), "--batch", str(min(250, n))])
    # [O] The hazard's rounds are as long as the costmap's rollouts; its replayed paths and its calibration grow
    # with them up to the shipped worlds' sizes (105 x 50 and 210 x 200 at 1,500 episodes)
    hazard.main([*common, "--episodes", str(n), "--batch", str(min(250, n)), "--held-out", str(max(n // 5, 6)),
                 "--validation-paths", str(3 * min(max(n // 40, 2), 35)),
                 "--validation-rollouts", str(min(max(n // 30, 5), 50))])
    hazard_calibration.main([*common, "--paths", str(3 * min(max(n // 20, 2), 70)),
                             "--rollouts", str(min(max(n // 8, 5), 200))])
    metrics = json.loads((bundle.out / f"{bundle.name}_costmap.json").read_text())["metrics"]
    calibration = json.loads((bundle.out / f"{bundle.name}_hazard_calibration.json").read_text())["hazard"]["all"]
    return {**metrics, "hazard_r2": calibration["r2"], "hazard_slope": calibration["slope"]}


def stage_evaluate(bundle: Bundle, plan: FitPlan, workers: int) -> dict[str, Any]:
    from sim.bench import markdown, run_benchmark
    from sim.metrics import summarize

    from . import learned_methods  # noqa: F401  (registers the learned methods)

    seeds = list(range(EVAL_SEEDS, EVAL_SEEDS + plan.eval_episodes))
    out: dict[str, Any] = {}
    tables = []
    for view in ("global", "local"):
        results = run_benchmark(str(bundle.out), view, EVAL_METHODS, seeds, workers,
                                max(1, plan.eval_episodes // 2), ["models.learned_methods"])
        out[view] = {m: {k: mean for k, (mean, _std) in summarize(eps).items()} for m, eps in results.items()}
        tables.append(markdown(results, f"{bundle.name}, {view} view, {len(seeds)} episodes from seed "
                                        f"{EVAL_SEEDS:,} (held out)"))
    (bundle.out / "evaluation.md").write_text("\n\n".join(tables) + "\n")
    return out


def stage_report(bundle: Bundle) -> dict[str, Any]:
    from sim.render import draw_world, write_png

    from . import shipped_planner

    name, out, cfg = bundle.name, bundle.out, bundle.config
    world = get_world(cfg)
    pictures = out / "report"
    pictures.mkdir(exist_ok=True)
    write_png(pictures / "world.png", draw_world(world))
    planner = shipped_planner(name)
    rng = np.random.default_rng(0)
    start = np.array([rng.integers(cfg.spawn_box[0], cfg.spawn_box[1] + 1),
                      rng.integers(cfg.spawn_box[2], cfg.spawn_box[3] + 1)], dtype=np.float64)
    if len(world.spawn_cells):
        start = world.spawn_cells[rng.integers(len(world.spawn_cells))].astype(np.float64)
    hideouts = np.array(cfg.hideouts_known + cfg.hideouts_unknown, dtype=np.float64)
    samples = planner.sample(start, hideouts, 4 * len(hideouts), seed=0)
    write_png(pictures / "sample_paths.png", draw_world(world, paths=list(samples.paths[samples.valid])))
    for f in (f"{name}_sac_global_curve.png", f"{name}_sac_local_curve.png", f"{name}_costmap.png",
              f"{name}_hazard.png", f"{name}_hazard_calibration.png"):
        if (out / f).exists():
            shutil.copyfile(out / f, pictures / f)
    stages = bundle.record["stages"]
    lines = [f"# {name}: fitted bundle", "", cfg.description, "",
             f"Extent {cfg.width} x {cfg.height} cells of {cfg.cell_size_m:g} m; {len(cfg.pursuers)} pursuers "
             f"({', '.join(p.name for p in cfg.pursuers)}); {len(world.cameras)} cameras; "
             f"{len(cfg.hideouts_known)} known and {len(cfg.hideouts_unknown)} unknown hideout candidates.", "",
             "Commands run on this bundle (newest last):", "",
             *[f"- `{c['command']}` ({c['started']})" for c in earlier_commands(bundle.record)],
             "", f"Stage time: {stage_time(stages) / 60:.0f} minutes on {bundle.record.get('workers', '?')} "
             "workers (every run of each stage; SAC: its longer view's training clock).", "",
             "| stage | seconds (all runs) | runs | |", "|---|---|---|---|"]
    for stage in STAGES[:-1]:
        if stage in stages and "seconds" in stages[stage]:
            seconds = stage_time({"sac": stages[stage]}) if stage == "sac" else stages[stage]["seconds"]
            runs = len(stages[stage]["runs"]) if "runs" in stages[stage] else "?"  # "?": from before runs were kept
            lines.append(f"| {stage} | {seconds:.0f} | {runs} | "
                         f"{_brief(stage, stages[stage]['metrics'])} |")
    lines += ["", "![the world](report/world.png)", "", f"Sample paths ({int(samples.valid.sum())} valid of "
              f"{len(samples.valid)}, from one start to every candidate):", "",
              "![sample paths](report/sample_paths.png)", "",
              f"![low level, global view](report/{name}_sac_global_curve.png)", "",
              f"![low level, local view](report/{name}_sac_local_curve.png)", "",
              f"![learned costmap](report/{name}_costmap.png)", "",
              f"![hazard](report/{name}_hazard.png)", "",
              f"![the hazard's calibration](report/{name}_hazard_calibration.png)", ""]
    if (out / "evaluation.md").exists():
        lines += ["## Evaluation", "", (out / "evaluation.md").read_text()]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return {"pictures": sorted(p.name for p in pictures.iterdir())}


def _brief(stage: str, m: dict[str, Any]) -> str:
    if stage == "dataset":
        return f"{m.get('paths')} RRT* paths"
    if stage == "diffusion":
        return f"val loss {m.get('best_val_loss', float('nan')):.4f}, first-round validity " \
               f"{m.get('val_sample_validity_first_round', float('nan')):.2f}"
    if stage == "sac":
        reached = [m.get(v, {}).get("env_steps") for v in ("global", "local")]
        deadline = any(m.get(v, {}).get("stopped_at_deadline") for v in ("global", "local"))
        return (f"{m.get('env_steps_per_view')} env steps per view planned"
                + (f", {reached[0]} / {reached[1]} reached by the stage's deadline" if deadline else ""))
    if stage == "costmap":
        hazard = (f"; hazard R² {m['hazard_r2']:.2f}, slope {m['hazard_slope']:.2f} on replayed paths"
                  if "hazard_r2" in m else "")
        return f"{m.get('episodes')} rollouts, {m.get('events')} risk events{hazard}"
    if stage == "evaluate":
        g = m.get("global", {}).get("diffusion_rl_map", {})
        return f"Diffusion-RL-Map (global): score {g.get('score', float('nan')):.1f}, success " \
               f"{g.get('success', float('nan')):.2f}"
    return ""


# ------------------------------------------------------------------------------------------------ driver
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m models.fit", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("world", type=Path, help="the world file (TOML)")
    p.add_argument("--out", type=Path, required=True, help="the bundle folder, e.g. bundles/NAME")
    p.add_argument("--budget-minutes", type=float, default=45.0, help="wall-clock budget of the whole fit")
    p.add_argument("--stages", default=",".join(STAGES), help=f"comma-separated, of {','.join(STAGES)}")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes (cores) to use")
    p.add_argument("--force", action="store_true", help="rerun the chosen stages even when up to date")
    for f in dataclasses.fields(FitPlan):
        p.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default,
                       help="fixes what the budget would choose (0 = from the budget)")
    a = p.parse_args(argv)
    stages = [s.strip() for s in a.stages.split(",") if s.strip()]
    unknown = sorted(set(stages) - set(STAGES))
    if unknown:
        p.error(f"unknown stages {unknown}; known: {', '.join(STAGES)}")
    if a.budget_minutes <= 0 or a.workers < 1:
        p.error("--budget-minutes must be > 0 and --workers >= 1")
    plan = FitPlan(**{f.name: getattr(a, f.name) for f in dataclasses.fields(FitPlan)})
    budget_s = a.budget_minutes * 60
    try:
        checked_world(a.world)  # every problem named in the user's own file, before anything is written to --out
        world_sha = copy_world(a.world, a.out)
        config = load_world(a.out)  # registered under its name, with the bundle as the home of its checkpoints
    except WorldFileError as exc:
        print(exc, file=sys.stderr)
        return 2
    bundle = Bundle(a.out, config)
    command = "python -m models.fit " + " ".join(sys.argv[1:] if argv is None else argv)
    bundle.record.update({"world": str(a.world), "world_sha256": world_sha, "command": command,
                          "commands": [*earlier_commands(bundle.record), {"command": command, "started": _now()}],
                          "budget_minutes": a.budget_minutes, "workers": a.workers,
                          "seeds": {"dataset": "train 0.., then val (models.dataset)", "diffusion": 0,
                                    "sac": "0 (networks, exploration, environments)",
                                    "costmap": f"0..{plan.costmap_episodes - 1}",
                                    "evaluate": f"{EVAL_SEEDS}..{EVAL_SEEDS + plan.eval_episodes - 1} (held out)"}})
    bundle.save()
    name = bundle.name
    data = f"data/{name}_paths.npz"
    runs: dict[str, tuple[Callable[[], dict[str, Any]], list[str], list[str]]] = {
        # stage: (run, files it reads, files it writes)
        "check": (lambda: stage_check(bundle), [], []),
        "dataset": (lambda: stage_dataset(bundle, plan, budget_s, a.workers), [], [data]),
        "diffusion": (lambda: stage_diffusion(bundle, plan, budget_s, a.workers), [data],
                      [f"{name}_diffusion.safetensors", f"{name}_support.json"]),
        "sac": (lambda: stage_sac(bundle, plan, budget_s, a.workers), [f"{name}_diffusion.safetensors"],
                [f"{name}_sac_global.safetensors", f"{name}_sac_local.safetensors"]),
        "costmap": (lambda: stage_costmap(bundle, plan, a.workers),
                    [f"{name}_diffusion.safetensors", f"{name}_sac_global.safetensors"],
                    [f"{name}_costmap.safetensors", f"{name}_hazard.safetensors",
                     f"{name}_hazard_calibration.json"]),
        "evaluate": (lambda: stage_evaluate(bundle, plan, a.workers),
                     [f"{name}_diffusion.safetensors", f"{name}_sac_global.safetensors",
                      f"{name}_sac_local.safetensors", f"{name}_costmap.safetensors"], ["evaluation.md"]),
        "report": (lambda: stage_report(bundle), [], ["report.md"]),
    }
    # what a stage's earlier run may have left besides its outputs: RRT* shards, SAC checkpoints, logs and curves
    scratch = {"dataset": ["data"], "sac": [f"{name}_sac_*", "logs/sac_*"]}
    t_fit = time.perf_counter()
    for stage in STAGES:
        if stage not in stages:
            continue
        run, reads, writes = runs[stage]
        missing = [f for f in reads if not (a.out / f).exists()]
        if missing:
            print(f"stage {stage}: needs {missing}; run the earlier stages first", file=sys.stderr)
            return 2
        settings = {"dataset": plan.paths, "diffusion": plan.diffusion_minutes, "sac": [plan.sac_steps, plan.num_envs],
                    "costmap": plan.costmap_episodes, "evaluate": plan.eval_episodes}.get(stage)
        inputs = _hash(stage, world_sha, settings, a.budget_minutes, bundle.sha(*reads) if reads else "")
        if stage not in ("check", "report") and not a.force and bundle.up_to_date(stage, inputs):
            print(f"stage {stage}: up to date (inputs unchanged), skipped")
            continue
        print(f"stage {stage} ...", flush=True)
        bundle.start(stage, inputs, scratch.get(stage, []) + writes, fresh=a.force)
        t0 = time.perf_counter()
        try:
            metrics = run()
        except WorldFileError as exc:
            print(exc, file=sys.stderr)
            return 2
        bundle.finish(stage, inputs, time.perf_counter() - t0, writes, metrics)
        print(f"stage {stage}: done in {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"bundle {a.out} ready in {time.perf_counter() - t_fit:.0f} s: {a.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
