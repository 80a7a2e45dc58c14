"""Service settings, from environment variables prefixed ``DRP_`` (e.g. ``DRP_API_KEY``, ``DRP_DATA_DIR``)."""

from __future__ import annotations

import re
from functools import cached_property
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MIN_API_KEY = 16  # characters of DRP_API_KEY


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DRP_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Field(Path("var"), description="where the SQLite store lives (relative to the working folder)")
    store_url: str | None = Field(None, description="postgresql://user:password@host:port/db: a PostgreSQL store "
                                  "that several replicas share, instead of the SQLite file in data_dir")
    store_pool_size: int = Field(4, ge=1, le=64, description="PostgreSQL connections per worker process")
    store_acquire_timeout_s: float = Field(1.0, gt=0, le=60, description="how long a store call waits for a "
                                           "PostgreSQL connection before the answer is a 503 with Retry-After")
    store_synchronous_commit: bool = Field(True, description="PostgreSQL only. false: a commit is acknowledged "
                                           "before its WAL is flushed to disk (as the SQLite store's "
                                           "synchronous=NORMAL): a crash of a replica still loses nothing, a "
                                           "crash of the database server or its machine may lose the last "
                                           "fraction of a second of writes; commits stop waiting for the disk")
    api_key: str | None = Field(None, description="when set, every write needs it in the X-API-Key header")
    domains: tuple[str, ...] = ("prisoner_escape", "narco_interdiction")
    bundles_dir: Path | None = Field(Path(__file__).resolve().parents[1] / "bundles",
                                     description="every fitted bundle (a folder with world.toml, from "
                                     "python -m models.fit) under it is served too; the shipped ones by default")
    default_samples: int = 30
    max_samples: int = 200
    max_hideouts: int = 12
    max_body_bytes: int = 8 * 1024 * 1024
    max_costmap_cells: int = 1_000_000
    max_zones: int = 100
    max_polygon_vertices: int = 64
    max_reports_per_call: int = Field(100, ge=1, description="played episodes one POST .../reports may carry")
    max_report_steps: int = Field(20_000, ge=1, description="steps one reported episode may hold")
    max_reports: int = Field(2_000, ge=1, description="reports one costmap keeps (delete some to add more)")
    max_evaluation_episodes: int = Field(1000, ge=1, description="episodes one evaluation of a plan may play")
    evaluation_batch: int = Field(100, ge=1, description="episodes an evaluation plays at once on the engine; its "
                                  "progress is stored after each batch")
    max_queued_evaluations: int = Field(8, ge=1, description="evaluations a worker plays or holds in its queue; "
                                        "past it a new one is refused with 429 and Retry-After")
    evaluation_stale_s: float = Field(60.0, gt=0, description="a running evaluation not updated for this long is "
                                      "taken over by the next worker asked for it (its own stopped)")
    max_world_cells: int = Field(36_000_000, ge=256, description="cells an uploaded world may have (6,000 x 6,000 "
                                 "by default): its check builds every layer of it in this worker's memory")
    max_running_fits: int = Field(1, ge=0, description="fits of uploaded worlds a worker runs at once (each takes "
                                  "fit_workers cores); past it a new one is refused with 429. 0: this worker runs "
                                  "none (its sweep takes none over either): run fits on another replica")
    fit_workers: int = Field(2, ge=1, le=256, description="processes (cores) a fit uses: models.fit --workers")
    fit_update_s: float = Field(2.0, gt=0, le=60, description="how often a running fit's progress is written to "
                                "its row")
    fit_stale_s: float = Field(20.0, gt=0, description="a running fit not updated for this long is taken over by "
                               "the next worker's sweep (its own stopped) and resumed")
    fit_sweep_s: float = Field(10.0, ge=0, description="how often a worker looks for fits to take over (0: never)")
    bundle_sync_s: float = Field(5.0, ge=0, description="how often a worker looks in the store for a newly "
                                 "published bundle to serve (0: at start only)")
    costmap_cache_mb: int = Field(256, ge=1, description="costmap grids kept in memory per worker, least recently "
                                  "used out first")
    plan_ttl_s: float = Field(7 * 86400, gt=0, description="plans are deleted this long after they were made")
    episode_ttl_s: float = Field(86400, gt=0, description="episodes are deleted this long after their last step")
    idempotency_ttl_s: float = Field(86400, gt=0, description="how long the answer to a write with an "
                                     "Idempotency-Key (or a step with expected_step) is kept for its retries")
    max_plans: int = Field(200_000, ge=1, description="the oldest plans beyond this many are deleted")
    max_episodes: int = Field(100_000, ge=1, description="the longest idle episodes beyond this many are deleted")
    retention_sweep_s: float = Field(60.0, gt=0, description="how often the retention rules run")
    store_page_check_s: float = Field(60.0, ge=0, description="how often /readyz reads every page of the SQLite "
                                      "store, in the background (probes answer from the latest result meanwhile); "
                                      "0: on every /readyz, before it answers")
    header_timeout_s: float = Field(10.0, gt=0, description="a connection must deliver a request's headers within "
                                    "this long of opening (or of its previous response), else it is closed")
    body_timeout_s: float = Field(10.0, gt=0, description="a request body may pause this long between chunks")
    body_deadline_s: float = Field(60.0, gt=0, description="a whole request body must arrive within this long "
                                   "after its headers")
    body_min_rate: float = Field(1024.0, ge=0, description="bytes per second a request body must average, after "
                                 "its first 5 s (0: no minimum)")
    keep_alive_s: float = Field(5.0, gt=0, description="an idle keep-alive connection is closed after this long")
    max_header_bytes: int = Field(16 * 1024, ge=1024, description="request line and headers together; past it 431")
    max_connections: int = Field(4096, ge=1, description="open connections per worker; past it 503 (the start "
                                 "raises the process's open-file limit to fit, up to its hard limit)")
    max_connections_per_client: int = Field(256, ge=0, description="open connections one client address may "
                                            "hold on a worker; past it 429 with Retry-After. 0: no cap (behind a "
                                            "proxy every connection is the proxy's: cap at the proxy instead, as "
                                            "deploy/haproxy.cfg does)")
    rate_limit: float = Field(2000.0, ge=0, description="requests a second one client address may make to a "
                              "worker (health probes excepted); past it 429 with Retry-After. 0: no limit")
    rate_burst: float = Field(4000.0, ge=1, description="requests a client may make at once before "
                              "DRP_RATE_LIMIT's pace applies")
    cors_origins: str = Field("", description="comma-separated origins (scheme://host[:port]) whose pages may "
                              "call the API from a browser: their writes are taken and every answer to them "
                              "carries CORS headers. Empty: none (a cross-origin write is a 403)")
    trust_forwarded_for: bool = Field(False, description="the client address is the last X-Forwarded-For entry "
                                      "(set it only behind a proxy that appends it, such as deploy/haproxy.cfg)")
    batching: bool = True
    plan_batch_size: int = 32
    plan_batch_wait_ms: float = Field(0.0, description="0: a batch is what arrived while the previous one ran")
    plan_batch_gather_ms: float = Field(5.0, description="after a plan batch, wait up to this long for the "
                                        "clients it answered to send their next plan (bigger batches under load; "
                                        "a lone client is not kept waiting)")
    step_batch_size: int = 256
    step_batch_wait_ms: float = Field(0.0, description="0: a batch is what one event-loop iteration read")
    step_batch_inline: bool | None = Field(None, description="run step batches (and the batched episode reads) "
                                           "on the event loop: an actor pass and a SQLite commit take tens of "
                                           "microseconds, less than two thread switches. Default: on for SQLite, "
                                           "off for PostgreSQL, whose round trips would stall the loop")
    episode_cache: int = Field(16_384, ge=0, description="episodes whose last state a process keeps, so that their "
                               "next step needs no read of the store (the step's compare-and-swap still checks it; "
                               "a stale copy is read again). 0: off")
    fast_lane: bool = Field(True, description="answer the step and plan routes ahead of FastAPI's stack "
                            "(service/fastlane.py); false routes them through FastAPI, for comparison")
    access_log: bool = Field(False, description="uvicorn's line per request (a few percent of the CPU at "
                             "thousands of steps/s; /metrics counts requests either way)")
    torch_threads: int = 1
    planner_precision: Literal["fp32", "bf16", "auto"] = Field(
        "auto", description="dtype of the diffusion denoiser's hidden products. bf16 passed the quality checks "
        "(benchmarks/precision_check.py) but pays only on CPUs that multiply it natively (AMX, AVX512-BF16): "
        "auto picks it there and fp32 elsewhere; GET /v1/domains/{name} shows the choice")
    workers: int = Field(1, ge=1, le=16, description="server processes sharing the port and the store; /metrics "
                         "then reports the worker that answers the scrape")

    @field_validator("api_key")
    @classmethod
    def _non_empty_key(cls, v: str | None) -> str | None:
        # An empty DRP_API_KEY would read as "no key" and silently open every write: refuse to start instead.
        if v is not None and not v.strip():
            raise ValueError("DRP_API_KEY is set but empty: unset it to serve without a key, or give a key")
        if v is not None and not v.isascii():
            raise ValueError("DRP_API_KEY must be ASCII (HTTP header values are compared as bytes)")
        if v is not None and v != v.strip():
            # HTTP strips a header value's surrounding spaces, so such a key could never match: every write a 403
            raise ValueError("DRP_API_KEY has spaces around it, which no X-API-Key header can carry: remove them")
        if v is not None and len(v) < MIN_API_KEY:
            raise ValueError(f"DRP_API_KEY is {len(v)} characters: give at least {MIN_API_KEY} (a guessable key "
                             "guards nothing; python -c 'import secrets; print(secrets.token_urlsafe(24))' makes "
                             "one)")
        return v

    @field_validator("store_url")
    @classmethod
    def _postgres_url(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            return None  # an empty DRP_STORE_URL (a compose file's unset variable) means the embedded store
        if v is not None and not v.startswith(("postgresql://", "postgres://")):
            raise ValueError("DRP_STORE_URL must be a postgresql:// URL (unset it for the embedded SQLite store)")
        return v

    @cached_property  # read on every request (service.cors, deps.check_same_origin): parsed once
    def allowed_origins(self) -> frozenset[str]:
        return frozenset(o.strip().rstrip("/").lower() for o in self.cors_origins.split(",") if o.strip())

    @field_validator("cors_origins")
    @classmethod
    def _origins(cls, v: str) -> str:
        for origin in (o.strip() for o in v.split(",") if o.strip()):
            if origin == "*" or not re.fullmatch(r"https?://[^/\s]+/?", origin):
                raise ValueError(f"DRP_CORS_ORIGINS: {origin!r} is not an origin such as https://app.example.com "
                                 "(a wildcard would let every page write)")
        return v

    @property
    def db_path(self) -> Path:
        return self.data_dir / "service.sqlite3"
