"""Where the diffusion planner's training distribution ends: the starts, hideouts, distances and detours of its
RRT* dataset, recorded beside the checkpoint so that a request outside them goes to the classical planner.

    python -m models.training_support --domain prisoner_escape [--sample 1000]

The starts and hideouts are those of every training seed (the simulator's own resets, as ``models.dataset`` drew
them). The path figures come from the dataset file when it is on disk; otherwise from a sample of the training
seeds planned again, which gives the dataset's own paths (RRT* is seeded by the episode seed). A variant of a domain
shares its planner, and so its support. Writes ``<domain>_support.json`` in the checkpoint folder.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.domains import DomainConfig, domain_arg, get_domain

from .checkpoint import checkpoint_dir
from .dataset import episode_conditions, load_dataset, make_shard
from .provenance import provenance

# [O] A request may lie 2 % of the map's long side (49 cells in Prisoner, 158 in Narco) beyond what training saw: the
# planner interpolates that far without trouble, and a start in the spawn box's margin is still a spawn.
MARGIN = 0.02


def support_path(domain: str) -> Path:
    cfg = get_domain(domain)
    return checkpoint_dir(cfg.model_domain) / f"{cfg.model_domain}_support.json"


@dataclass(frozen=True)
class TrainingSupport:
    """The training distribution of one domain's planner, and the test of a request against it."""

    hull: np.ndarray  # (k, 2) convex hull of the training starts, cells
    hideouts: np.ndarray  # (h, 2) every hideout a training condition held
    distance: tuple[float, float]  # straight start-target distance, min and max over the training paths
    detour: dict[str, float]  # path length over straight distance: p50, p95, p99, max
    margin: float  # cells

    @classmethod
    def from_json(cls, data: dict) -> TrainingSupport:
        return cls(np.asarray(data["starts"]["hull"], dtype=np.float64).reshape(-1, 2),
                   np.asarray(data["hideouts"]["points"], dtype=np.float64).reshape(-1, 2),
                   (float(data["distance"]["min"]), float(data["distance"]["max"])),
                   {k: float(v) for k, v in data["detour"].items()}, float(data["margin"]))

    def outside(self, start: np.ndarray, hideouts: np.ndarray) -> str | None:
        """Why a request lies outside the training distribution, or None if it lies inside."""
        s = (float(start[0]), float(start[1]))
        inside = cv2.pointPolygonTest(self.hull.astype(np.float32).reshape(-1, 1, 2), s, True)
        if inside < -self.margin:
            return (f"start ({s[0]:g}, {s[1]:g}) lies {-inside:.0f} cells outside the region the planner's training "
                    f"paths started from")
        lo, hi = self.distance
        for k, h in enumerate(np.asarray(hideouts, dtype=np.float64).reshape(-1, 2)):
            near = np.hypot(*(self.hideouts - h).T)
            j = int(np.argmin(near))
            if near[j] > self.margin:
                return (f"hideouts.{k} ({h[0]:g}, {h[1]:g}) is not one the planner was trained on (the nearest, "
                        f"({self.hideouts[j, 0]:g}, {self.hideouts[j, 1]:g}), is {near[j]:.0f} cells away)")
            d = math.hypot(h[0] - s[0], h[1] - s[1])
            if not lo - self.margin <= d <= hi + self.margin:
                return (f"hideouts.{k} lies {d:.0f} cells from the start; training paths spanned {lo:.0f} to "
                        f"{hi:.0f} cells")
        return None


def load_support(domain: str) -> TrainingSupport | None:
    """The recorded support of a domain's planner, or None if none was recorded."""
    path = support_path(domain)
    if not path.exists():
        return None
    return TrainingSupport.from_json(json.loads(path.read_text()))


def _paths(cfg: DomainConfig, seeds: np.ndarray, dataset: Path | None) -> tuple[dict[str, np.ndarray], str]:
    if dataset is not None and dataset.exists():
        arrays, _ = load_dataset(dataset)
        train = np.isin(arrays["seeds"], seeds)
        return {k: v[train] for k, v in arrays.items()}, f"dataset file {dataset.name}"
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "sample.npz")
        make_shard(cfg.name, seeds.tolist(), out)
        with np.load(out) as z:
            return {k: z[k] for k in z.files}, f"{len(seeds)} training seeds planned again"


