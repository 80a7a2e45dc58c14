"""Pursuer presets: ``kind = "helicopter"`` in a world file's ``[[pursuers]]`` fills every key it leaves out.

The values are physical (km/h, minutes), so a preset means the same thing at any cell size and step length; the
units pass (``world_units``) turns them into cells per step and steps. Where a value is the paper's, its domain is
named; the drone's are ours. ``beta`` sets how far the unit sees the evader (its detection radius at c_v = 1 is
gain x beta x the evader's speed per step + offset: 12 x 0.75 x 15 + 3 = 138 cells for Prisoner's helicopter);
``evader_beta`` how far the evader sees the unit (gain x evader_beta x c_v x the unit's own speed per step: a
fast, loud aircraft is heard from afar, a slow search party only close by).
"""

from __future__ import annotations

from typing import Any

PRESETS: dict[str, dict[str, Any]] = {
    # Prisoner Escape's helicopter: 127 cells/step of 21 m at one-minute steps
    "helicopter": {"speed": "160 km/h", "beta": 0.75, "evader_beta": 0.7, "crosses_obstacles": True,
                   "destinations": "anywhere", "spawn": "anywhere"},
    # Prisoner Escape's search party: 20 cells/step
    "search_party": {"speed": "25.2 km/h", "beta": 0.75, "evader_beta": 3.5, "crosses_obstacles": False,
                     "destinations": "free", "spawn": "free"},
    # Narco Interdiction's patrol boat: 40 cells/step, the sea's larger beta
    "boat": {"speed": "50.4 km/h", "beta": 1.5, "evader_beta": 3.5, "crosses_obstacles": False,
             "destinations": "free", "spawn": "free"},
    # Narco Interdiction's patrol plane: 250 cells/step, 200 minutes aloft then 40 on the ground, still looking.
    # Unlike Narco's (kept off land, as its reference), a preset plane flies over obstacles.
    "plane": {"speed": "315 km/h", "beta": 1.5, "evader_beta": 0.7, "crosses_obstacles": True,
              "destinations": "anywhere", "spawn": "anywhere", "battery": "200 min", "recharge": "40 min",
              "detects_while_recharging": True},
    # Our choice: a small quadcopter. Its cruise of 60 km/h and half-hour battery are a common survey drone's; its
    # camera sees less than a helicopter's crew (beta 0.5 against 0.75), and it is small and quiet: the evader
    # spots it at a seventh of a helicopter's factor (0.1 against 0.7, about 1.2 km at c_v = 1 at one-minute steps).
    # It lands to recharge and sees nothing meanwhile.
    "drone": {"speed": "60 km/h", "beta": 0.5, "evader_beta": 0.1, "crosses_obstacles": True,
              "destinations": "anywhere", "spawn": "anywhere", "battery": "30 min", "recharge": "15 min",
              "detects_while_recharging": False},
}

# Without a kind, a unit the evader has to spot gets the paper's value for its class: every aircraft of both domains
# has 0.7, every surface unit 3.5.
EVADER_BETA_AIRCRAFT = 0.7
EVADER_BETA_SURFACE = 3.5


def apply_presets(data: dict[str, Any]) -> list[tuple[tuple[str | int, ...], str]]:
    """Fill each ``[[pursuers]]`` table from its ``kind``, in place (its own keys win); the problems found."""
    problems: list[tuple[tuple[str | int, ...], str]] = []
    pursuers = data.get("pursuers")
    if not isinstance(pursuers, list):
        return problems
    for i, table in enumerate(pursuers):
        if not isinstance(table, dict) or "kind" not in table:
            continue
        kind = table.pop("kind")
        if kind not in PRESETS:
            problems.append((("pursuers", i, "kind"), f"{kind!r}: must be one of {', '.join(sorted(PRESETS))}"))
            continue
        filled = {**PRESETS[kind], **table}
        filled.setdefault("name", kind)
        table.clear()
        table.update(filled)
    return problems


def default_evader_beta(crosses_obstacles: bool) -> float:
    return EVADER_BETA_AIRCRAFT if crosses_obstacles else EVADER_BETA_SURFACE
