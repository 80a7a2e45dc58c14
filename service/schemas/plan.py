"""``POST /v1/plan`` and ``GET /v1/plans``: what a plan request says, and what a plan is."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from .common import Point
from .types import (
    DEFAULT_SAMPLES,
    HEX_ID_PATTERN,
    MAX_HIDEOUTS,
    MAX_SAMPLES,
    PATH_ID_MAX,
    PATH_ID_PATTERN,
    Count,
    Flag,
    RequestModel,
    Seed,
    StrictPoint,
)

POINT = "cells: x east, y north, origin at the map's south-west corner (GET /v1/domains gives the extent)"


class PlanRequest(RequestModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "num_samples": 30, "seed": 0, "return_candidates": False}]})

    domain: str = Field(examples=["prisoner_escape"], description="a served world (GET /v1/domains)")
    start: StrictPoint = Field(description=f"where the path starts, in {POINT}", examples=[[2300, 2200]])
    hideouts: Annotated[list[StrictPoint], Field(min_length=1, json_schema_extra={"maxItems": MAX_HIDEOUTS})] | None = (
        Field(None, examples=[[[323, 1623], [909, 510]]],
        description=f"the candidate goals, in {POINT}; the plan ends at one of them. At most {MAX_HIDEOUTS} (the "
        "server's DRP_MAX_HIDEOUTS). Required, except when replanning (`from_plan_id`): then the earlier plan's"))
    num_samples: Annotated[Count, Field(ge=1, json_schema_extra={"maximum": MAX_SAMPLES})] | None = Field(
        None, examples=[30],
        description=f"diffusion paths to sample, spread over the hideouts; default {DEFAULT_SAMPLES}, at most "
        f"{MAX_SAMPLES} (DRP_DEFAULT_SAMPLES, DRP_MAX_SAMPLES)")
    costmap_id: str | None = Field(None, pattern=PATH_ID_PATTERN, max_length=PATH_ID_MAX,
                                   examples=["prisoner_escape-default"],
                                   description="the costmap that rates the paths; default: the domain's default "
                                   "costmap (`<domain>-default`), or the earlier plan's when replanning")
    seed: Seed | None = Field(None, examples=[0], description="seeds the sampling, so the same request gives the "
                              "same paths. Without it the sampling is random; the answer's `seed` says which seed "
                              "was used, to replay it")
    units: Literal["cells", "m"] = Field("cells", description="the unit of `start` and `hideouts`, and of every "
                                         "point and length of the answer: cells (the default) or metres (cells x "
                                         "the domain's cell_size_m, from the map's south-west corner)")
    return_candidates: Flag = Field(False, description="also return every sampled path, ranked")
    alternatives: Count | None = Field(None, ge=1, le=10, examples=[3], description="up to this many routes that "
                                       "really differ, best first: each keeps a mean distance of at least 5 % of "
                                       "the map's long side from every other (raw candidates are often a few cells "
                                       "apart)")
    best_per_hideout: Flag = Field(False, description="also the cheapest valid route to each hideout (null where "
                                   "none was valid), in the order of `hideouts`")
    from_plan_id: str | None = Field(None, pattern=HEX_ID_PATTERN, examples=["3f2a9c0d4b5e6f708192a3b4c5d6e7f8"],
                                     description="replan: go on from `start` (the current position) against the "
                                     "latest version of that plan's costmap, to its hideouts unless `hideouts` is "
                                     "given; the answer scores the old path's rest too (`replanned_from`). The plan "
                                     "must belong to the same domain")
    waypoint_index: Count | None = Field(None, ge=0, examples=[4], description="with `from_plan_id`: the waypoint "
                                         "of the old path being headed for (default: the one after the old "
                                         "waypoint nearest `start`)")
    planner: Literal["auto", "diffusion", "classical", "fallback"] = Field(
        "auto", description="auto: the diffusion planner's samples and the classical planner's routes ranked "
        "together by the costmap's objective, the cheapest valid one wins (outside the diffusion planner's training "
        "distribution only the classical planner is asked); diffusion or classical: that one alone. `fallback` is "
        "the old name of `classical`, still accepted (docs/planning.md)")


class Candidate(BaseModel):
    waypoints: list[Point] = Field(description=f"the path's waypoints in {POINT}: the start first, the hideout "
                                   "last (the domain's `num_waypoints` of them); straight segments between them",
                                   examples=[[[2300, 2200], [1900, 2000], [323, 1623]]])
    hideout_index: int = Field(description="which of the request's `hideouts` the path ends at (0-based)",
                               examples=[0])
    cost: float | None = Field(description="the objective the plan was ranked by (the answer's `measure`): on a "
                               "hazard costmap, expected detections plus 0.01 per expected step; on a risk costmap, "
                               "the paper's cost: the sum of its values (0 to 1) at the path's 100 evenly spaced "
                               "points, times its length in cells. Lower is better; null if invalid",
                               examples=[14.2])
    length: float = Field(description="path length in cells", examples=[2093.4])
    valid: bool = Field(description="on the map, clear of obstacles and of impassable zones")
    planner: Literal["diffusion", "classical"] = Field("diffusion", description="which planner drew the path")
    expected_detections: float | None = Field(None, description="detected steps expected when the low level "
                                              "follows it: the shipped hazard's reading, served where its "
                                              "calibration on held-out paths holds (R² ≥ 0.6, slope 0.8-1.25); "
                                              "null on other costmaps, with live zones, or for invalid paths",
                                              examples=[3.2])
    expected_detections_interval: tuple[float, float] | None = Field(
        None, description="with expected_detections: the band 5 % to 95 % of held-out paths' mean detections fell "
        "in, relative to their prediction (models.hazard_calibration)", examples=[[1.1, 4.6]])


class Timings(BaseModel):
    sample_ms: float = Field(description="milliseconds of the diffusion pass (shared by the batch)")
    score_ms: float = Field(description="milliseconds of scoring the paths on the costmap")
    total_ms: float = Field(description="milliseconds from the request's arrival to its answer")
    batch_size: int = Field(description="requests that shared this diffusion pass")
    classical_ms: float = Field(0.0, description="milliseconds of the classical planner's search (0 when it was "
                                "not asked)")
    fallback_ms: float = Field(0.0, description="the same as classical_ms: its old name, kept for older clients",
                               deprecated=True)


class Replanned(BaseModel):
    plan_id: str = Field(description="the plan this one goes on from")
    costmap_version: int = Field(description="the costmap version that plan was made on")
    remaining: list[Point] = Field(description="the old path from `start` on: start, then its waypoints from "
                                   "`waypoint_index` (cells)")
    remaining_cost: float | None = Field(description="that rest's cost on the latest costmap (null if invalid)")
    remaining_length: float = Field(description="cells")
    remaining_valid: bool = Field(description="whether the rest is still valid (zones added since may cut it)")


class PlanResponse(BaseModel):
    plan_id: str = Field(description="32 hex characters: start an episode with it (POST /v1/episodes), read it "
                         "back (GET /v1/plans/{plan_id}) or draw it (GET /v1/costmaps/{id}/image.png?plan_id=)",
                         examples=["3f2a9c0d4b5e6f708192a3b4c5d6e7f8"])
    domain: str = Field(examples=["prisoner_escape"], description="the world it was planned on")
    planner: Literal["diffusion", "classical"] = Field(description="who drew the best path: the diffusion planner "
                                                       "or the classical planner (docs/planning.md)")
    reason: str | None = Field(None, description="when the classical planner answered: why (asked for, outside "
                               "the diffusion planner's training distribution, no valid sample, or cheaper)")
    measure: str = Field("", description="what ranked the paths: the costmap's measure and its objective",
                         examples=["hazard: expected detections + 0.01 per expected step (0.0795 steps per cell)"])
    seed: int = Field(description="the seed the sampling used: the request's, or the one drawn for it; send it "
                      "back as `seed` to get the same paths", examples=[0])
    best: Candidate = Field(description="the cheapest valid path")
    candidates: list[Candidate] | None = Field(None, description="with `return_candidates`: every path, ranked")
    alternatives: list[Candidate] | None = Field(None, description="with `alternatives`: routes that differ, best "
                                                 "first")
    best_per_hideout: list[Candidate | None] | None = Field(None, description="with `best_per_hideout`: one per "
                                                            "requested hideout")
    costmap_id: str = Field(description="the costmap the paths were scored on", examples=["prisoner_escape-default"])
    costmap_version: int = Field(description="its version at the time (it increases with every change)",
                                 examples=[1])
    replanned_from: Replanned | None = Field(None, description="when replanning: the old path's rest, scored on "
                                             "the latest costmap")
    timings: Timings
    units: Literal["cells", "m"] = Field("cells", description="the unit of every point and length above (the "
                                         "request's `units`)")

    def in_metres(self, cell_size_m: float) -> PlanResponse:
        """This answer with every point and length in metres (a copy; the stored plan stays in cells)."""
        def moved(c: Candidate | None) -> Candidate | None:
            if c is None:
                return None
            return c.model_copy(update={"waypoints": [(x * cell_size_m, y * cell_size_m) for x, y in c.waypoints],
                                        "length": c.length * cell_size_m})

        rest = self.replanned_from
        if rest is not None:
            rest = rest.model_copy(update={"remaining": [(x * cell_size_m, y * cell_size_m) for x, y in rest.remaining],
                                           "remaining_length": rest.remaining_length * cell_size_m})
        return self.model_copy(update={
            "best": moved(self.best), "units": "m", "replanned_from": rest,
            "candidates": None if self.candidates is None else [moved(c) for c in self.candidates],
            "alternatives": None if self.alternatives is None else [moved(c) for c in self.alternatives],
            "best_per_hideout": None if self.best_per_hideout is None else [moved(c) for c in self.best_per_hideout]})


class Plan(BaseModel):
    """A stored plan, as ``GET /v1/plans/{plan_id}`` returns it (plans are kept for DRP_PLAN_TTL_S, 7 days by
    default)."""

    plan_id: str = Field(examples=["3f2a9c0d4b5e6f708192a3b4c5d6e7f8"], description="32 hex characters")
    domain: str = Field(examples=["prisoner_escape"], description="the world it was planned on")
    created_at: datetime | None = Field(description="when it was made (UTC)")
    planner: Literal["diffusion", "classical"] = Field(description="who drew the best path")
    reason: str | None = Field(None, description="when the classical planner answered: why")
    seed: int | None = Field(description="the seed the sampling used (null for plans stored before seeds were kept)")
    request: PlanRequest = Field(description="the request as it was answered (its hideouts filled in when "
                                 "replanning)")
    costmap_id: str = Field(description="the costmap the paths were scored on")
    costmap_version: int = Field(description="its version at the time")
    best: Candidate = Field(description="the path chosen")
    candidate_paths: list[list[Point]] = Field(default_factory=list, description="the best-ranked sampled (or "
                                               "classical) paths' waypoints, up to 16, best first: what the "
                                               "costmap image draws")


class PlanPage(BaseModel):
    items: list[Plan] = Field(description="newest first")
    next_cursor: str | None = Field(description="pass as `cursor` for the next page; null on the last one")
