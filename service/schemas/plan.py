from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from .common import Point
from .types import COSTMAP_ID_PATTERN, Count, Flag, Seed, StrictPoint


class PlanRequest(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "num_samples": 30, "seed": 0, "return_candidates": False}]})

    domain: str = Field(examples=["prisoner_escape"])
    start: StrictPoint
    hideouts: list[StrictPoint] | None = Field(None, min_length=1, description="required, except when replanning "
                                               "(`from_plan_id`): then the earlier plan's")
    num_samples: Count | None = Field(None, ge=1, description="default 30, capped by the server (DRP_MAX_SAMPLES)")
    costmap_id: str | None = Field(None, pattern=COSTMAP_ID_PATTERN,
                                   description="default: the domain's default costmap")
    seed: Seed | None = None
    return_candidates: Flag = False
    alternatives: Count | None = Field(None, ge=1, le=10, description="up to this many routes that really differ, "
                                       "best first: each keeps a mean distance of at least 5 % of the map's long "
                                       "side from every other (raw candidates are often a few cells apart)")
    best_per_hideout: Flag = Field(False, description="also the cheapest valid route to each hideout (null where "
                                   "none was valid), in the order of `hideouts`")
    from_plan_id: str | None = Field(None, pattern=r"^[0-9a-f]{32}$", description="replan: go on from `start` (the "
                                     "current position) against the latest version of that plan's costmap, to its "
                                     "hideouts unless `hideouts` is given; the answer scores the old path's rest "
                                     "too (`replanned_from`)")
    waypoint_index: Count | None = Field(None, ge=0, description="with `from_plan_id`: the waypoint of the old path "
                                         "being headed for (default: the one after the old waypoint nearest "
                                         "`start`)")
    planner: Literal["auto", "diffusion", "fallback"] = Field(
        "auto", description="auto: the diffusion planner inside its training distribution unless its best sample "
        "is much worse than the classical route, the classical planner otherwise; diffusion or fallback: that one "
        "alone (docs/planning.md)")



class Candidate(BaseModel):
    waypoints: list[Point]
    hideout_index: int
    cost: float | None = Field(description="costmap cost (sum along the densified path × length); null if invalid")
    length: float = Field(description="path length in cells")
    valid: bool
    expected_detections: float | None = Field(None, description="detected steps expected when the low level "
                                              "follows it (the learned costmap's calibration); null on other "
                                              "costmaps, with live zones, or for invalid paths")


class Timings(BaseModel):
    sample_ms: float
    score_ms: float
    total_ms: float
    batch_size: int = Field(description="requests that shared this diffusion pass")
    fallback_ms: float = Field(0.0, description="the classical planner's search (run for every plan: as the answer "
                               "or as the check on the sampled paths)")


class Replanned(BaseModel):
    plan_id: str = Field(description="the plan this one goes on from")
    costmap_version: int = Field(description="the costmap version that plan was made on")
    remaining: list[Point] = Field(description="the old path from `start` on: start, then its waypoints from "
                                   "`waypoint_index`")
    remaining_cost: float | None = Field(description="that rest's cost on the latest costmap (null if invalid)")
    remaining_length: float
    remaining_valid: bool = Field(description="whether the rest is still valid (zones added since may cut it)")


class PlanResponse(BaseModel):
    plan_id: str
    domain: str
    planner: Literal["diffusion", "fallback"] = Field(description="who answered: the diffusion planner, or the "
                                                      "classical planner on the same costmap (docs/planning.md)")
    reason: str | None = Field(None, description="with the fallback: why (the request lies outside the diffusion "
                               "planner's training distribution, or its best sample was much worse)")
    best: Candidate
    candidates: list[Candidate] | None = None
    alternatives: list[Candidate] | None = Field(None, description="with `alternatives`: routes that differ, best "
                                                 "first")
    best_per_hideout: list[Candidate | None] | None = Field(None, description="with `best_per_hideout`: one per "
                                                            "requested hideout")
    costmap_id: str
    costmap_version: int
    replanned_from: Replanned | None = None
    timings: Timings
