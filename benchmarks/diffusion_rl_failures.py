"""Why Diffusion-RL (one diffusion path, the SAC low level) fails where Diffusion-RL-Map does not.

    python benchmarks/diffusion_rl_failures.py [--domain prisoner_escape] [--view global] [--episodes 100]
        [--first-seed 1000001] [--out benchmarks/results/diffusion_rl_failures]

Plays ``diffusion_rl`` and ``diffusion_rl_map`` on the same seeds and, per episode, records where the low level
stopped making progress along its path: the last step a waypoint was reached, the waypoint it was heading for,
how far it ended from that waypoint, and how close the nearest pursuer came to that waypoint while it was
stalled. Writes ``episodes.json`` and ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sim.domains import get_domain
from sim.runner import prepare


def play(domain: str, view: str, method: str, seeds: list[int]) -> list[dict]:
    engine, policy = prepare(domain, view, method, seeds, plugins=["models.learned_methods"])
    s = engine.state
    n = len(seeds)
    last_advance = np.zeros(n, np.int64)
    index = s.wp_index.copy()
    pursuer_near_target = np.full(n, np.inf)  # closest a pursuer came to the current waypoint since the stall
    while not s.done.all():
        live = ~s.done
        engine.step_live(policy.act(engine.obs))
        moved = live & (s.wp_index != index)
        last_advance[moved] = s.t[moved]
        pursuer_near_target[moved] = np.inf
        index = s.wp_index.copy()
        target = s.waypoints[np.arange(n), index]
        d = np.linalg.norm(s.pursuer_pos - target[:, None, :], axis=2).min(axis=1)
        pursuer_near_target = np.where(live, np.minimum(pursuer_near_target, d), pursuer_near_target)
    out = []
    for i, seed in enumerate(seeds):
        target = s.waypoints[i, s.wp_index[i]]
        out.append({"seed": int(seed), **engine.metrics(i), "waypoint_index": int(s.wp_index[i]),
                    "last_advance_t": int(last_advance[i]),
                    "end_distance_to_waypoint": float(np.linalg.norm(s.evader_pos[i] - target)),
                    "pursuer_closest_to_waypoint_since": float(pursuer_near_target[i])})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="prisoner_escape")
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=1_000_001)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/diffusion_rl_failures"))
    a = p.parse_args(argv)
    seeds = list(range(a.first_seed, a.first_seed + a.episodes))
    runs = {m: [e for k in range(0, len(seeds), 25) for e in play(a.domain, a.view, m, seeds[k:k + 25])]
            for m in ("diffusion_rl", "diffusion_rl_map")}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "episodes.json").write_text(json.dumps({"command": "python benchmarks/diffusion_rl_failures.py "
                                                     + " ".join(sys.argv[1:] if argv is None else argv),
                                                     "episodes": runs}, indent=1))
    lines = [f"### Diffusion-RL failures, {a.domain}, {a.view} view, seeds {seeds[0]:,}-{seeds[-1]:,}\n",
             "| method | episodes | failures | of which timeouts | median detections (failures) | median steps "
             "stalled before the end | median waypoint reached (of 9) | median end distance to its waypoint |",
             "|---|---|---|---|---|---|---|---|"]
    horizon = get_domain(a.domain).horizon
    for m, eps in runs.items():
        fails = [e for e in eps if not e["success"]]
        med = (lambda xs: f"{np.median(xs):.0f}" if xs else "—")  # noqa: E731
        lines.append(f"| {m} | {len(eps)} | {len(fails)} | {sum(e['time'] >= horizon for e in fails)} | "
                     f"{med([e['detections'] for e in fails])} | "
                     f"{med([e['time'] - e['last_advance_t'] for e in fails])} | "
                     f"{med([e['waypoint_index'] - 1 for e in fails])} | "
                     f"{med([e['end_distance_to_waypoint'] for e in fails])} |")
    both = {e["seed"] for e in runs["diffusion_rl"] if not e["success"]}
    lines.append(f"\nSeeds where diffusion_rl fails: {sorted(both)}")
    (a.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
