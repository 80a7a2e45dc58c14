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

from models import diffusion_waypoints
from models.hazard import REPORT_TRUST, Hazard, followed, hazard_path, load_hazard, pixel_index
from models.learned_methods import hazard_waypoints
from sim.domains import get_domain

WORLD = "prisoner_escape_new_cameras"
REPORT_SEEDS = 5_000_001
HELD_OUT = 8_000_001
VALIDATION = 2_000_001  # where --choose picks REPORT_TRUST (the held-out seeds make no choice)
TRUSTS = (None, 30.0, 10.0, 3.0, 1.0)
REPORTER = "hazard"
OUT = Path("benchmarks/results/live_reports")


def play(hazard: Hazard, seeds: list[int], record: bool, reporter: str = "hazard",
         ) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """Scores over ``seeds`` of ``diffusion_rl_hazard`` on ``hazard`` (``reporter`` "hazard") or of Diffusion-RL
    (one diffusion path to a random hideout, "diffusion_rl") and, with ``record``, each episode's trail (positions
    after each step) and detected flags: what a user would report."""
    provider = (hazard_waypoints(WORLD, ("diffusion",), hazard=hazard) if reporter == "hazard" else
                diffusion_waypoints(get_domain(WORLD).model_domain))
    engine, policy = followed(WORLD, "global", seeds, lambda i, start, hideouts, seed: provider(start, hideouts,
                                                                                                 seed))
    s = engine.state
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


def curve(start: Hazard, trust: float | None, held: list[int], reports_wanted: int, every: int, reporter: str,
          ) -> tuple[list[dict[str, float]], np.ndarray, int]:
    """The score on ``held`` after every block of reports, against the offline rebuild (paired), and the counts."""
    offline, _ = load_hazard(WORLD)
    target, _ = play(offline, held, record=False)
    assert start.counts is not None, "the original hazard was saved without its counts: rebuild it"
    reports: list[tuple[np.ndarray, np.ndarray]] = []
    hazard, rows = start, []
    while True:
        score, _ = play(hazard, held, record=False)
        diff = score - target
        rows.append({"reports": len(reports), "score": float(score.mean()),
                     "score_se": float(score.std(ddof=1) / np.sqrt(len(score))),
                     "vs_offline": float(diff.mean()), "vs_offline_se": float(diff.std(ddof=1) / np.sqrt(len(diff)))})
        print(reporter, trust, rows[-1], flush=True)
        if len(reports) >= reports_wanted:
            return rows, target, len(reports)
        first = REPORT_SEEDS + len(reports)
        _, block = play(hazard, list(range(first, first + every)), record=True, reporter=reporter)
        reports += block
        visits, detected = counted(reports, start.rate.shape, start.resolution)
        rate, pooled = start.counts.rate(visits, detected, trust=trust)
        hazard = Hazard(rate, pooled, start.resolution, start.steps_per_cell, start.counts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reports", type=int, default=300)
    p.add_argument("--every", type=int, default=50)
    p.add_argument("--episodes", type=int, default=100, help="held-out episodes per point of the curve")
    p.add_argument("--reporter", choices=["hazard", "diffusion_rl"], default=REPORTER,
                   help="what the reported episodes play: diffusion_rl_hazard on the hazard so far, or Diffusion-RL "
                   "(one diffusion path to a random hideout)")
    p.add_argument("--trusts", default=",".join("none" if t is None else f"{t:g}" for t in TRUSTS),
                   help="with --choose: the trusts to try (none: no cap)")
    p.add_argument("--choose", action="store_true", help=f"try the shipped counts' trust {TRUSTS} on the "
                   f"validation seeds ({VALIDATION:,}+) and write choose_<reporter>.md, instead of the held-out curve")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    start, _ = load_hazard(get_domain(WORLD).model_domain)  # learned under the original cameras
    OUT.mkdir(parents=True, exist_ok=True)
    command = "python benchmarks/live_reports.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if a.choose:
        val = list(range(VALIDATION, VALIDATION + a.episodes))
        lines = ["| trust (pooled steps) | score after 0 | after " + str(a.reports) + " | − offline (paired) ± SE |",
                 "|---|---|---|---|"]
        for trust in [None if t == "none" else float(t) for t in a.trusts.split(",")]:
            rows, _, _ = curve(start, trust, val, a.reports, a.every, a.reporter)
            lines.append(f"| {'all (no cap)' if trust is None else f'{trust:g}'} | {rows[0]['score']:.1f} | "
                         f"{rows[-1]['score']:.1f} | {rows[-1]['vs_offline']:+.1f} ± {rows[-1]['vs_offline_se']:.1f} |")
        text = (f"`{command}`, validation seeds {VALIDATION:,}+ ({a.episodes} episodes), reports played by "
                f"{a.reporter}\n\n" + "\n".join(lines) + "\n")
        (OUT / f"choose_{a.reporter}.md").write_text(text)
        print(text)
        return 0
    held = list(range(HELD_OUT, HELD_OUT + a.episodes))
    rows, target, n = curve(start, REPORT_TRUST, held, a.reports, a.every, a.reporter)
    offline_manifest = json.loads(hazard_path(WORLD).with_suffix(".json").read_text())
    record = {"world": WORLD, "method": "diffusion_rl_hazard", "trust": REPORT_TRUST, "reporter": a.reporter,
              "held_out_seeds": [held[0], held[-1]], "report_seeds": [REPORT_SEEDS, REPORT_SEEDS + n - 1],
              "offline": {"score": float(target.mean()), "score_se": float(target.std(ddof=1) / np.sqrt(len(target))),
                          "hazard_sha256": offline_manifest["sha256"]},
              "curve": rows, "seconds": round(time.perf_counter() - t0, 1), "command": command}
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
