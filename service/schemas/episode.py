from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, model_validator

from .common import Point


class EpisodeCreate(BaseModel):
    domain: str = Field(examples=["prisoner_escape"])
    view: Literal["global", "local"] = "global"
    plan_id: str | None = None
    waypoints: list[Point] | None = None

    @model_validator(mode="after")
    def _one_path(self) -> EpisodeCreate:
        if (self.plan_id is None) == (self.waypoints is None):
            raise ValueError("give exactly one of 'plan_id' and 'waypoints'")
        return self


class Episode(BaseModel):
    episode_id: str
    domain: str
    view: str
    waypoints: list[Point]
    waypoint_index: int
    finished: bool
    policy: str
    steps: int


class StepRequest(BaseModel):
    observation: list[float] = Field(description="the evader observation as the simulator defines it (no waypoint)")


class Action(BaseModel):
    speed: float
    heading: float
    vector: tuple[float, float] = Field(description="the policy's 2-D output (norm <= 1)")


class StepResponse(BaseModel):
    action: Action
    waypoint_index: int
    finished: bool
    step: int


class ActRequest(BaseModel):
    domain: str
    view: Literal["global", "local"] = "global"
    observations: list[list[float]] = Field(min_length=1, description="observations WITH the waypoint entries")


class ActResponse(BaseModel):
    actions: list[Action]
    policy: str
