"""The step routes' request bodies: observations as JSON, written by orjson straight from numpy.

A batched step of 32 episodes is 768 numbers. ``json.dumps`` of their lists took about 1 ms of the client's time per
call on the 2-core dev machine, a third of a closed loop's round; orjson writes the same values in about 50 µs.
orjson writes NaN and infinity as null, which the server would refuse as "not a number": those bodies go through
``json.dumps`` as before, so the server refuses them with its own ``not_finite`` naming the field.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import orjson

Observation = Sequence[float] | np.ndarray


def _dumps(body: Callable[[list[Any]], object], observations: Sequence[Observation]) -> bytes:
    """``body(rows)`` as JSON, the rows being the observations as float64 arrays (as lists where one is not
    finite)."""
    rows = [np.asarray(o, dtype=np.float64) for o in observations]
    if not rows or np.isfinite(np.concatenate([r.ravel() for r in rows])).all():
        return orjson.dumps(body(rows), option=orjson.OPT_SERIALIZE_NUMPY)
    return json.dumps(body([r.tolist() for r in rows])).encode()


def step_body(observation: Observation) -> bytes:
    """``POST /v1/episodes/{id}/step``'s body."""
    return _dumps(lambda rows: {"observation": rows[0]}, [observation])


def step_many_body(steps: Sequence[tuple[str, Observation]]) -> bytes:
    """``POST /v1/episodes/step``'s body."""
    return _dumps(lambda rows: {"steps": [{"episode_id": eid, "observation": row}
                                          for (eid, _), row in zip(steps, rows, strict=True)]},
                  [obs for _, obs in steps])


def step_message(episode_id: str, observation: Observation, expected_step: int | None = None) -> str:
    """One message of the step stream (a text frame); ``expected_step``: its sequence number (the episode's step
    count before it), so that a message sent again replays the stored answer."""
    extra = {} if expected_step is None else {"expected_step": int(expected_step)}
    return _dumps(lambda rows: {"episode_id": episode_id, "observation": rows[0], **extra}, [observation]).decode()
