"""Costmaps and their danger zones (``/v1/costmaps``)."""

from __future__ import annotations

import re
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from shapes import self_crossing

from .types import (
    MAX_POLYGON_VERTICES,
    MAX_ZONES,
    PATH_ID_MAX,
    PATH_ID_PATTERN,
    Flag,
    Moment,
    Real,
    RequestModel,
    StrictPoint,
)

# The validation context of zones read back from the store (see ``ZoneIn._path_id``).
STORED = {"stored": True}


class ZoneIn(RequestModel):
    """A danger zone: a circle or a polygon, with a cost in (0, 1] or impassable."""

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"shape": "circle", "center": [1000, 1600], "radius": 300, "cost": 0.8, "label": "patrol"},
        {"shape": "polygon", "points": [[500, 500], [900, 500], [700, 900]], "impassable": True,
         "expires_at": "2030-01-01T00:00:00Z"}]})

    id: str | None = Field(None, max_length=PATH_ID_MAX, json_schema_extra={"pattern": PATH_ID_PATTERN},
                           examples=["patrol-north"], description="unique within the costmap; 1 to 64 of A-Z a-z "
                           "0-9 . - _, not dots alone (the costmap ids' rule); generated (12 hex characters) when "
                           "left out")
    shape: Literal["circle", "polygon"] = Field(description="with `center` and `radius`, or with `points`")
    center: StrictPoint | None = Field(None, examples=[[1000, 1600]],
                                       description="a circle's centre, in cells (x east, y north)")
    radius: Real | None = Field(None, gt=0, examples=[300], description="a circle's radius, in cells")
    points: Annotated[list[StrictPoint], Field(json_schema_extra={"minItems": 3, "maxItems": MAX_POLYGON_VERTICES})
                      ] | None = Field(
        None, examples=[[[500, 500], [900, 500], [700, 900]]],
        description=f"a polygon's vertices in order, in cells; 3 to {MAX_POLYGON_VERTICES} "
        "(DRP_MAX_POLYGON_VERTICES)")
    cost: Real = Field(1.0, gt=0, le=1, examples=[0.8], description="the costmap value inside (the higher of it "
                       "and the map's own value counts), 0 < cost <= 1")
    impassable: Flag = Field(False, description="no path may enter it (plans route around it)")
    label: str | None = Field(None, max_length=200, examples=["patrol"], description="shown on the costmap image")
    expires_at: Moment | None = Field(None, examples=["2030-01-01T00:00:00Z"], description="ISO 8601 with a time "
                                      "zone: the zone stops counting then (it stays listed, inactive)")

    @field_validator("id")
    @classmethod
    def _path_id(cls, v: str | None, info: ValidationInfo) -> str | None:
        # A zone id is a path segment (DELETE /v1/costmaps/{id}/zones/{zone_id}): "." or ".." would be resolved
        # away by every URL normaliser, and the delete would reach the costmap itself. Zones stored before this
        # rule (".." was accepted then) still read back, context {"stored": True}; a PUT of the zone list drops them.
        if v is None or (info.context or {}).get("stored"):
            return v
        if re.fullmatch(PATH_ID_PATTERN, v) is None:
            raise ValueError("zone ids are 1 to 64 ASCII letters, digits, '.', '-' or '_', not dots alone "
                             "('.' and '..' are a URL's dot-segments)")
        return v

    @field_validator("center", "radius")
    @classmethod
    def _circle_only(cls, v: Any, info: ValidationInfo) -> Any:
        if v is not None and info.data.get("shape") == "polygon":
            raise ValueError(f"a polygon has no '{info.field_name}' (it has 'points')")
        return v

    @field_validator("points")
    @classmethod
    def _polygon_only(cls, v: list[tuple[float, float]] | None, info: ValidationInfo) -> Any:
        if v is None:
            return v
        if info.data.get("shape") == "circle":
            raise ValueError("a circle has no 'points' (it has 'center' and 'radius')")
        crossing = self_crossing(v)
        if crossing is not None:  # before the area: a symmetric bow-tie's signed area is 0 too
            raise ValueError(crossing.describe())
        if len(v) >= 3:
            twice_area = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(v, v[1:] + v[:1], strict=True))
            if abs(twice_area) < 1e-9:  # every vertex on one line: a zone that covers nothing
                raise ValueError("the polygon encloses no area (its vertices lie on one line)")
        return v

    @model_validator(mode="after")
    def _shape_fields(self) -> ZoneIn:
        if self.shape == "circle" and (self.center is None or self.radius is None):
            raise ValueError("a circle zone needs 'center' and 'radius'")
        if self.shape == "polygon" and (self.points is None or len(self.points) < 3):
            raise ValueError("a polygon zone needs 'points' with at least 3 vertices")
        return self


class Zone(ZoneIn):
    id: str = Field(examples=["patrol-north"], description="unique within the costmap")  # type: ignore[assignment]
    active: bool = Field(True, description="false once expired")


class ZoneInfo(Zone):
    """A zone as the service answers it, with its own ETag."""

    etag: str = Field(examples=['"zone-3b9f0c2a7d41e65f8a20"'], description="this zone's ETag: If-Match of its "
                      "DELETE takes it (not the costmap's, so that a delete that a URL normaliser sent elsewhere "
                      "never matches)")


class CostmapInfo(BaseModel):
    id: str = Field(examples=["prisoner_escape-default"], description="1 to 64 of A-Z a-z 0-9 . - _; "
                    "`<domain>-default` is the domain's default")
    domain: str = Field(examples=["prisoner_escape"], description="the world it covers")
    version: int = Field(description="increases with every change; If-Match takes the ETag", examples=[3])
    etag: str = Field(examples=['"prisoner_escape-default-v3"'], description="send it as If-Match to change "
                      "only this version (412 otherwise)")
    source: str = Field(examples=["obstacle-only default", "uploaded", "learned", "copy of prisoner_escape-default"],
                        description="where its grid came from")
    rows: int = Field(description="grid rows (row 0 is the map's north edge)")
    cols: int = Field(description="grid columns (column 0 is the west edge)")
    resolution: float = Field(description="cells per pixel", examples=[2.0])
    zones: list[ZoneInfo] = Field(description="its danger zones, expired ones included (`active` false)")
    updated_at: datetime = Field(description="UTC")
    default: bool = Field(False, description="the domain's default costmap (it cannot be deleted)")
    measure: str = Field("risk", examples=["hazard"], description="how plans read its grid: hazard (detected "
                         "steps per step; plans rank by expected detections) or risk (the paper's cost in [0, 1])")


class ZoneList(RequestModel):
    """The whole zone list: ``{"zones": [...]}``, or the bare list ``[...]``."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"zones": [
        {"shape": "circle", "center": [1000, 1600], "radius": 300, "cost": 0.8, "label": "patrol"}]}]})

    zones: list[ZoneIn] = Field(max_length=10_000, json_schema_extra={"maxItems": MAX_ZONES},
                                examples=[[{"shape": "circle", "center": [1000, 1600], "radius": 300}]],
                                description=f"at most {MAX_ZONES} (DRP_MAX_ZONES)")

    @model_validator(mode="before")
    @classmethod
    def _bare_list(cls, data: Any) -> Any:
        return {"zones": data} if isinstance(data, list) else data


class CostmapCopy(RequestModel):
    id: str | None = Field(None, pattern=PATH_ID_PATTERN, max_length=PATH_ID_MAX,
                           examples=["my-scratch"],
                           description="the copy's id (1 to 64 of A-Z a-z 0-9 . - _); default: "
                           "`<source id>-copy-<8 hex>`")
