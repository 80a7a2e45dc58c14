"""Reports of played episodes against a hazard costmap (``/v1/costmaps/{id}/reports``)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .costmap import CostmapInfo
from .types import HEX_ID_PATTERN, PATH_ID_MAX, PATH_ID_PATTERN, Flag, RequestModel, StrictPoint


class ReportIn(RequestModel):
    """One played episode: either a trail (the evader's position at every step) or a served episode's id (its
    stored trail), and whether each step was detected."""

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"id": "run-17", "trail": [[2300, 2200], [2290, 2188], [2281, 2175]], "detected": [False, False, True]},
        {"id": "ep-4", "episode_id": "3f2a9c0d4b5e6f708192a3b4c5d6e7f8", "detected": [False, True]}]})

    id: str = Field(max_length=PATH_ID_MAX, pattern=PATH_ID_PATTERN, examples=["run-17"],
                    description="the report's id, unique within the costmap: a report sent again under the same id "
                    "is not counted twice")
    trail: list[StrictPoint] | None = Field(None, description="the evader's position (cells) at every step, "
                                            "first to last")
    episode_id: str | None = Field(None, pattern=HEX_ID_PATTERN, description="instead of a trail: a served "
                                   "episode, whose stored trail is used")
    detected: list[Flag] = Field(description="per step of the trail (the same length): was the evader detected")

    @model_validator(mode="after")
    def _one_source(self) -> ReportIn:
        if (self.trail is None) == (self.episode_id is None):
            raise ValueError("give a trail or an episode_id, not both and not neither")
        return self


class ReportsIn(RequestModel):
    reports: Annotated[list[ReportIn], Field(min_length=1)] = Field(description="at most DRP_MAX_REPORTS_PER_CALL "
                                                                     "(100) reports")


class ReportInfo(BaseModel):
    id: str = Field(description="the report's id")
    source: str = Field(description="trail, or episode:<episode id>")
    steps: int = Field(description="steps it counted")
    detections: int = Field(description="detected steps among them")
    pixels: int = Field(description="hazard pixels it added steps to")
    created_at: str = Field(description="when it was counted (UTC, ISO 8601)")


class ReportsAnswer(BaseModel):
    costmap: CostmapInfo = Field(description="the costmap after the reports (a new version when any counted)")
    added: list[str] = Field(description="ids counted now")
    already: list[str] = Field(description="ids counted before (sent again): nothing changed for them")
    reports: int = Field(description="reports the costmap holds now")


class ReportList(BaseModel):
    items: list[ReportInfo] = Field(description="oldest first")
    steps: int = Field(description="steps of every report together")
    detections: int = Field(description="detected steps of every report together")
