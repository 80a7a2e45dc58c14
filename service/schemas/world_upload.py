"""Uploaded worlds (``/v1/worlds``) and their fits (``/v1/fits``)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from .types import Count, Real, RequestModel

FILE_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,62}\.(png|npy|geojson|json)$"
MAX_FILES = 8
Stage = Literal["check", "dataset", "diffusion", "sac", "costmap", "evaluate", "report"]  # models.fit's, in order
FitStatus = Literal["running", "done", "failed", "cancelled"]


# A whole world in metres: a 2 x 1.5 km yard split by a wall, two search parties and a drone (docs/worlds.md)
EXAMPLE_WORLD = """name = "yard"
units = "m"
cell_size_m = 5.0
extent = { width = 2000, height = 1500 }
horizon = "2 h"

[visibility]
kind = "uniform"
value = 0.6
regions = [{ rect = [1000, 0, 2000, 700], value = 0.3 }]

[obstacles]
polygons = [[[750, 0], [850, 0], [850, 1000], [750, 1000]]]

[cameras]
unknown = [[500, 750], [1250, 500]]

[hideouts]
known = [[1750, 200]]
unknown = [[1250, 300], [1800, 750]]
unknown_drawn = 1
reach_radius = "75 m"

[spawn]
rect = [50, 50, 300, 300]

[evader]
speed = "1.8 km/h"

[[pursuers]]
kind = "search_party"
count = 2
speed = "2.4 km/h"

[[pursuers]]
kind = "drone"
"""


class WorldUpload(RequestModel):
    """A world file and the rasters it names, as ``python -m models.fit`` reads them from a folder."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"world": EXAMPLE_WORLD}]})

    world: str = Field(min_length=1, max_length=4 << 20, description="the world file's TOML text "
                       "(docs/worlds.md); rasters it names by file name go in files", examples=[EXAMPLE_WORLD])
    files: dict[Annotated[str, Field(pattern=FILE_NAME_PATTERN)], Annotated[str, Field(max_length=64 << 20)]] = \
        Field(default_factory=dict, max_length=MAX_FILES, description="file name -> base64 of its bytes: the PNG "
              "or .npy rasters (visibility.file, obstacles.mask) and GeoJSON files (a table's geojson) the world "
              "file names",
              examples=[{"visibility.png": "iVBORw0KGgoAAAANSUhEUgAA..."}])


class WorldProblem(BaseModel):
    key: str = Field(description="the world file's key, e.g. hideouts.known[1]")
    line: int | None = Field(description="its line in the uploaded world file, where it has one")
    message: str = Field(description="what is wrong, in the file's own units")


class World(BaseModel):
    """A stored world: its name, its version (the sha256 of the uploaded files) and what the file means."""

    name: str = Field(description="the world file's name: the domain it is served as once fitted")
    version: str = Field(description="sha256 of the world file and its rasters")
    created_at: str = Field(description="when this version was first stored (ISO 8601)")
    description: str = Field(description="the world file's description")
    extent: tuple[int, int] = Field(description="cells, width x height")
    cell_size_m: float = Field(description="metres per cell")
    summary: list[str] = Field(description="what the file was understood to mean (python -m sim check)")
    warnings: list[WorldProblem] = Field(description="what the file says in an old way (still read)")
    files: list[str] = Field(description="the stored files")


class FitPlan(RequestModel):
    """Fixed sizes of a fit's stages (each 0 or absent: chosen from the budget), as models.fit's flags."""

    paths: Annotated[Count, Field(ge=0, le=100_000)] = Field(0, description="RRT* paths of the dataset")
    diffusion_minutes: Annotated[Real, Field(ge=0, le=1440)] = Field(0.0, description="the planner's training "
                                                                     "time cap")
    sac_steps: Annotated[Count, Field(ge=0, le=100_000_000)] = Field(0, description="SAC environment steps per "
                                                                      "view")
    costmap_episodes: Annotated[Count, Field(ge=6, le=100_000)] = Field(600, description="rollouts of the "
                                                                        "costmap and the hazard")
    eval_episodes: Annotated[Count, Field(ge=1, le=10_000)] = Field(100, description="held-out episodes per "
                                                                    "method and view")
    num_envs: Annotated[Count, Field(ge=1, le=1024)] = Field(64, description="SAC's parallel environments")


class FitRequest(RequestModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{"world": "valley", "budget_minutes": 45}]})

    world: str = Field(pattern=r"^[a-z][a-z0-9_]{1,62}$", description="a stored world (POST /v1/worlds)",
                       examples=["valley"])
    version: str | None = Field(None, pattern=r"^[0-9a-f]{64}$", description="one of its versions (default: the "
                                "newest)", examples=["8c8e8fddd17fa06db41229dc6260490664daf6e88fa014a0d83058cb1e"
                                                     "4b0d67"])
    budget_minutes: Annotated[Real, Field(gt=0, le=7 * 1440)] = Field(45.0, description="wall-clock budget of the "
                                                                      "whole fit; each stage gets its share")
    stages: list[Stage] | None = Field(None, min_length=1, description="stages to run (default: all; they run in "
                                       "models.fit's order)", examples=[["check", "dataset"]])
    plan: FitPlan = Field(default_factory=FitPlan, description="fixed stage sizes (default: from the budget)")


class FitProgress(BaseModel):
    stage: str | None = Field(description="the stage running now")
    stages_done: list[str] = Field(description="the stages finished (or found up to date), in order")
    done: int | None = Field(description="the running step's progress, in its own unit")
    total: int | None = Field(description="the running step's size, in the same unit")
    unit: str | None = Field(description="what done and total count: path, step, episode, batch, ...")
    step: str | None = Field(description="what is being counted, e.g. 'RRT* valley'")
    eta_s: float | None = Field(description="seconds until the fit is done, from the budget's stage shares and the "
                                "running step's rate")
    log_tail: list[str] = Field(description="the last lines of the fit's log")


class Fit(BaseModel):
    fit_id: str = Field(description="32 hex characters: a digest of the world version and the settings")
    world: str = Field(description="the world fitted")
    world_version: str = Field(description="the stored version of it")
    status: FitStatus = Field(description="running, done, failed, or cancelled")
    budget_minutes: float = Field(description="the fit's wall-clock budget")
    stages: list[str] = Field(description="the stages it runs, in order")
    created_at: str = Field(description="when it was started (ISO 8601)")
    updated_at: str = Field(description="its worker's last update")
    progress: FitProgress = Field(description="where it stands")
    bundle_version: str | None = Field(description="the published bundle's version once done: GET /v1/domains/"
                                       "{world} serves it on every replica")
    error: str | None = Field(description="why it failed")
