"""The spec's episode metrics, summarised the same way for every method (prisoner_escape.md §15)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

METRICS = ("score", "detections", "success", "time", "closest_distance")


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
    head = "| method | " + " | ".join(METRICS) + " |"
    sep = "|---" * (len(METRICS) + 1) + "|"
    lines = [head, sep]
    for name, summary in rows.items():
        cells = [f"{summary[m][0]:.2f} ± {summary[m][1]:.2f}" for m in METRICS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
