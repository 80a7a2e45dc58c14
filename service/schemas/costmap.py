from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .types import Flag, Moment, Real, StrictPoint


class ZoneIn(BaseModel):
    """A danger zone: a circle or a polygon, with a cost in (0, 1] or impassable."""

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"shape": "circle", "center": [1000, 1600], "radius": 300, "cost": 0.8, "label": "patrol"},
        {"shape": "polygon", "points": [[500, 500], [900, 500], [700, 900]], "impassable": True,
         "expires_at": "2030-01-01T00:00:00Z"}]})

    id: str | None = Field(None, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    shape: Literal["circle", "polygon"]
    center: StrictPoint | None = None
    radius: Real | None = Field(None, gt=0)
    points: list[StrictPoint] | None = None
    cost: Real = Field(1.0, gt=0, le=1)
    impassable: Flag = False
    label: str | None = Field(None, max_length=200)
    expires_at: Moment | None = None

    @model_validator(mode="after")
    def _shape_fields(self) -> ZoneIn:
        if self.shape == "circle" and (self.center is None or self.radius is None):
            raise ValueError("a circle zone needs 'center' and 'radius'")
        if self.shape == "polygon" and (self.points is None or len(self.points) < 3):
            raise ValueError("a polygon zone needs 'points' with at least 3 vertices")
        return self


class Zone(ZoneIn):
    id: str  # type: ignore[assignment]
    active: bool = Field(True, description="false once expired")


class CostmapInfo(BaseModel):
    id: str
    domain: str
    version: int
    etag: str
    source: str = Field(examples=["obstacle-only default", "uploaded", "learned"])
    rows: int
    cols: int
    resolution: float = Field(description="cells per pixel")
    zones: list[Zone]
    updated_at: datetime


class ZoneList(BaseModel):
    zones: list[ZoneIn] = Field(max_length=10_000)
