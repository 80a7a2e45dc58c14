from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, model_validator

from .common import Point
from .types import Flag, ObservationValue, Seed, StrictPoint


class EpisodeCreate(BaseModel):
    domain: str = Field(examples=["prisoner_escape"])
    view: Literal["global", "local"] = "global"
    plan_id: str | None = None
    waypoints: list[StrictPoint] | None = None
    seed: Seed | None = Field(None, description="seeds the policy's stochastic actions (step k draws "
                             "its noise from (seed, k)), so an episode replays exactly; default: a random seed")
    deterministic: Flag = Field(False, description="act with the policy's mean instead of sampling")

    @model_validator(mode="after")
    def _one_path(self) -> EpisodeCreate:
        if (self.plan_id is None) == (self.waypoints is None):
            raise ValueError("give exactly one of 'plan_id' and 'waypoints'")
        return self


class EpisodePlanSwitch(BaseModel):
    plan_id: str = Field(description="the plan to follow from now on (typically one replanned with from_plan_id)")
    waypoint_index: int | None = Field(None, ge=1, strict=True, description="the new path's waypoint to head for "
                                       "(default 1, the first after its start)")


class Episode(BaseModel):
    episode_id: str
    domain: str
    view: str
    waypoints: list[Point]
    waypoint_index: int
    finished: bool
    policy: str
    steps: int
    seed: int = 0
    deterministic: bool = False
    path_version: int = Field(0, description="how many times the episode switched to another plan")


class StepRequest(BaseModel):
    observation: list[ObservationValue] = Field(description="the evader observation as the simulator defines it "
                                                "(no waypoint)")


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
    observations: list[list[ObservationValue]] = Field(min_length=1,
                                                       description="observations WITH the waypoint entries")
    seeds: list[Seed] | None = Field(None, description="per observation: its episode's seed; with ``steps`` the "
                                    "stochastic action of that episode's step (as served episodes draw it); "
                                    "without both, the deterministic action")
    steps: list[Seed] | None = Field(None, description="per observation: the step index within its episode")

    @model_validator(mode="after")
    def _noise(self) -> ActRequest:
        if (self.seeds is None) != (self.steps is None):
            raise ValueError("give both 'seeds' and 'steps' or neither")
        if self.seeds is not None and self.steps is not None:
            n = len(self.observations)
            if len(self.seeds) != n or len(self.steps) != n:
                raise ValueError(f"'seeds' and 'steps' must have one entry per observation ({n})")
        return self


class ActResponse(BaseModel):
    actions: list[Action]
    policy: str
