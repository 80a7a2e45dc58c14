"""Rebuild the shipped artifacts by the commands their manifests record, and say which come out the same.

    python -m models.rebuild                 # list every shipped artifact and its command
    python -m models.rebuild --check         # rerun the cheap ones (costmaps, hazards, calibrations) and compare
    python -m models.rebuild --check --only prisoner_escape_costmap --out benchmarks/results/rebuild
    python -m models.rebuild --in-place      # rerun the cheap ones over the shipped files (make train-all)

A costmap or hazard is compared byte for byte (the same checkpoints, seeds and code give the same file: the writer is
canonical and the rollouts are seeded); a calibration and the planner's training support by their numbers (their
files also hold when and how long). The trained networks (diffusion, SAC, DDPG) are listed with their commands but
not rerun here: each is hours of training on two cores. ``--check`` writes into a temporary folder, never over
what ships. Where the CPU differs from the one the manifest names, the kernels numpy, torch and numba pick differ
in their last bits, so a costmap is also measured against its shipped grid (largest difference, correlation) and
judged by ``TOLERANCE``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.numpy import load_file

from sim.machine import cpu_signature

from .checkpoint import CHECKPOINT_DIR, sha256_file

ROOT = CHECKPOINT_DIR.parent.parent
CHEAP = ("costmap", "costmap_calibration", "hazard", "hazard_calibration", "training_support")
GRIDS = ("costmap", "hazard")  # checkpoints compared byte for byte (else by their grid's correlation)
# Another CPU: a rebuilt costmap must correlate with the shipped grid at least this well, pixel by pixel.
TOLERANCE = {"costmap_correlation": 0.99}
# What a calibration or support file records about its run rather than its result.
RUN_KEYS = frozenset({"seconds", "command", "provenance", "created"})


@dataclass
class Rebuilt:
    name: str
    kind: str
    command: str
    shipped_sha256: str | None
    rebuilt_sha256: str | None = None
    verdict: str = "not rerun"
    detail: str = ""
    seconds: float | None = None


def shipped_manifests(folders: list[Path]) -> list[tuple[Path, dict[str, Any]]]:
    """(path, manifest) of every artifact manifest in the folders: checkpoints and calibrations."""
    found = []
    for folder in folders:
        for path in sorted(folder.glob("*.json")):
            try:
                manifest = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if isinstance(manifest, dict) and manifest.get("command") and manifest.get("kind"):
                found.append((path, manifest))
    return found


def rerun(command: str, out: Path) -> None:
    """Run a recorded ``python -m ...`` command from the repository root, writing into ``out``."""
    argv = shlex.split(command)
    if argv[:2] != ["python", "-m"] or not argv[2].startswith("models."):
        raise ValueError(f"not a models command: {command!r}")
    subprocess.run([sys.executable, *argv[1:], "--out", str(out)], cwd=ROOT, check=True, capture_output=True,
                   text=True)


def compare_costmap(shipped: Path, rebuilt: Path, same_cpu: bool) -> tuple[str, str]:
    if sha256_file(shipped) == sha256_file(rebuilt):
        return "identical", "byte for byte"
    a, b = load_file(str(shipped))["grid"], load_file(str(rebuilt))["grid"]
    if np.array_equal(a, b):  # a file written before the canonical writer: its header's keys in another order
        return "identical", "the same grid; the shipped file's header is in a pre-canonical order"
    corr = float(np.corrcoef(a.ravel(), b.ravel())[0, 1])
    detail = f"max |diff| {np.abs(a - b).max():.3g}, correlation {corr:.4f}"
    if not same_cpu and corr >= TOLERANCE["costmap_correlation"]:
        return "within tolerance", detail + " (another CPU)"
    return "differs", detail


def compare_calibration(shipped: dict[str, Any], rebuilt: dict[str, Any]) -> tuple[str, str]:
    a = {k: v for k, v in shipped.items() if k not in RUN_KEYS}
    b = {k: v for k, v in rebuilt.items() if k not in RUN_KEYS}
    if a == b:
        return "identical", "every number"
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    return "differs", "differs in " + ", ".join(keys)


def why_not_rerun(manifest: dict[str, Any]) -> str | None:
    """Why this artifact's command is not rerun here, or None when it is."""
    if manifest["kind"] not in CHEAP:
        return "hours of training on two cores"
    source = str(manifest.get("path_source", ""))
    if manifest["kind"] == "training_support" and source.startswith("dataset file"):
        return (f"made from its bundle's {source.removeprefix('dataset file ')}, which is not shipped: "
                "models.fit's dataset stage rebuilds it (minutes to hours)")
    return None


