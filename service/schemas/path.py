"""``POST /v1/paths/score``: any path, scored the way plans are."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from .common import Point
from .types import PATH_ID_MAX, PATH_ID_PATTERN, RequestModel, StrictPoint


class PathScoreRequest(RequestModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "domain": "prisoner_escape", "waypoints": [[2300, 2200], [1400, 1300], [323, 1623]]}]})

    domain: str = Field(examples=["prisoner_escape"], description="a served world (GET /v1/domains)")
    costmap_id: str | None = Field(None, pattern=PATH_ID_PATTERN, max_length=PATH_ID_MAX,
                                   examples=["prisoner_escape-default"],
                                   description="default: the domain's default costmap")
    waypoints: list[StrictPoint] = Field(min_length=2, max_length=64, examples=[[[2300, 2200], [323, 1623]]],
                                         description="cells, x east and y north; "
                                         "straight segments between them, start first")


class Violation(BaseModel):
    kind: str = Field(examples=["obstacle"], description="off_map, obstacle (or land) or impassable_zone")
    segment: int = Field(description="index of the segment (waypoint k to k+1) where it happens")
    at: Point = Field(description="the first point of the path where it happens")
    zone: str | None = Field(None, description="the impassable zone's id")


class ZoneCrossing(BaseModel):
    zone: str = Field(description="the zone's id")
    impassable: bool = Field(description="whether the zone is impassable")
    length: float = Field(description="cells of the path inside the zone")


class PathScore(BaseModel):
    valid: bool = Field(description="on the map, clear of obstacles and of impassable zones")
    violation: Violation | None = Field(None, description="the first one along the path; null when valid")
    length: float = Field(description="cells")
    cost: float = Field(description="the objective plans are ranked by on this costmap (`measure`), zones "
                        "included: on a hazard, expected detections plus 0.01 per expected step; on a risk grid, "
                        "the paper's cost (its values' sum at 100 points times the length)")
    measure: str = Field("", description="the costmap's measure and its objective")
    expected_detections: float | None = Field(None, description="detected steps expected under the low level "
                                              "(the shipped hazard, where its calibration holds); null on other "
                                              "costmaps, with live zones, or for an invalid path")
    expected_detections_interval: tuple[float, float] | None = Field(
        None, description="with expected_detections: the 5 %-95 % band of held-out paths around their prediction")
    segment_costs: list[float] = Field(description="each segment's share of `cost` (its dense points' share of "
                                       "the objective); they add up to `cost`")
    zones: list[ZoneCrossing] = Field(description="the live zones the path enters, with the length inside each")
    costmap_id: str = Field(description="the costmap it was scored on")
    costmap_version: int = Field(description="that costmap's version")
