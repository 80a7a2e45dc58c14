"""Uploaded worlds (``/v1/worlds``) and their fits (``/v1/fits``)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from .types import Count, Real, RequestModel

FILE_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,62}\.(png|npy)$"
MAX_FILES = 8
Stage = Literal["check", "dataset", "diffusion", "sac", "costmap", "evaluate", "report"]  # models.fit's, in order
FitStatus = Literal["running", "done", "failed", "cancelled"]


class WorldUpload(RequestModel):
    """A world file and the rasters it names, as ``python -m models.fit`` reads them from a folder."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "world": 'name = "yard"\nextent = { width = 400, height = 300 }\nhorizon = 120\n...'}]})

    world: str = Field(min_length=1, max_length=4 << 20, description="the world file's TOML text "
                       "(docs/worlds.md); rasters it names by file name go in files")
    files: dict[Annotated[str, Field(pattern=FILE_NAME_PATTERN)], Annotated[str, Field(max_length=64 << 20)]] = \
        Field(default_factory=dict, max_length=MAX_FILES, description="file name -> base64 of its bytes (PNG or "
              ".npy), for the world file's visibility.file and obstacles.mask")


class WorldProblem(BaseModel):
    key: str = Field(description="the world file's key, e.g. hideouts.known[1]")
    line: int | None = Field(description="its line in the uploaded world file, where it has one")
    message: str


class World(BaseModel):
    """A stored world: its name, its version (the sha256 of the uploaded files) and what the file means."""

    name: str
    version: str = Field(description="sha256 of the world file and its rasters")
    created_at: str
    description: str
    extent: tuple[int, int] = Field(description="cells, width x height")
    cell_size_m: float
    summary: list[str] = Field(description="what the file was understood to mean (python -m sim check)")
    warnings: list[WorldProblem] = Field(description="what the file says in an old way (still read)")
    files: list[str] = Field(description="the stored files")


class FitPlan(RequestModel):
    """Fixed sizes of a fit's stages (each 0 or absent: chosen from the budget), as models.fit's flags."""

    paths: Annotated[Count, Field(ge=0, le=100_000)] = 0
    diffusion_minutes: Annotated[Real, Field(ge=0, le=1440)] = 0.0
    sac_steps: Annotated[Count, Field(ge=0, le=100_000_000)] = 0
    costmap_episodes: Annotated[Count, Field(ge=6, le=100_000)] = 600
    eval_episodes: Annotated[Count, Field(ge=1, le=10_000)] = 100
    num_envs: Annotated[Count, Field(ge=1, le=1024)] = 64


class FitRequest(RequestModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{"world": "valley", "budget_minutes": 45}]})

    world: str = Field(pattern=r"^[a-z][a-z0-9_]{1,62}$", description="a stored world (POST /v1/worlds)")
    version: str | None = Field(None, pattern=r"^[0-9a-f]{64}$", description="one of its versions (default: the "
                                "newest)")
    budget_minutes: Annotated[Real, Field(gt=0, le=7 * 1440)] = Field(45.0, description="wall-clock budget of the "
                                                                      "whole fit; each stage gets its share")
    stages: list[Stage] | None = Field(None, min_length=1, description="stages to run (default: all; they run in "
                                       "models.fit's order)")
    plan: FitPlan = Field(default_factory=FitPlan)


class FitProgress(BaseModel):
    stage: str | None = Field(description="the stage running now")
    stages_done: list[str]
    done: int | None = Field(description="the running step's progress, in its own unit")
    total: int | None
    unit: str | None = Field(description="what done and total count: path, step, episode, batch, ...")
    step: str | None = Field(description="what is being counted, e.g. 'RRT* valley'")
    eta_s: float | None = Field(description="seconds until the fit is done, from the budget's stage shares and the "
                                "running step's rate")
    log_tail: list[str] = Field(description="the last lines of the fit's log")


class Fit(BaseModel):
    fit_id: str
    world: str
    world_version: str
    status: FitStatus
    budget_minutes: float
    stages: list[str]
    created_at: str
    updated_at: str
    progress: FitProgress
    bundle_version: str | None = Field(description="the published bundle's version once done: GET /v1/domains/"
                                       "{world} serves it on every replica")
    error: str | None
