"""What ``GET /v1/domains`` says of each served world."""

from __future__ import annotations

from pydantic import BaseModel, Field

from .common import ModelInfo, Point

FRAME = ("cells; x grows east (first array axis), y grows north (second); origin at the south-west corner; "
         "a point (x, y) lies in cell (floor x, floor y); metres = cells x cell_size_m; rasters are images drawn "
         "north up (row 0 is the north edge); headings in radians, counter-clockwise from +x (east)")


class Extent(BaseModel):
    width: int = Field(examples=[2428], description="cells along x (east): points have 0 <= x <= width")
    height: int = Field(examples=[2428], description="cells along y (north): points have 0 <= y <= height")


class Disc(BaseModel):
    center: Point = Field(description="cells (x east, y north)")
    radius: float = Field(description="cells")


class Obstacles(BaseModel):
    circles: list[Disc] = Field(default_factory=list, description="impassable discs")
    polygons: list[list[Point]] = Field(default_factory=list, description="impassable polygons (cells)")
    mask: bool = Field(False, description="whether a raster mask adds obstacles")
    deflecting_circles: list[Disc] = Field(default_factory=list, description="the reference's mountain: movers "
                                           "slide around it (radius: where they start to)")
    obstacle_cells: int = Field(description="impassable cells in all (land included)")


class CameraInfo(BaseModel):
    position: Point = Field(description="cells")
    known: bool = Field(description="whether the evader observes this camera's position")


class Hideouts(BaseModel):
    known: list[Point] = Field(description="candidates the evader is told about (cells)")
    unknown: list[Point] = Field(description="candidates it is not told about (cells)")
    known_drawn: int = Field(description="known candidates drawn per episode")
    unknown_drawn: int = Field(description="unknown candidates drawn per episode")
    reach_radius: float = Field(description="cells from a hideout that count as reaching it")


class SpawnRegion(BaseModel):
    rect: tuple[int, int, int, int] = Field(description="[x0, y0, x1, y1], inclusive cells (a polygon's bounds): "
                                        "the world file's order")
    box: tuple[int, int, int, int] = Field(description="the same cells as [x0, x1, y0, y1], the first format's order "
                                       "(kept for clients written against it)")
    polygon: list[Point] | None = Field(None, description="the region's polygon (cells), when it is one")


class PursuerInfo(BaseModel):
    name: str = Field(examples=["helicopter"], description="its observation block's name too")
    speed: float = Field(description="cells per step")
    beta: float = Field(description="detection coefficient")
    crosses_obstacles: bool = Field(description="whether it moves over obstacles (a helicopter does)")


class ObservationBlock(BaseModel):
    name: str = Field(examples=["position"], description="time, known_cameras, hideout_<k> (known flag, dx, dy), "
                      "obstacle_<k>, position, last_action, one per pursuer (dx, dy, vx, vy), visibility, land_rays")
    size: int = Field(examples=[2], description="values in the block")


class ObservationInfo(BaseModel):
    blocks: list[ObservationBlock] = Field(description="the evader observation's blocks in order, as "
                                           "POST /v1/episodes/{id}/step takes it (no waypoint block)")
    size: int = Field(description="values in a step's observation", examples=[25])
    size_with_waypoint: int = Field(description="values in a POST /v1/policy/act observation (the waypoint's "
                                    "offset inserted before `visibility`)", examples=[27])
    scale: tuple[float, float] = Field(description="cells per unit of the scaled position entries (x, y): an "
                                       "observation holds position / scale")


class DomainInfo(BaseModel):
    name: str = Field(examples=["prisoner_escape"], description="what requests call it (`domain`)")
    description: str = Field(description="for people")
    source: str = Field(description="'built-in' (worlds/ with models/checkpoints) or the bundle's folder")
    extent: Extent = Field(description="the map's size in cells")
    cell_size_m: float = Field(description="metres per cell")
    step_s: float = Field(60.0, description="seconds of game time per step")
    frame: str = Field(FRAME, description="the coordinate conventions of every point in the API")
    horizon: int = Field(description="steps before an episode times out")
    evader_speed: float = Field(description="cells per step at full speed")
    num_waypoints: int = Field(description="waypoints per plan (start and hideout included); explicit episode "
                               "waypoints must be exactly this many", examples=[10])
    obstacles: Obstacles
    cameras: list[CameraInfo] = Field(description="the detection cameras")
    hideouts: Hideouts
    spawn: SpawnRegion = Field(description="where episodes start")
    pursuers: list[PursuerInfo] = Field(description="the searching team")
    observation: ObservationInfo | None = Field(None, description="the observation a served episode steps with")
    models_from: str | None = Field(None, description="the world whose planner and low level this one reuses")
    models: list[ModelInfo] = Field(description="what is trained and served for it, with versions")
