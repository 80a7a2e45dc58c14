"""Table II, live: the original cameras' hazard learning the new cameras from reported episodes.

    python benchmarks/live_reports.py [--reports 300] [--every 50] [--episodes 100]

Prisoner Escape with the new cameras (``prisoner_escape_new_cameras``: planner and low level of the original
world). Diffusion-RL ranking by the hazard (``diffusion_rl_hazard``) starts on the hazard learned under the
original cameras. Episodes it plays in the new world (seeds 5,000,001+) are reported one after the other: each
adds its trail's steps and detected steps to the counts, and the hazard is estimated again, exactly as
``POST /v1/costmaps/{id}/reports`` does (``models.hazard.RawCounts.rate``; the reported episodes are played on the
hazard as it stands when they start, a block of ``--every`` at a time). After every block, the method's score on
held-out seeds (8,000,001+, on which no choice was made) is measured on the hazard so far, against the same seeds on
the hazard rebuilt offline on the new cameras (``python -m models.hazard --domain prisoner_escape_new_cameras``),
paired per episode. Writes ``benchmarks/results/live_reports/`` (``curve.json``, ``curve.md``, ``curve.png``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from models.hazard import Hazard, load_hazard, pixel_index
from models.learned_methods import SacFollower, hazard_waypoints
from sim.domains import get_domain
from sim.engine import BatchedEngine

WORLD = "prisoner_escape_new_cameras"
REPORT_SEEDS = 5_000_001
HELD_OUT = 8_000_001
OUT = Path("benchmarks/results/live_reports")


def play(hazard: Hazard, seeds: list[int], record: bool) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """Scores of ``diffusion_rl_hazard`` on ``hazard`` over ``seeds`` and, with ``record``, each episode's trail
    (positions after each step) and detected flags: what a user would report."""
    cfg = get_domain(WORLD)
    engine = BatchedEngine(cfg, len(seeds), view="global", waypoints=True)
    engine.reset(seeds=np.asarray(seeds, dtype=np.int64))
    provider = hazard_waypoints(WORLD, ("diffusion",), hazard=hazard)
    s = engine.state
    engine.set_waypoints(np.arange(len(seeds)), np.stack([provider(s.evader_pos[i].copy(), s.hideouts[i].copy(),
                                                                   seed) for i, seed in enumerate(seeds)]))
    policy = SacFollower(engine)
    policy.reset(engine, np.arange(len(seeds)), np.asarray(seeds, dtype=np.int64))
    trails: list[list[np.ndarray]] = [[] for _ in seeds]
    flags: list[list[bool]] = [[] for _ in seeds]
    while not s.done.all():
        live = np.flatnonzero(~s.done)
        before = s.detections[live].copy()
        engine.step_live(policy.act(engine.obs))
        if record:
            for j, i in enumerate(live):
                trails[i].append(s.evader_pos[i].copy())
                flags[i].append(bool(s.detections[i] > before[j]))
    reports = [(np.array(t), np.array(f)) for t, f in zip(trails, flags, strict=True)] if record else []
    return s.score.copy(), reports


def counted(reports: list[tuple[np.ndarray, np.ndarray]], shape: tuple[int, int], resolution: float,
            ) -> tuple[np.ndarray, np.ndarray]:
    """The steps and detected steps per pixel of the reports (``service.reports`` counts a report the same way)."""
    visits, detected = np.zeros(shape[0] * shape[1]), np.zeros(shape[0] * shape[1])
    for trail, seen in reports:
        px = pixel_index(trail, shape, resolution)
        visits += np.bincount(px, minlength=visits.size)
        detected += np.bincount(px, weights=seen.astype(np.float64), minlength=visits.size)
    return visits.reshape(shape), detected.reshape(shape)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reports", type=int, default=300)
    p.add_argument("--every", type=int, default=50)
    p.add_argument("--episodes", type=int, default=100, help="held-out episodes per point of the curve")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    start, _ = load_hazard(get_domain(WORLD).model_domain)  # learned under the original cameras
    offline, offline_manifest = load_hazard(WORLD)
    assert start.counts is not None, "the original hazard was saved without its counts: rebuild it"
    held = list(range(HELD_OUT, HELD_OUT + a.episodes))
    target, _ = play(offline, held, record=False)
    reports: list[tuple[np.ndarray, np.ndarray]] = []
    hazard = start
    rows = []
    while True:
        score, _ = play(hazard, held, record=False)
        diff = score - target
        rows.append({"reports": len(reports), "score": float(score.mean()),
                     "score_se": float(score.std(ddof=1) / np.sqrt(len(score))),
                     "vs_offline": float(diff.mean()), "vs_offline_se": float(diff.std(ddof=1) / np.sqrt(len(diff)))})
        print(rows[-1], flush=True)
        if len(reports) >= a.reports:
            break
        first = REPORT_SEEDS + len(reports)
        _, block = play(hazard, list(range(first, first + a.every)), record=True)
        reports += block
        visits, detected = counted(reports, start.rate.shape, start.resolution)
        rate, pooled = start.counts.rate(visits, detected)
        hazard = Hazard(rate, pooled, start.resolution, start.steps_per_cell, start.counts)
    record = {"world": WORLD, "method": "diffusion_rl_hazard", "held_out_seeds": [held[0], held[-1]],
              "report_seeds": [REPORT_SEEDS, REPORT_SEEDS + len(reports) - 1],
              "offline": {"score": float(target.mean()), "score_se": float(target.std(ddof=1) / np.sqrt(len(target))),
                          "hazard_sha256": offline_manifest["sha256"]},
              "curve": rows, "seconds": round(time.perf_counter() - t0, 1),
              "command": "python benchmarks/live_reports.py " + " ".join(sys.argv[1:] if argv is None else argv)}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "curve.json").write_text(json.dumps(record, indent=1) + "\n")
    lines = ["| reports | score ± SE | − offline rebuild (paired) ± SE |", "|---|---|---|"]
    lines += [f"| {r['reports']} | {r['score']:.1f} ± {r['score_se']:.1f} | {r['vs_offline']:+.1f} ± "
              f"{r['vs_offline_se']:.1f} |" for r in rows]
    lines.append(f"| offline rebuild | {record['offline']['score']:.1f} ± {record['offline']['score_se']:.1f} | |")
    (OUT / "curve.md").write_text("\n".join(lines) + "\n")
    draw(record, OUT / "curve.png")
    print("\n".join(lines))
    return 0


def draw(record: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = record["curve"]
    fig, ax = plt.subplots(figsize=(6, 4))
    x = [r["reports"] for r in rows]
    ax.errorbar(x, [r["score"] for r in rows], yerr=[r["score_se"] for r in rows], fmt="o-", color="tab:red",
                label="original cameras' hazard + reports")
    off = record["offline"]
    ax.axhline(off["score"], color="tab:blue", ls="--", label="hazard rebuilt offline on the new cameras")
    ax.axhspan(off["score"] - off["score_se"], off["score"] + off["score_se"], color="tab:blue", alpha=0.12)
    ax.set_xlabel("reported episodes")
    ax.set_ylabel(f"score on held-out seeds ({len(range(*record['held_out_seeds'])) + 1} episodes)")
    ax.set_title("Prisoner Escape, new cameras: learning from reports", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
