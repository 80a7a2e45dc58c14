"""Rollouts of a stored plan on the server (``/v1/plans/{id}/evaluations``, ``/v1/evaluations/{id}``)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from .types import Count, Flag, Real, RequestModel, Seed, StrictPoint

# The request limits' defaults (``service.config.Settings`` sets the enforced ones: DRP_MAX_EVALUATION_EPISODES).
MAX_EVALUATION_EPISODES = 1000
FIRST_SEED = 1_000_001  # sim.bench's first seed: the same seeds give the same episodes there
WAIT_S = 10.0

EvaluationStatus = Literal["running", "done", "failed"]


class EvaluationRequest(RequestModel):
    """How to play the plan: how many episodes, from which seeds, with which view of the low level."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"episodes": 100}, {"episodes": 20,
                                                                                  "first_seed": 5, "wait_s": 0}]})

    episodes: Annotated[Count, Field(ge=1)] = Field(100, description="episodes to play (at most "
                                                    "DRP_MAX_EVALUATION_EPISODES, 1000 by default)")
    first_seed: Seed = Field(FIRST_SEED, description="episode k plays seed first_seed + k: its pursuers and its "
                             "luck (python -m sim.bench --plan plays the same episodes from the same seeds)")
    view: Literal["global", "local"] = Field("global", description="what the low level observes (as episodes)")
    horizon: Annotated[Count, Field(ge=1)] | None = Field(None, description="steps before an episode is cut off "
                                                          "(default and most: the domain's horizon)",
                                                          examples=[200])
    deterministic: Flag = Field(False, description="act with the policy's mean instead of sampling")
    wait_s: Annotated[Real, Field(ge=0, le=60)] = Field(WAIT_S, description="seconds to wait for the result "
                                                        "before answering 202 with the evaluation running (poll "
                                                        "its Location)")


class Interval(BaseModel):
    low: float = Field(description="lower end")
    high: float = Field(description="upper end")


class DetectionCount(BaseModel):
    detections: int = Field(description="a number of detected steps")
    episodes: int = Field(description="how many episodes had exactly that many")


class DetectionSpread(BaseModel):
    mean: float = Field(description="mean detected steps per episode")
    interval: Interval = Field(description="95 % confidence interval of the mean (normal approximation)")
    std: float = Field(description="standard deviation over the episodes")
    quantiles: dict[str, float] = Field(description="p5, p25, p50, p75, p95 of the episodes' detections")
    histogram: list[DetectionCount] = Field(description="how many episodes had each number of detected steps")


class StepSpread(BaseModel):
    episodes: int = Field(description="the episodes it is measured over")
    mean: float | None = Field(description="mean step (null over no episode)")
    p50: float | None = Field(description="median step")
    p90: float | None = Field(description="90th percentile step")


class EvaluatedEpisode(BaseModel):
    index: int = Field(description="its place in the evaluation (GET .../episodes/{index} replays it)")
    seed: int = Field(description="its seed: its pursuers and its luck")
    success: bool = Field(description="reached a hideout")
    detections: int = Field(description="detected steps (the final step's never counts, as in sim.bench)")
    steps: int = Field(description="steps it lasted")
    first_detection_step: int | None = Field(description="the step of its first detection (null: never seen)")
    hideout: int | None = Field(description="the plan's hideout it reached (0-based; null: none)")


class EvaluationSummary(BaseModel):
    episodes: int = Field(description="episodes played")
    success_rate: float = Field(description="share of the episodes that reached a hideout")
    success_interval: Interval = Field(description="95 % Wilson interval of the success rate")
    detections: DetectionSpread
    time_to_hideout: StepSpread = Field(description="steps to the hideout, over the episodes that reached one")
    first_detection: StepSpread = Field(description="the step of the first detection, over the episodes seen")
    never_detected: int = Field(description="episodes without a detection")
    expected_detections: float | None = Field(description="the plan's own prediction (its best candidate's "
                                              "expected_detections), for comparison")
    expected_detections_interval: tuple[float, float] | None = Field(None, description="the plan's band for "
                                                                      "its prediction (5-95 % of held-out paths)")


class Evaluation(BaseModel):
    evaluation_id: str = Field(description="32 hex characters: the same plan, costmap version, seeds, view, "
                               "horizon and low level give the same id, so a repeated request is answered from it")
    plan_id: str = Field(description="the plan played")
    domain: str = Field(description="its world")
    status: EvaluationStatus = Field(description="running, done, or failed (with `error`)")
    episodes: int = Field(description="episodes asked for")
    episodes_done: int = Field(description="episodes played so far")
    first_seed: int = Field(description="episode k plays seed first_seed + k")
    view: str = Field(description="what the low level observed")
    horizon: int = Field(description="steps before an episode was cut off")
    deterministic: bool = Field(description="whether the low level acted with its mean")
    policy: str = Field(description="the low level that played them")
    costmap_id: str = Field(description="the costmap the plan was ranked on")
    costmap_version: int = Field(description="its version then")
    start: StrictPoint = Field(description="the plan's start (cells): every episode starts there")
    hideouts: list[StrictPoint] = Field(description="every episode's hideouts (cells): the plan's, or where it "
                                        "named more than the world's episodes hold (3 in Prisoner), the path's "
                                        "own first and then the others in order")
    waypoints: list[StrictPoint] = Field(description="the path followed (cells): the plan's best")
    created_at: str = Field(description="when it was asked for (ISO 8601)")
    updated_at: str = Field(description="its last progress (ISO 8601)")
    elapsed_s: float = Field(description="seconds of play so far")
    error: str | None = Field(None, description="why it failed (status failed)")
    summary: EvaluationSummary | None = Field(None, description="when done")
    results: list[EvaluatedEpisode] | None = Field(None, description="when done: every episode")


class DetectionEvent(BaseModel):
    step: int = Field(description="the step it was counted at")
    pursuers: list[int] = Field(description="the pursuers that saw the evader at that step (0-based)")


class EvaluationTrail(BaseModel):
    evaluation_id: str = Field(description="the evaluation")
    index: int = Field(description="the episode's place in it")
    seed: int = Field(description="its seed")
    evader: list[StrictPoint] = Field(description="the evader's position (cells) at every step, the start first")
    pursuers: list[list[StrictPoint]] = Field(description="every pursuer's position at every step")
    radii: list[list[float]] = Field(description="every pursuer's detection radius (cells) at every step, as "
                                     "the simulator drew it from the evader's speed and the terrain (0: not "
                                     "looking)")
    detections_at: list[DetectionEvent] = Field(description="every detected step, with who saw the evader")
    waypoints: list[StrictPoint] = Field(description="the path followed (cells)")
    success: bool = Field(description="reached a hideout")
    detections: int = Field(description="detected steps")
    steps: int = Field(description="steps it lasted")
