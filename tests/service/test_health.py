"""/healthz, /readyz, /v1/models (``service.served_models``), /metrics (``service.telemetry``), the OpenAPI
document."""

from __future__ import annotations

import warnings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from models.costmap import costmap_path
from models.hazard import hazard_path
from models.trained_actor import actor_path

from .common import PLAN


def test_health_ready_models_metrics(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz").json()
    assert ready["ready"] and ready["models"] == ["harbour", "narco_interdiction", "prisoner_escape"]  # + bundles/
    models = client.get("/v1/models").json()
    diff = [m for m in models if m["kind"] == "diffusion"]
    assert {m["domain"] for m in diff} == {"prisoner_escape", "narco_interdiction", "harbour"}
    assert all(len(m["sha256"]) == 64 and m["parameters"] > 100_000 and m["trained"] for m in diff)
    policies = {m["name"]: m for m in models if m["kind"] == "policy"}
    for domain in ("prisoner_escape", "narco_interdiction"):
        for view in ("global", "local"):  # the shipped SAC low level (both views are in models/checkpoints/)
            assert actor_path(domain, view).exists()
            p = policies[f"{domain}_policy_{view}"]
            assert p["trained"] and len(p["sha256"]) == 64 and p["parameters"] > 70_000
            steps = p["summary"]["metrics"]  # a fine-tune counts its own steps and, in all, what it started from
            assert steps.get("total_env_steps", steps["env_steps"]) >= 4_000_000
        assert hazard_path(domain).exists() and costmap_path(domain).exists()  # both shipped: the hazard is default
        for kind in ("hazard", "costmap"):
            grid = next(m for m in models if m["kind"] == kind and m["domain"] == domain)
            assert grid["trained"] and len(grid["sha256"]) == 64
        assert client.get(f"/v1/costmaps/{domain}-default").json()["measure"] == "hazard"
        assert client.get(f"/v1/costmaps/{domain}-paper").json()["source"].startswith("learned")
    assert client.get("/readyz").json()["status"] == "ok"  # nothing shipped is damaged
    client.post("/v1/plan", json=PLAN)
    text = client.get("/metrics").text
    assert 'drp_requests_total{method="POST",route="/v1/plan",status="200"}' in text
    assert "drp_batch_size_bucket" in text and "drp_queue_depth" in text


def test_openapi_document_lists_every_route_with_examples(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    paths = set(doc["paths"])
    assert {"/v1/plan", "/v1/costmaps", "/v1/costmaps/{costmap_id}", "/v1/costmaps/{costmap_id}/zones",
            "/v1/costmaps/{costmap_id}/zones/{zone_id}", "/v1/costmaps/{costmap_id}/image.png", "/v1/episodes",
            "/v1/episodes/{episode_id}/step", "/v1/policy/act", "/v1/models", "/healthz", "/readyz",
            "/metrics", "/v1/domains", "/v1/domains/{name}", "/v1/domains/{name}/reload"} <= paths
    schemas = doc["components"]["schemas"]
    assert schemas["PlanRequest"].get("examples") and schemas["ZoneIn"].get("examples")
    assert "ErrorResponse" in schemas