def rebuild_in_place(path: Path, manifest: dict[str, Any]) -> Rebuilt:
    """Rerun a cheap artifact's command into its own folder, replacing it."""
    row = Rebuilt(path.stem, manifest["kind"], manifest["command"], manifest.get("sha256"))
    skipped = why_not_rerun(manifest)
    if skipped is not None:
        row.detail = skipped
        return row
    t0 = time.perf_counter()
    rerun(manifest["command"], path.parent)
    row.seconds = round(time.perf_counter() - t0, 1)
    fresh = json.loads(path.read_text())
    row.rebuilt_sha256 = fresh.get("sha256")
    row.verdict = "rebuilt"
    row.detail = "unchanged" if (row.rebuilt_sha256 == row.shipped_sha256 if row.shipped_sha256 else
                                 compare_calibration(manifest, fresh)[0] == "identical") else "changed"
    return row


def check(path: Path, manifest: dict[str, Any]) -> Rebuilt:
    kind = manifest["kind"]
    weights = path.with_name(manifest["weights"]) if "weights" in manifest else None
    row = Rebuilt(path.stem, kind, manifest["command"], manifest.get("sha256"))
    skipped = why_not_rerun(manifest)
    if skipped is not None:
        row.detail = skipped
        return row
    recorded = (manifest.get("provenance") or {}).get("cpu")
    same_cpu = recorded == cpu_signature()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            rerun(manifest["command"], Path(tmp))
        except (subprocess.CalledProcessError, ValueError) as exc:
            row.verdict, row.detail = "failed", str(getattr(exc, "stderr", "") or exc).strip().splitlines()[-1]
            return row
        row.seconds = round(time.perf_counter() - t0, 1)
        if kind in GRIDS and weights is not None:
            fresh = Path(tmp) / weights.name
            row.rebuilt_sha256 = sha256_file(fresh)
            row.verdict, row.detail = compare_costmap(weights, fresh, same_cpu)
        else:
            fresh_manifest = json.loads((Path(tmp) / path.name).read_text())
            row.verdict, row.detail = compare_calibration(manifest, fresh_manifest)
    return row


def table(rows: list[Rebuilt]) -> str:
    lines = ["| artifact | kind | verdict | detail | seconds |", "|---|---|---|---|---:|"]
    for r in rows:
        lines.append(f"| {r.name} | {r.kind} | {r.verdict} | {r.detail} | {r.seconds if r.seconds else ''} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m models.rebuild", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--check", action="store_true", help="rerun the cheap artifacts' commands and compare")
    p.add_argument("--in-place", action="store_true", help="rerun the cheap artifacts' commands over the shipped "
                   "files (costmaps before their calibrations)")
    p.add_argument("--only", default="", help="comma-separated artifact names (manifest file stems)")
    p.add_argument("--out", type=Path, default=None, help="write rebuild.json and table.md here")
    a = p.parse_args(argv)
    folders = [CHECKPOINT_DIR, *sorted(d for d in (ROOT / "bundles").glob("*") if d.is_dir())]
    wanted = {n for n in a.only.split(",") if n}
    rows = []
    for path, manifest in shipped_manifests(folders):
        if wanted and path.stem not in wanted:
            continue
        if a.in_place:
            row = rebuild_in_place(path, manifest)
        elif a.check:
            row = check(path, manifest)
        else:
            row = Rebuilt(path.stem, manifest["kind"], manifest["command"], manifest.get("sha256"))
        rows.append(row)
        print(f"{row.name}: {row.verdict} {row.detail}", flush=True)
    text = table(rows)
    print(text)
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "rebuild.json").write_text(json.dumps({"cpu": cpu_signature(), "tolerance": TOLERANCE,
                                                        "rows": [asdict(r) for r in rows]}, indent=1) + "\n")
        (a.out / "table.md").write_text(f"CPU: {cpu_signature()['model']}\n\n{text}\n")
    return 1 if any(r.verdict in ("differs", "failed") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
