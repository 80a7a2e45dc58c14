"""JSON encoders on the service's hot bodies: the stdlib's ``json.dumps``, orjson (what ``service/fast_json.py``
uses) and msgspec where installed.

    python benchmarks/json_encoders.py [--repeats 3]

Bodies: a stored plan (the request, the best candidate, 16 drawn paths of 10 waypoints, as ``PlanRecord.body``
builds it) and a batched step answer of 32 episodes. Then the client's side: a ``step_many`` body of 32
observations held as numpy rows, as ``json.dumps`` of their lists (the client before) and as ``clients.wire``
writes it. Microseconds per encoding, the best of ``--repeats`` runs of 2,000. Writes
``benchmarks/results/json_encoders.md``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import orjson

from clients.wire import step_many_body

OUT = Path(__file__).resolve().parent / "results" / "json_encoders.md"


def bodies() -> dict[str, object]:
    rng = np.random.default_rng(0)
    plan = {"request": {"domain": "prisoner_escape", "start": [2300.0, 2200.0],
                        "hideouts": [[323.0, 1623.0], [376.0, 1190.0], [909.0, 510.0]], "num_samples": 50, "seed": 1},
            "costmap_id": "prisoner_escape-default", "costmap_version": 1,
            "best": {"waypoints": (rng.random((10, 2)) * 2400).round(2).tolist(), "cost": 1.2345,
                     "length": 2345.6, "hideout_index": 0},
            "planner": "diffusion", "reason": None, "seed": 1,
            "candidate_paths": (rng.random((16, 10, 2)) * 2400).round(2).tolist()}
    steps = {"results": [{"episode_id": f"{k:032x}", "status": 200, "error": None,
                          "step": {"action": {"speed": float(rng.random() * 15), "heading": float(rng.random() * 6),
                                              "vector": rng.random(2).tolist()},
                                   "step": k, "waypoint_index": 3, "finished": False}} for k in range(32)]}
    return {"a stored plan body": plan, "a batched step answer (32 episodes)": steps}


def best_us(encode: Callable[[object], object], body: object, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(2000):
            encode(body)
        best = min(best, (time.perf_counter() - t0) / 2000 * 1e6)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    encoders: dict[str, Callable[[object], object]] = {"json.dumps": json.dumps, "orjson": orjson.dumps}
    if importlib.util.find_spec("msgspec") is not None:
        import msgspec

        encoders["msgspec"] = msgspec.json.Encoder().encode
    lines = ["| body | " + " | ".join(f"{name} µs" for name in encoders) + " |",
             "|---" * (len(encoders) + 1) + "|"]
    for name, body in bodies().items():
        assert json.loads(orjson.dumps(body)) == json.loads(json.dumps(body))  # the same document
        lines.append(f"| {name} | " + " | ".join(f"{best_us(e, body, args.repeats):.1f}" for e in encoders.values())
                     + " |")
    steps = [(f"{k:032x}", np.random.default_rng(k).normal(size=25)) for k in range(32)]

    def as_lists(entries: list[tuple[str, np.ndarray]]) -> bytes:
        return json.dumps({"steps": [{"episode_id": e, "observation": o.tolist()} for e, o in entries]}).encode()

    assert json.loads(step_many_body(steps)) == json.loads(as_lists(steps))  # the same document
    lines += ["", "| the client's step_many body (32 observations of 25 numbers, numpy rows) | µs |", "|---|---|",
              f"| json.dumps of the rows' lists (before) | {best_us(as_lists, steps, args.repeats):.1f} |",
              f"| clients.wire.step_many_body (orjson from numpy) | "
              f"{best_us(step_many_body, steps, args.repeats):.1f} |"]
    table = f"`python benchmarks/json_encoders.py` (best of {args.repeats} runs of 2,000)\n\n" + "\n".join(lines) + "\n"
    OUT.write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
