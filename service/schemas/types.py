"""Strict field types of the request schemas.

JSON has no complex numbers, but pydantic's lax mode turns ``"5"`` into 5, ``true`` into 1.0 and ``"yes"`` into
True, and accepts ``NaN``, ``Infinity`` and ``1e999``; a request that says something else than it means is refused
instead. Ints stay welcome where a float is asked for (``[2300, 2200]`` is a point), bools never are. Only these
element types are strict, not whole models: in Python mode a strict model would also refuse a list for a tuple,
and FastAPI validates parsed bodies in Python mode.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import AllowInfNan, BaseModel, BeforeValidator, ConfigDict, Field, Strict

Real = Annotated[float, Strict(), AllowInfNan(False)]
# The simulator scales every observation entry into [-1, 1] (its observation space); far outside it the policy's
# arithmetic overflows (1e308 became inf in float32, then NaN actions and a 500). The margin covers rounding.
ObservationValue = Annotated[float, Strict(), AllowInfNan(False), Field(ge=-1.000001, le=1.000001)]
StrictPoint = tuple[Real, Real]
Count = Annotated[int, Strict()]
Flag = Annotated[bool, Strict()]
# Seeds and step indices become uint64 noise keys. At most 2**53 - 1: the largest integer every JSON client reads
# exactly (JavaScript's numbers are doubles: the console showed ...196000 for a drawn seed ...196147); the seeds the
# service draws keep to the same range (SEED_BITS).
SEED_MAX = 2**53 - 1
SEED_BITS = 53
Seed = Annotated[int, Strict(), Field(ge=0, le=SEED_MAX)]
# Every id that names a path segment (costmaps and zones): ASCII only, as ids travel in the ETag and Location
# headers. Not dots alone: "." and ".." are a URL's dot-segments, which clients resolve away before sending (DELETE
# /v1/costmaps/m/zones/.. reaches DELETE /v1/costmaps/m). At most 64 (the schemas add max_length; this pattern alone
# is what Rust's regex engine, without look-ahead, can say).
PATH_ID_PATTERN = r"^[A-Za-z0-9._-]{0,63}[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}$"
PATH_ID_MAX = 64
HEX_ID_PATTERN = r"^[0-9a-f]{32}$"  # plan and episode ids

# The request limits' defaults (``service.config.Settings`` can lower or raise each with DRP_*). The schemas show
# them as constraints; the service enforces the configured value.
DEFAULT_SAMPLES = 30
MAX_SAMPLES = 200
MAX_HIDEOUTS = 12
MAX_ZONES = 100
MAX_POLYGON_VERTICES = 64


def _timestamp_text(v: Any) -> Any:
    # Lax datetimes take numbers as Unix seconds (and true as 1970-01-01T00:00:01): a moment is an ISO 8601 string.
    if not isinstance(v, str | datetime):
        raise ValueError("must be an ISO 8601 date and time with a time zone, e.g. 2030-01-01T00:00:00Z")
    return v


Moment = Annotated[datetime, BeforeValidator(_timestamp_text)]


class RequestModel(BaseModel):
    """A request body: a field it does not know is refused (422 naming it), so a typo such as ``num_sample`` is
    not silently ignored, leaving the default in force."""

    model_config = ConfigDict(extra="forbid")
