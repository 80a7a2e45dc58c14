from __future__ import annotations

from pydantic import BaseModel, Field

Point = tuple[float, float]


class ErrorBody(BaseModel):
    code: str = Field(examples=["off_map"])
    message: str = Field(examples=["start (9000, 10) lies outside the 2428 x 2428 map"])
    field: str | None = Field(None, examples=["start"])


class ErrorResponse(BaseModel):
    error: ErrorBody


class Health(BaseModel):
    status: str = Field(examples=["ok"])


class Ready(BaseModel):
    ready: bool = Field(description="false (with HTTP 503) when the store cannot be read")
    status: str = Field(examples=["ok"], description="ok, degraded (serving, but a shipped model is not served: "
                        "see problems) or unavailable")
    models: list[str]
    store: str
    problems: list[str] = Field(default_factory=list)


class ModelInfo(BaseModel):
    name: str = Field(examples=["prisoner_escape_diffusion"])
    domain: str
    kind: str = Field(examples=["diffusion"])
    version: str = Field(description="sha256 prefix of the weights", examples=["45c0569b0bc7"])
    sha256: str
    parameters: int
    trained: bool = Field(description="false for labelled stand-ins that are not trained models")
    summary: dict = Field(default_factory=dict, description="training manifest summary (metrics, data, command)")
