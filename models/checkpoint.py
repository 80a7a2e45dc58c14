"""Checkpoints: safetensors weights plus a JSON manifest beside them (never pickle).

The manifest holds the model config, the command line, the data and its seeds, training time, metrics and the
sha256 of the weights file. Loading checks the hash, the kind and the domain, and that the weights fit the config
exactly; any mismatch raises ``CheckpointError`` naming what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import sys
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from sim.domains import DomainConfig, get_domain

from . import provenance

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"  # the shipped worlds' models


def checkpoint_dir(domain: str | DomainConfig) -> Path:
    """Where a domain's checkpoints live: its bundle's folder when it was loaded from one, else the shipped
    ``models/checkpoints``. A variant's planner and low level are found under the domain it reuses
    (``models_from``), so callers pass that domain for those."""
    return Path(get_domain(domain).bundle_dir or CHECKPOINT_DIR)


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupted or does not match what was asked for."""


def sha256_file(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def manifest_path(weights: str | Path) -> Path:
    return Path(weights).with_suffix(".json")


def save_checkpoint(weights: str | Path, model: torch.nn.Module, manifest: dict[str, Any]) -> dict[str, Any]:
    """Write ``weights`` (.safetensors) and its manifest; returns the manifest with the sha256 filled in."""
    weights = Path(weights)
    weights.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    header = {"kind": str(manifest.get("kind")), "domain": str(manifest.get("domain"))}
    tmp = weights.with_suffix(".tmp")
    tmp.write_bytes(safetensors_bytes(tensors, header))
    os.replace(tmp, weights)
    manifest = {**manifest, "weights": weights.name, "sha256": sha256_file(weights),
                "parameters": int(sum(t.numel() for t in tensors.values()))}
    manifest.setdefault("provenance", provenance.provenance(str(manifest.get("domain"))))
    manifest_path(weights).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


# safetensors' own writer keeps the metadata in a hash map, so the same tensors come out with their header keys in
# a different order from run to run. Ours writes one canonical layout: keys sorted, tensors by name, the header
# padded with spaces to 8 bytes (as the format asks), little-endian data. The same tensors give the same bytes.
_DTYPES = {torch.float64: "F64", torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16",
           torch.int64: "I64", torch.int32: "I32", torch.int16: "I16", torch.int8: "I8", torch.uint8: "U8",
           torch.bool: "BOOL"}


def safetensors_bytes(tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> bytes:
    """The canonical safetensors encoding of ``tensors`` with string ``metadata``."""
    if sys.byteorder != "little":
        raise CheckpointError("checkpoints are written little-endian; this machine is big-endian")
    header: dict[str, Any] = {"__metadata__": dict(sorted(metadata.items()))}
    blobs: list[bytes] = []
    offset = 0
    for name in sorted(tensors):
        t = tensors[name].detach().contiguous().cpu()
        if t.dtype not in _DTYPES:
            raise CheckpointError(f"tensor {name!r} has dtype {t.dtype}, which checkpoints do not store")
        blob = t.reshape(-1).view(torch.uint8).numpy().tobytes()
        header[name] = {"dtype": _DTYPES[t.dtype], "shape": list(t.shape), "data_offsets": [offset, offset + len(blob)]}
        blobs.append(blob)
        offset += len(blob)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(blobs)


def read_manifest(weights: str | Path) -> dict[str, Any]:
    path = manifest_path(weights)
    if not path.exists():
        raise CheckpointError(f"no manifest beside {weights} (expected {path.name})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"manifest {path} is not valid JSON: {exc}") from None


def load_weights(weights: str | Path, kind: str, domain: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Verified tensors and manifest of a checkpoint of the given kind and domain."""
    weights = Path(weights)
    if not weights.exists():
        raise CheckpointError(f"checkpoint {weights} does not exist")
    manifest = read_manifest(weights)
    digest = sha256_file(weights)
    provenance.note_read(weights, digest)
    if digest != manifest.get("sha256"):
        raise CheckpointError(f"checkpoint {weights.name} is corrupted: sha256 {digest[:12]}… does not match the "
                              f"manifest's {str(manifest.get('sha256'))[:12]}…")
    if manifest.get("kind") != kind:
        raise CheckpointError(f"checkpoint {weights.name} is a {manifest.get('kind')!r} model, not {kind!r}")
    if manifest.get("domain") != domain:
        raise CheckpointError(f"checkpoint {weights.name} was trained for {manifest.get('domain')!r}, not {domain!r}")
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"checkpoint {weights.name} cannot be read as safetensors: {exc}") from None
    return tensors, manifest


def load_into(model: torch.nn.Module, tensors: dict[str, torch.Tensor], name: str) -> None:
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise CheckpointError(f"checkpoint {name} does not fit its model config: {first}") from None
