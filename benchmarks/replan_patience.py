"""How long the replanning methods wait before they plan again: the choice of ``REPLAN_PATIENCE``.

    python benchmarks/replan_patience.py [--domain prisoner_escape] [--episodes 300] [--first-seed 2000001]
        [--patience 0,60,90,120,150] [--workers 2] [--out benchmarks/results/replan_patience]

Plays Diffusion-RL and Diffusion-RL-Map with a progress watchdog (``sim.policies.watchdog``) at each patience on
the validation seeds, both views (patience 0: no watchdog, the methods as shipped). The rule: the patience with the
best Diffusion-RL score in the local view (the view whose low level stalls) among those that leave every
Diffusion-RL-Map episode of that view unchanged. Writes ``table.md`` and ``runs.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from sim.policies import Method, get_method, register
from sim.runner import run_episodes

BASES = ("diffusion_rl", "diffusion_rl_map")
VIEWS = ("local", "global")


def method_name(base: str, patience: int) -> str:
    return base if patience == 0 else f"{base}_replan_after_{patience}"


def register_variants(patiences: list[int]) -> None:
    from models.learned_methods import replanning

    for base in BASES:
        high_level = get_method(base).waypoints
        assert high_level is not None
        for p in patiences:
            if p:
                register(Method(method_name(base, p), replanning(high_level, p), waypoints=high_level))


def play(task: tuple[str, str, str, int, list[int], list[int]]) -> tuple[str, str, int, list[dict]]:
    domain, view, base, patience, seeds, patiences = task
    register_variants(patiences)
    episodes = run_episodes(domain, view, method_name(base, patience), seeds)
    return view, base, patience, episodes


def summary(episodes: list[dict]) -> dict[str, float]:
    score = np.array([e["score"] for e in episodes])
    return {"score": float(score.mean()), "score_se": float(score.std() / np.sqrt(len(score))),
            "detections": float(np.mean([e["detections"] for e in episodes])),
            "success": float(np.mean([e["success"] for e in episodes]))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="prisoner_escape")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--first-seed", type=int, default=2_000_001)
    p.add_argument("--patience", default="0,60,90,120,150")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/replan_patience"))
    a = p.parse_args(argv)
    patiences = [int(x) for x in a.patience.split(",")]
    if 0 not in patiences:
        patiences.insert(0, 0)
    seeds = list(range(a.first_seed, a.first_seed + a.episodes))
    tasks = [(a.domain, v, b, q, seeds, patiences) for v in VIEWS for b in BASES for q in patiences]
    with ProcessPoolExecutor(a.workers) as pool:
        runs = {(v, b, q): eps for v, b, q, eps in pool.map(play, tasks)}

    def unchanged(view: str, patience: int) -> bool:
        return runs[(view, "diffusion_rl_map", patience)] == runs[(view, "diffusion_rl_map", 0)]

    allowed = [q for q in patiences if q and unchanged("local", q)]
    chosen = max(allowed, key=lambda q: summary(runs[("local", "diffusion_rl", q)])["score"]) if allowed else None
    lines = [f"### Replanning patience, {a.domain}, {a.episodes} validation episodes from seed {a.first_seed:,}\n",
             "Score, detections and success per method (mean, ± standard error of the score); patience 0 is the "
             "method without the watchdog. 'Map unchanged': every Diffusion-RL-Map episode is the same as without.\n",
             "| view | patience | Diffusion-RL score | detections | success | Diffusion-RL-Map score | detections | "
             "success | Map unchanged |", "|---|---|---|---|---|---|---|---|---|"]
    for v in VIEWS:
        for q in patiences:
            d, m = summary(runs[(v, "diffusion_rl", q)]), summary(runs[(v, "diffusion_rl_map", q)])
            cells = [v, str(q or "— (none)")]
            for r in (d, m):
                cells += [f"{r['score']:.1f} ± {r['score_se']:.1f}", f"{r['detections']:.1f}", f"{r['success']:.3f}"]
            lines.append("| " + " | ".join([*cells, "yes" if unchanged(v, q) else "no"]) + " |")
    lines.append(f"\nChosen by the rule (best local Diffusion-RL score, local Diffusion-RL-Map unchanged): "
                 f"patience {chosen}.")
    a.out.mkdir(parents=True, exist_ok=True)
    command = "python benchmarks/replan_patience.py " + " ".join(sys.argv[1:] if argv is None else argv)
    (a.out / "runs.json").write_text(json.dumps(
        {"command": command.strip(), "chosen": chosen,
         "runs": [{"view": v, "method": b, "patience": q, "summary": summary(e), "episodes": e}
                  for (v, b, q), e in runs.items()]}, indent=1))
    (a.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
