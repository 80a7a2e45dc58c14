"""Service settings, from environment variables prefixed ``DRP_`` (e.g. ``DRP_API_KEY``, ``DRP_DATA_DIR``)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DRP_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Field(Path("var"), description="where the SQLite store lives (relative to the working folder)")
    api_key: str | None = Field(None, description="when set, every write needs it in the X-API-Key header")
    domains: tuple[str, ...] = ("prisoner_escape", "narco_interdiction")
    default_samples: int = 30
    max_samples: int = 200
    max_hideouts: int = 12
    max_body_bytes: int = 8 * 1024 * 1024
    max_costmap_cells: int = 1_000_000
    max_zones: int = 100
    max_polygon_vertices: int = 64
    batching: bool = True
    plan_batch_size: int = 32
    plan_batch_wait_ms: float = Field(0.0, description="0: a batch is what arrived while the previous one ran")
    plan_batch_gather_ms: float = Field(5.0, description="after a plan batch, wait up to this long for the "
                                        "clients it answered to send their next plan (bigger batches under load; "
                                        "a lone client is not kept waiting)")
    step_batch_size: int = 256
    step_batch_wait_ms: float = Field(0.0, description="0: a batch is what one event-loop iteration read")
    step_batch_inline: bool = Field(True, description="run step batches on the event loop: an actor pass and "
                                    "its commit take tens of microseconds, less than two thread switches")
    fast_lane: bool = Field(True, description="answer the step and plan routes ahead of FastAPI's stack "
                            "(service/fastlane.py); false routes them through FastAPI, for comparison")
    access_log: bool = Field(False, description="uvicorn's line per request (a few percent of the CPU at "
                             "thousands of steps/s; /metrics counts requests either way)")
    torch_threads: int = 1
    workers: int = Field(1, ge=1, le=16, description="server processes sharing the port and the store; /metrics "
                         "then reports the worker that answers the scrape")

    @property
    def db_path(self) -> Path:
        return self.data_dir / "service.sqlite3"
