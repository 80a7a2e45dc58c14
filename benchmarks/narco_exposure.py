"""Why Narco is harsh: who detects the evader, and how much of the crossing lies inside the plane's radius.

    python benchmarks/narco_exposure.py [--methods straight,rrt_star,diffusion_rl,diffusion_rl_map]
        [--speeds 12,15,20] [--view global] [--episodes 100] [--first-seed 1000001]
        [--out benchmarks/results/narco_exposure]

``--speeds`` adds a row ``straight_at_<v>`` per speed: the straight line to the nearest hideout at v cells/step
instead of full speed. A slower evader has a smaller detection radius; these rows measure whether that makes the
plane lose it.

Per method, over the live (non-final) steps of every episode: the share detected by any pursuer (what the score
counts), by the plane, by a boat; the share of steps with the plane within the evader's detection radius at full
speed on that cell (r0 = 3 · (4 · β · c_v · 30 + 1), the largest radius the evader can have); the evader's mean
speed; and the step of the first plane detection. Writes ``episodes.json`` and ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sim.domains import get_domain
from sim.engine import BatchedEngine
from sim.policies import Method, register
from sim.policies.straight import StraightToNearestHideout
from sim.runner import prepare
from sim.world import get_world


def straight_at(speed: float) -> Method:
    def factory(engine: BatchedEngine) -> StraightToNearestHideout:
        policy = StraightToNearestHideout(engine)
        policy.max_speed = speed
        return policy

    return Method(f"straight_at_{speed:g}", factory, description=f"straight to the nearest hideout at {speed:g}")


def play(domain: str, view: str, method: str, seeds: list[int]) -> list[dict]:
    cfg = get_domain(domain)
    world = get_world(cfg)
    plane = [p.name for p in cfg.pursuers].index("plane")
    beta = cfg.pursuers[plane].beta
    engine, policy = prepare(domain, view, method, seeds, plugins=["models.learned_methods"])
    s = engine.state
    n = len(seeds)
    live_steps = np.zeros(n)
    any_hs, by_plane, by_boat, plane_in_reach, speed = (np.zeros(n) for _ in range(5))
    first_plane = np.full(n, -1)
    while not s.done.all():
        live = ~s.done
        before = s.evader_pos.copy()
        engine.step_live(policy.act(engine.obs))
        counted = live & ~s.done  # the final step's detection does not count (the score's rule)
        live_steps += counted
        any_hs += counted & s.detected_hs
        det_plane = counted & s.detected_pursuer[:, plane]
        by_plane += det_plane
        by_boat += counted & np.delete(s.detected_pursuer, plane, axis=1).any(axis=1)
        first_plane = np.where((first_plane < 0) & det_plane, s.t, first_plane)
        cells = np.clip(np.rint(s.evader_pos).astype(int), 0, [cfg.width - 1, cfg.height - 1])
        cv = world.visibility[cells[:, 0], cells[:, 1]]
        reach = 3.0 * (4.0 * beta * cv * cfg.evader_speed + 1.0)
        d_plane = np.linalg.norm(s.pursuer_pos[:, plane] - s.evader_pos, axis=1)
        plane_in_reach += counted & (d_plane <= reach)
        speed += np.where(counted, np.linalg.norm(s.evader_pos - before, axis=1), 0.0)
    out = []
    for i, seed in enumerate(seeds):
        k = max(live_steps[i], 1)
        out.append({"seed": int(seed), **engine.metrics(i), "detected_share": any_hs[i] / k,
                    "plane_share": by_plane[i] / k, "boat_share": by_boat[i] / k,
                    "plane_within_full_speed_radius_share": plane_in_reach[i] / k, "mean_speed": speed[i] / k,
                    "first_plane_detection": int(first_plane[i])})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="narco_interdiction")
    p.add_argument("--methods", default="straight,rrt_star,diffusion_rl,diffusion_rl_map")
    p.add_argument("--speeds", default="", help="comma-separated speeds (cells/step) for straight_at_<v> rows")
    p.add_argument("--view", default="global", choices=["global", "local"])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=1_000_001)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/narco_exposure"))
    a = p.parse_args(argv)
    seeds = list(range(a.first_seed, a.first_seed + a.episodes))
    methods = [m for m in a.methods.split(",") if m]
    for v in (float(x) for x in a.speeds.split(",") if x):
        register(straight_at(v))
        methods.append(straight_at(v).name)
    runs = {m: [e for k in range(0, len(seeds), 25) for e in play(a.domain, a.view, m, seeds[k:k + 25])]
            for m in methods}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "episodes.json").write_text(json.dumps({
        "command": "python benchmarks/narco_exposure.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "episodes": runs}, indent=1))
    lines = [f"### Who sees the evader: {a.domain}, {a.view} view, seeds {seeds[0]:,}-{seeds[-1]:,}\n",
             "| method | detections | success | steps | share of steps detected | by the plane | by a boat | plane "
             "within the full-speed radius | mean speed (cells/step) | median first plane detection (step) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for m, eps in runs.items():
        def mean(key: str, eps: list[dict] = eps) -> float:
            return float(np.mean([e[key] for e in eps]))

        first = [e["first_plane_detection"] for e in eps if e["first_plane_detection"] >= 0]
        lines.append(f"| {m} | {mean('detections'):.1f} | {mean('success'):.2f} | {mean('time'):.0f} | "
                     f"{mean('detected_share'):.2f} | {mean('plane_share'):.2f} | {mean('boat_share'):.2f} | "
                     f"{mean('plane_within_full_speed_radius_share'):.2f} | {mean('mean_speed'):.1f} | "
                     f"{np.median(first) if first else float('nan'):.0f} |")
    (a.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
