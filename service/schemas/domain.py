"""What ``GET /v1/domains`` says of each served world."""

from __future__ import annotations

from pydantic import BaseModel, Field

from .common import ModelInfo, Point

FRAME = ("cells; x grows east (first array axis), y grows north (second); origin at the south-west corner; "
         "a point (x, y) lies in cell (floor x, floor y); metres = cells x cell_size_m; rasters are images drawn "
         "north up (row 0 is the north edge)")


class Extent(BaseModel):
    width: int = Field(examples=[2428], description="cells along x (east)")
    height: int = Field(examples=[2428], description="cells along y (north)")


class Disc(BaseModel):
    center: Point
    radius: float


class Obstacles(BaseModel):
    circles: list[Disc] = Field(default_factory=list, description="impassable discs")
    polygons: list[list[Point]] = Field(default_factory=list, description="impassable polygons")
    mask: bool = Field(False, description="whether a raster mask adds obstacles")
    deflecting_circles: list[Disc] = Field(default_factory=list, description="the reference's mountain: movers "
                                           "slide around it (radius: where they start to)")
    obstacle_cells: int = Field(description="impassable cells in all (land included)")


class CameraInfo(BaseModel):
    position: Point
    known: bool = Field(description="whether the evader observes this camera's position")


class Hideouts(BaseModel):
    known: list[Point]
    unknown: list[Point]
    known_drawn: int = Field(description="known candidates drawn per episode")
    unknown_drawn: int
    reach_radius: float


class SpawnRegion(BaseModel):
    box: tuple[int, int, int, int] = Field(description="[x0, x1, y0, y1], inclusive cells (a polygon's bounds)")
    polygon: list[Point] | None = None


class PursuerInfo(BaseModel):
    name: str
    speed: float
    beta: float = Field(description="detection coefficient")
    crosses_obstacles: bool


class DomainInfo(BaseModel):
    name: str = Field(examples=["prisoner_escape"])
    description: str
    source: str = Field(description="'built-in' (worlds/ with models/checkpoints) or the bundle's folder")
    extent: Extent
    cell_size_m: float
    frame: str = Field(FRAME)
    horizon: int = Field(description="steps before an episode times out")
    evader_speed: float
    num_waypoints: int = Field(description="waypoints per plan (start and hideout included)")
    obstacles: Obstacles
    cameras: list[CameraInfo]
    hideouts: Hideouts
    spawn: SpawnRegion
    pursuers: list[PursuerInfo]
    models_from: str | None = Field(None, description="the world whose planner and low level this one reuses")
    models: list[ModelInfo] = Field(description="what is trained and served for it, with versions")
