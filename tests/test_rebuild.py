"""Artifacts rebuild from what their manifests record: the checkpoint writer is canonical, a shipped costmap's
command gives its file again, every artifact names the checkpoints it was made from, and a dataset comes out the
same bytes whatever the worker count or shard size."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from models.checkpoint import CHECKPOINT_DIR, safetensors_bytes, sha256_file
from models.provenance import domain_fingerprint
from sim.machine import cpu_signature

ROOT = Path(__file__).resolve().parent.parent
COSTMAPS = ("prisoner_escape", "prisoner_escape_new_cameras", "narco_interdiction", "narco_interdiction_new_sensors")
HAZARDS = ("prisoner_escape", "prisoner_escape_new_cameras", "narco_interdiction")  # the shipped ones


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=900)


def test_the_same_tensors_give_the_same_bytes_in_any_order(tmp_path: Path) -> None:
    g = torch.Generator().manual_seed(0)
    tensors = {"b.weight": torch.randn(3, 4, generator=g), "a": torch.tensor(2.5, dtype=torch.float64),
               "steps": torch.arange(5), "empty": torch.zeros(0, 3), "half": torch.randn(2, generator=g).bfloat16(),
               "mask": torch.tensor([True, False])}
    metadata = {"kind": "costmap", "domain": "prisoner_escape"}
    first = safetensors_bytes(tensors, metadata)
    second = safetensors_bytes(dict(reversed(tensors.items())), dict(reversed(metadata.items())))
    assert first == second
    (tmp_path / "x.safetensors").write_bytes(first)
    back = load_file(str(tmp_path / "x.safetensors"))
    assert set(back) == set(tensors)
    for name, t in tensors.items():
        assert back[name].dtype == t.dtype and torch.equal(back[name], t), name
    header_size = int.from_bytes(first[:8], "little")
    assert header_size % 8 == 0 and json.loads(first[8:8 + header_size])["__metadata__"] == metadata


@pytest.mark.parametrize(("domain", "kind"), [(d, "costmap") for d in COSTMAPS] + [(d, "hazard") for d in HAZARDS])
def test_a_shipped_costmap_names_the_checkpoints_and_world_it_was_built_from(domain: str, kind: str) -> None:
    manifest = json.loads((CHECKPOINT_DIR / f"{domain}_{kind}.json").read_text())
    made_from = manifest["provenance"]
    owner = "narco_interdiction" if domain.startswith("narco") else "prisoner_escape"
    expected = {f"{owner}_diffusion.safetensors", f"{owner}_sac_{manifest['view']}.safetensors"}
    assert set(made_from["checkpoints_read"]) == expected
    for name, digest in made_from["checkpoints_read"].items():
        assert sha256_file(CHECKPOINT_DIR / name) == digest, f"{name} changed since {domain}'s costmap was built"
    assert made_from["world"] == domain_fingerprint(domain)
    assert made_from["commit"] and made_from["libraries"]["torch"] and made_from["cpu"]["model"]


def test_the_shipped_prisoner_costmap_rebuilds_from_its_recorded_command() -> None:
    """``python -m models.rebuild --check`` reruns the manifest's command into a temporary folder: the same bytes
    on the CPU the manifest names; on another CPU, the stated tolerance (kernels differ in their last bits)."""
    out = run("-m", "models.rebuild", "--check", "--only", "prisoner_escape_costmap")
    assert out.returncode == 0, out.stdout + out.stderr
    recorded = json.loads((CHECKPOINT_DIR / "prisoner_escape_costmap.json").read_text())["provenance"]["cpu"]
    verdict = next(line for line in out.stdout.splitlines() if line.startswith("prisoner_escape_costmap: "))
    if recorded == cpu_signature():
        assert verdict.startswith("prisoner_escape_costmap: identical byte for byte"), verdict
    else:  # another CPU may still give the same bytes; if not, the grid must be within the stated tolerance
        assert verdict.split(": ", 1)[1].startswith(("identical", "within tolerance")), verdict


def test_a_dataset_rebuilds_byte_for_byte_whatever_the_workers_and_shards(tmp_path: Path) -> None:
    runs = [("1", "3"), ("2", "2")]
    for k, (workers, shard) in enumerate(runs):
        out = run("-m", "models.dataset", "--train", "3", "--val", "1", "--workers", workers, "--shard", shard,
                  "--out", str(tmp_path / str(k)))
        assert out.returncode == 0, out.stderr
    files = [tmp_path / str(k) / "prisoner_escape_paths.npz" for k in range(len(runs))]
    assert files[0].read_bytes() == files[1].read_bytes()
    manifest = json.loads(files[0].with_suffix(".json").read_text())
    assert manifest["sha256"] == sha256_file(files[0]) and manifest["command"].endswith(str(tmp_path / "0"))
    with np.load(files[0]) as data:  # the file holds what was planned, not how long it took or who asked
        meta = json.loads(str(data["meta"]))
        assert data["waypoints"].shape == (4, 10, 2)
    assert "command" not in meta and "build_seconds" not in meta


def test_a_dataset_stopped_at_its_deadline_is_the_finished_shards_from_the_first_seed(tmp_path: Path) -> None:
    """``build(..., deadline_s)``: no shard starts after the deadline; the dataset is the shards finished from the
    first seed on, split in the asked proportion, and equals a build that asked for that many paths."""
    from models.dataset import build, load_dataset

    stopped = build("prisoner_escape", 16, 4, tmp_path / "stopped", shard=4, deadline_s=0.0)  # the first shard only
    arrays, meta = load_dataset(stopped)
    assert (meta["train"], meta["val"]) == (3, 1) and list(arrays["seeds"]) == [0, 1, 2, 3]
    asked = build("prisoner_escape", 3, 1, tmp_path / "asked", shard=4)
    assert stopped.read_bytes() == asked.read_bytes()