def build(domain: str, sample: int = 1000, dataset: Path | None = None) -> dict:
    cfg = get_domain(domain)
    planner_manifest = json.loads((checkpoint_dir(cfg.model_domain) /
                                   f"{cfg.model_domain}_diffusion.json").read_text())
    data = planner_manifest["data"]
    first, train = int(data.get("first_seed", 0)), int(data["train"])
    seeds = np.arange(first, first + train, dtype=np.int64)
    starts, hideouts, _ = episode_conditions(get_domain(cfg.model_domain), seeds)
    hull = cv2.convexHull(starts.astype(np.float32).reshape(-1, 1, 2)).reshape(-1, 2)
    points = np.unique(np.rint(hideouts.reshape(-1, 2)), axis=0)
    picked = seeds if dataset is not None and dataset.exists() else \
        seeds[np.linspace(0, train - 1, min(sample, train)).astype(np.int64)]
    arrays, source = _paths(get_domain(cfg.model_domain), picked, dataset)
    wp = arrays["waypoints"].astype(np.float64)
    straight = np.hypot(*(wp[:, -1] - wp[:, 0]).T)
    length = np.hypot(*np.diff(wp, axis=1).transpose(2, 0, 1)).sum(axis=1)
    detour = length / np.maximum(straight, 1.0)
    return {
        "kind": "training_support", "domain": cfg.model_domain,
        "dataset_sha256": data.get("content_sha256", data.get("sha256")),  # older planner manifests: the file's
        "train_seeds": [first, first + train - 1], "path_source": source, "paths": len(wp),
        "margin": MARGIN * max(cfg.width, cfg.height),
        "starts": {"count": len(starts), "hull": hull.round(1).tolist(),
                   "bounds": [float(starts[:, 0].min()), float(starts[:, 0].max()), float(starts[:, 1].min()),
                              float(starts[:, 1].max())]},
        "hideouts": {"points": points.tolist()},
        "distance": {"min": float(straight.min()), "max": float(straight.max()),
                     "p01": float(np.percentile(straight, 1)), "p99": float(np.percentile(straight, 99))},
        "detour": {"p50": float(np.median(detour)), "p95": float(np.percentile(detour, 95)),
                   "p99": float(np.percentile(detour, 99)), "max": float(detour.max())},
        "command": f"python -m models.training_support --domain {cfg.model_domain}",  # main() records its own
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--domain", type=domain_arg, required=True)
    ap.add_argument("--sample", type=int, default=1000, help="training seeds to plan again without a dataset file")
    ap.add_argument("--dataset", type=Path, default=None, help="the dataset file (default: data/<domain>_paths.npz, "
                    "or the bundle's data/)")
    ap.add_argument("--out", type=Path, default=None, help="folder for the support file (default: beside the "
                    "domain's planner checkpoint)")
    args = ap.parse_args(argv)
    cfg = get_domain(args.domain)
    dataset = args.dataset
    if dataset is None:
        for folder in ([Path(cfg.bundle_dir) / "data"] if cfg.bundle_dir else []) + [Path("data")]:
            if (folder / f"{cfg.model_domain}_paths.npz").exists():
                dataset = folder / f"{cfg.model_domain}_paths.npz"
                break
    record = {**build(args.domain, args.sample, dataset), "provenance": provenance(cfg),
              "command": "python -m models.training_support " + " ".join(sys.argv[1:] if argv is None else argv)}
    out = args.out / support_path(args.domain).name if args.out else support_path(args.domain)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"{out}: {record['paths']} paths ({record['path_source']}), distance {record['distance']['min']:.0f}"
          f"-{record['distance']['max']:.0f}, detour p50 {record['detour']['p50']:.3f} p99 "
          f"{record['detour']['p99']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
