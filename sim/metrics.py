"""The spec's episode metrics, summarised the same way for every method (prisoner_escape.md §15)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

METRICS = ("score", "detections", "success", "time", "closest_distance")
# Which way is better, for every table's header: more score, fewer detections, more success, less time, more
# distance from the nearest pursuer.
BETTER = {"score": "↑", "detections": "↓", "success": "↑", "time": "↓", "closest_distance": "↑"}
SCORE_FORMULA = ("score = +50 on reaching a hideout, −50 at the time-out, −1 per detected step (50·success − "
                 "50·(1 − success) − detections); time in steps, closest_distance in cells")


def header(names: Sequence[str], labels: Mapping[str, str] | None = None) -> str:
    """A table's header row, each metric with the way that is better."""
    return "| method | " + " | ".join(f"{(labels or {}).get(k, k)} {BETTER[k]}" for k in names) + " |"


def summarize(episodes: Sequence[Mapping[str, float]]) -> dict[str, tuple[float, float]]:
    """Mean and population std (ddof 0) of each metric over episodes."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    out = {}
    for m in METRICS:
        v = np.array([e[m] for e in episodes], dtype=np.float64)
        out[m] = (float(v.mean()), float(v.std(ddof=0)))
    return out


def format_table(rows: Mapping[str, Mapping[str, tuple[float, float]]]) -> str:
    """A markdown table: one row per method, mean ± std per metric."""
    head = header(METRICS)
    sep = "|---" * (len(METRICS) + 1) + "|"
    lines = [head, sep]
    for name, summary in rows.items():
        cells = [f"{summary[m][0]:.2f} ± {summary[m][1]:.2f}" for m in METRICS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
