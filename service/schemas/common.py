from __future__ import annotations

from pydantic import BaseModel, Field

Point = tuple[float, float]


class ErrorBody(BaseModel):
    code: str = Field(examples=["off_map"], description="a stable machine-readable code")
    message: str = Field(examples=["start (9000, 10) lies outside the 2428 x 2428 map"],
                         description="what is wrong, for people")
    field: str | None = Field(None, examples=["start"], description="the request field at fault, dotted "
                              "(`hideouts.2`, `zones.0.radius`); null when no one field is")


class ErrorResponse(BaseModel):
    error: ErrorBody


class Health(BaseModel):
    status: str = Field(examples=["ok"], description="ok while the process answers")


class Ready(BaseModel):
    ready: bool = Field(description="false (with HTTP 503) when the store cannot be read")
    status: str = Field(examples=["ok"], description="ok, degraded (serving, but a shipped model is not served: "
                        "see problems) or unavailable")
    models: list[str] = Field(description="the served domains", examples=[["narco_interdiction", "prisoner_escape"]])
    store: str = Field(description="the store's kind: sqlite or postgresql (where it lives is in the log only)",
                       examples=["sqlite"])
    problems: list[str] = Field(default_factory=list, description="what is degraded or unavailable")


class ModelInfo(BaseModel):
    name: str = Field(examples=["prisoner_escape_diffusion"], description="the model's name")
    domain: str = Field(examples=["prisoner_escape"], description="the world it was trained for")
    kind: str = Field(examples=["diffusion"], description="diffusion, policy, hazard (the default "
                      "costmap, models.hazard) or costmap (the paper's)")
    version: str = Field(description="sha256 prefix of the weights", examples=["45c0569b0bc7"])
    sha256: str = Field(description="of the weights file")
    parameters: int = Field(description="trainable parameters")
    trained: bool = Field(description="false for labelled stand-ins that are not trained models")
    summary: dict = Field(default_factory=dict, description="training manifest summary (metrics, data, command)")
