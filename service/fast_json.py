"""JSON out on the hot paths (stored plan and episode bodies, a step batch's rows, the step answers): orjson, which
writes them in about a fifteenth of ``json.dumps``' time (benchmarks/json_encoders.py).

Compact, UTF-8, numpy scalars and arrays as numbers. What goes through here is validated input and the models'
output, all finite (orjson would write a NaN as null where ``json.dumps`` writes the non-JSON ``NaN``).
"""

from __future__ import annotations

import orjson

_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def dumps(value: object) -> str:
    return orjson.dumps(value, option=_OPTIONS).decode()


def dumps_bytes(value: object) -> bytes:
    return orjson.dumps(value, option=_OPTIONS)
