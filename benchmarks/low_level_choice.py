"""Choose a low-level checkpoint on validation seeds: Diffusion-RL and Diffusion-RL-Map with each candidate.

    python benchmarks/low_level_choice.py --view global \\
        --candidate shipped=models/checkpoints/prisoner_escape_sac_global.safetensors \\
        --candidate cd0.6=out/ft/prisoner_escape_sac_global_cd0.6.safetensors

Each candidate is served from a scratch bundle (the shipped world and models, that one actor swapped in) and both
methods play the same validation episodes (seeds 2,000,001 onward: neither the paper's 1,000,001 nor the held-out
8,000,001). Writes ``table.md`` and ``summary.json`` (mean and standard error of each figure) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ("score", "detections", "success", "time")


def bundle_with(actor: Path, domain: str, view: str, folder: Path) -> Path:
    """A scratch bundle: the shipped world file, every shipped checkpoint of the domain linked, ``actor`` as the
    low level of ``view``."""
    folder.mkdir(parents=True)
    shutil.copyfile(ROOT / "worlds" / f"{domain}.toml", folder / "world.toml")
    for f in (ROOT / "models" / "checkpoints").glob(f"{domain}_*"):
        (folder / f.name).symlink_to(f)
    for suffix in (".safetensors", ".json"):
        target = folder / f"{domain}_sac_{view}{suffix}"
        target.unlink()
        target.symlink_to(actor.with_suffix(suffix).resolve())
    return folder


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="prisoner_escape")
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--candidate", action="append", required=True, help="NAME=PATH of a .safetensors actor")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--first-seed", type=int, default=2_000_001)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    out = a.out or ROOT / "benchmarks" / "results" / f"low_level_choice_{a.view}"
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for spec in a.candidate:
            name, _, path = spec.partition("=")
            bundle = bundle_with(Path(path), a.domain, a.view, Path(tmp) / name)
            run = Path(tmp) / f"run_{name}"
            subprocess.run([sys.executable, "-m", "sim.bench", "--domain", str(bundle), "--plugin",
                            "models.learned_methods", "--methods", "diffusion_rl,diffusion_rl_map", "--view", a.view,
                            "--episodes", str(a.episodes), "--first-seed", str(a.first_seed), "--workers", "2",
                            "--out", str(run)], check=True, stdout=subprocess.DEVNULL)
            episodes = json.loads((run / "episodes.json").read_text())["episodes"]
            manifest = json.loads(Path(path).with_suffix(".json").read_text())
            summary[name] = {"checkpoint": path, "command": manifest.get("command"),
                             "env_steps": manifest["metrics"]["env_steps"]}
            for method, eps in episodes.items():
                summary[name][method] = {f: [float(np.mean([e[f] for e in eps])),
                                             float(np.std([e[f] for e in eps]) / np.sqrt(len(eps)))]
                                         for f in FIGURES}
    rows = [f"Validation: {a.domain}, {a.view} view, {a.episodes} episodes from seed {a.first_seed:,} "
            "(mean ± standard error)", "",
            "| candidate | Diffusion-RL success | Diffusion-RL score | Diffusion-RL-Map score | Diffusion-RL-Map "
            "detections | Diffusion-RL-Map success |", "|---|---|---|---|---|---|"]
    for name, s in summary.items():
        d, m = s["diffusion_rl"], s["diffusion_rl_map"]
        rows.append(f"| {name} | {d['success'][0]:.2f} | {d['score'][0]:.1f} ± {d['score'][1]:.1f} | "
                    f"{m['score'][0]:.1f} ± {m['score'][1]:.1f} | {m['detections'][0]:.1f} | {m['success'][0]:.2f} |")
    (out / "table.md").write_text("\n".join(rows) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
