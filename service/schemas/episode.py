"""Served episodes (``/v1/episodes``) and stateless acting (``POST /v1/policy/act``)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from .common import ErrorBody, Point
from .types import HEX_ID_PATTERN, Flag, ObservationValue, RequestModel, Seed, StrictPoint

VIEW = ("global: the low level trained with every pursuer's position in its observation; local: only those it "
        "detects (the paper's two settings)")


# north of the mountain at (1600, 1800) by 260 cells: a path the service accepts (the tests post it)
EXAMPLE_WAYPOINTS = [[2300, 2200], [2125, 2165], [1950, 2130], [1775, 2095], [1600, 2060], [1345, 1973],
                     [1089, 1885], [834, 1798], [578, 1710], [323, 1623]]


class EpisodeCreate(RequestModel):
    # Whole bodies, as /docs shows them: the fields' own examples together would give both a plan and waypoints
    model_config = ConfigDict(json_schema_extra={"examples": [
        {"domain": "prisoner_escape", "plan_id": "3f2a9c0d4b5e6f708192a3b4c5d6e7f8", "seed": 7},
        {"domain": "prisoner_escape", "waypoints": EXAMPLE_WAYPOINTS, "seed": 7}]})

    domain: str = Field(examples=["prisoner_escape"], description="a served world (GET /v1/domains)")
    view: Literal["global", "local"] = Field("global", description=VIEW)
    plan_id: str | None = Field(None, pattern=HEX_ID_PATTERN, examples=["3f2a9c0d4b5e6f708192a3b4c5d6e7f8"],
                                description="follow this plan's chosen path (a plan of the same domain)")
    waypoints: list[StrictPoint] | None = Field(
        None, validate_default=True, examples=[EXAMPLE_WAYPOINTS],
        description="or follow these: exactly the domain's `num_waypoints` points (10 for the paper's worlds), "
        "start first and hideout last, in cells (x east, y north). Give exactly one of `plan_id` and `waypoints`")
    seed: Seed | None = Field(None, examples=[7], description="seeds the policy's stochastic actions (step k "
                              "draws its noise from (seed, k)), so an episode replays exactly; default: a random "
                              "seed, returned in the answer")
    deterministic: Flag = Field(False, description="act with the policy's mean instead of sampling")

    # A field validator, not a model one: its error names a field (a model validator's has no location)
    @field_validator("waypoints")
    @classmethod
    def _one_path(cls, waypoints: list | None, info: ValidationInfo) -> list | None:
        if "plan_id" in info.data and (info.data["plan_id"] is None) == (waypoints is None):
            raise ValueError("give exactly one of 'plan_id' and 'waypoints'")
        return waypoints


class EpisodePlanSwitch(RequestModel):
    plan_id: str = Field(pattern=HEX_ID_PATTERN, examples=["3f2a9c0d4b5e6f708192a3b4c5d6e7f8"],
                         description="the plan to follow from now on (typically one replanned with from_plan_id; "
                         "of the episode's domain)")
    waypoint_index: int | None = Field(None, ge=1, strict=True, examples=[1], description="the new path's waypoint "
                                       "to head for (default 1, the first after its start)")


class Episode(BaseModel):
    episode_id: str = Field(description="32 hex characters", examples=["9b1f2e3d4c5b6a798877665544332211"])
    domain: str = Field(examples=["prisoner_escape"], description="the world it plays in")
    view: str = Field(description=VIEW, examples=["global"])
    waypoints: list[Point] = Field(description="the path followed, in cells (x east, y north)")
    waypoint_index: int = Field(description="the waypoint headed for (1 after the start)", examples=[1])
    finished: bool = Field(description="the evader reached the path's last point (the hideout)")
    policy: str = Field(description="the served low-level policy's name", examples=["prisoner_escape_sac_global"])
    steps: int = Field(description="steps answered so far", examples=[0])
    seed: int = Field(0, description="the seed of the policy's noise", examples=[7])
    deterministic: bool = Field(False, description="whether it acts with the policy's mean")
    path_version: int = Field(0, description="how many times the episode switched to another plan")
    created_at: datetime | None = Field(None, description="when it was created (UTC)")


class EpisodeTrail(BaseModel):
    episode: Episode
    first_step: int = Field(description="the step of `positions[0]` (the request's `after` + 1)", examples=[0])
    positions: list[Point] = Field(description="where the evader was at each step from `first_step` on, read "
                                   "from the step's observation (cells, x east, y north)")


class EpisodePage(BaseModel):
    items: list[Episode] = Field(description="newest first")
    next_cursor: str | None = Field(description="pass as `cursor` for the next page; null on the last one")


class StepRequest(RequestModel):
    observation: list[ObservationValue] = Field(
        description="the evader's observation as the simulator defines it, without the waypoint entries: the "
        "blocks that GET /v1/domains/{name} lists under `observation` (time, hideouts, position, last action, "
        "pursuers, ...), in that order, each scaled into [-1, 1]",
        examples=[[0.0] * 25])
    expected_step: int | None = Field(None, ge=0, le=2**31, examples=[0],  # 0: a fresh episode (a copied 41 was a 409)
                                      description="the episode's step count before this step (the last answer's "
                                      "`step`): a repeat of a step that counted returns its stored answer, with no "
                                      "second step; a step count that is neither is a 409 `step_mismatch`")


class Action(BaseModel):
    speed: float = Field(description="cells per step, at most the evader's speed", examples=[15.0])
    heading: float = Field(description="radians, counter-clockwise from +x (east)", examples=[3.61])
    vector: tuple[float, float] = Field(description="the policy's 2-D output (norm <= 1): speed / max speed "
                                        "times (cos heading, sin heading)", examples=[[-0.88, -0.45]])


class StepResponse(BaseModel):
    action: Action
    waypoint_index: int = Field(description="the waypoint headed for after this step")
    finished: bool = Field(description="this observation shows the evader at the hideout")
    step: int = Field(description="steps answered so far, this one included")


class EpisodeStep(StepRequest):
    episode_id: str = Field(pattern=HEX_ID_PATTERN, examples=["9b1f2e3d4c5b6a798877665544332211"],
                            description="the served episode this observation belongs to")


class StepManyRequest(RequestModel):
    steps: list[EpisodeStep] = Field(min_length=1, description="one observation per episode (an episode listed "
                                     "twice: its second entry is a 409, as two concurrent steps are); at most "
                                     "DRP_STEP_BATCH_SIZE (256) per call")


class EpisodeStepResult(BaseModel):
    episode_id: str | None = Field(description="the entry's episode (null for a stream message that did not parse)")
    status: int = Field(description="what the entry alone would have answered: 200, or 404 (no such episode), "
                        "409 (stepped or ended meanwhile; this step did not count), 422 (a bad observation)",
                        examples=[200])
    step: StepResponse | None = Field(None, description="the step's answer when `status` is 200")
    error: ErrorBody | None = Field(None, description="why not, otherwise (`field` names the entry: "
                                    "`steps.3.observation`)")


class StepManyResponse(BaseModel):
    results: list[EpisodeStepResult] = Field(description="one per entry of `steps`, in order")


class ActRequest(RequestModel):
    domain: str = Field(examples=["prisoner_escape"], description="a served world (GET /v1/domains)")
    view: Literal["global", "local"] = Field("global", description=VIEW)
    observations: list[list[ObservationValue]] = Field(
        min_length=1, examples=[[[0.0] * 27]], description="observations WITH the waypoint entries (the "
        "simulator's full observation, `observation.size_with_waypoint` values); at most DRP_STEP_BATCH_SIZE (256) "
        "per call")
    seeds: list[Seed] | None = Field(None, examples=[[7]], description="per observation: its episode's seed; "
                                     "with ``steps`` the stochastic action of that episode's step (as served "
                                     "episodes draw it); without both, the deterministic action")
    steps: list[Seed] | None = Field(None, validate_default=True, examples=[[0]],
                                     description="per observation: the step index within its episode")

    @field_validator("steps")
    @classmethod
    def _noise(cls, steps: list | None, info: ValidationInfo) -> list | None:
        if "seeds" not in info.data or "observations" not in info.data:
            return steps  # those fields' own errors come first
        seeds = info.data["seeds"]
        if (seeds is None) != (steps is None):
            raise ValueError("give both 'seeds' and 'steps' or neither")
        n = len(info.data["observations"])
        if seeds is not None and steps is not None and (len(seeds) != n or len(steps) != n):
            raise ValueError(f"'seeds' and 'steps' must have one entry per observation ({n})")
        return steps


class ActResponse(BaseModel):
    actions: list[Action] = Field(description="one per observation, in order")
    policy: str = Field(description="the served policy that acted", examples=["prisoner_escape_sac_global"])
