"""``POST /v1/paths/score`` (``service.path_scores``): any path scored as plans are."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from models.checkpoint import CHECKPOINT_DIR
from models.hazard import load_hazard

from .common import DEFAULT, PLAN, make_client


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory):
    with make_client(tmp_path_factory.mktemp("paths"), domains=("prisoner_escape",), bundles_dir=None) as c:
        yield c


def test_a_planned_path_scores_what_the_plan_said(client: TestClient) -> None:
    plan = client.post("/v1/plan", json=PLAN).json()
    r = client.post("/v1/paths/score", json={"domain": "prisoner_escape", "waypoints": plan["best"]["waypoints"]})
    assert r.status_code == 200, r.text
    s = r.json()
    assert s["valid"] and s["violation"] is None and s["zones"] == []
    assert s["cost"] == pytest.approx(plan["best"]["cost"]) and s["length"] == pytest.approx(plan["best"]["length"])
    assert len(s["segment_costs"]) == 9 and sum(s["segment_costs"]) == pytest.approx(s["cost"])


def test_the_first_violation_and_the_zones_crossed(client: TestClient) -> None:
    through = {"domain": "prisoner_escape", "waypoints": [[2300, 2200], [1600, 1800], [323, 1623]]}  # the mountain
    v = client.post("/v1/paths/score", json=through).json()
    assert not v["valid"] and v["violation"]["kind"] == "obstacle" and v["violation"]["segment"] == 0
    assert np.hypot(v["violation"]["at"][0] - 1600, v["violation"]["at"][1] - 1800) <= 140.5
    zone = {"id": "patrol", "shape": "circle", "center": [1000, 1000], "radius": 100, "impassable": True}
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": [zone]}).status_code == 200
    across = {"domain": "prisoner_escape", "waypoints": [[2300, 1000], [1000, 1000], [200, 1000]]}
    s = client.post("/v1/paths/score", json=across).json()
    assert s["violation"]["kind"] == "impassable_zone" and s["violation"]["zone"] == "patrol"
    assert s["violation"]["segment"] == 0 and s["violation"]["at"][0] <= 1100
    (crossed,) = s["zones"]
    assert crossed["zone"] == "patrol" and crossed["impassable"] and 180 <= crossed["length"] <= 230  # ≈ 200
    off = client.post("/v1/paths/score", json={"domain": "prisoner_escape", "waypoints": [[100, 100], [-50, 100]]})
    assert off.json()["violation"]["kind"] == "off_map"
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}).status_code == 200


@pytest.mark.parametrize("body, field", [
    ({"domain": "prisoner_escape", "waypoints": [[1, 1]]}, "waypoints"),
    ({"domain": "prisoner_escape", "waypoints": [[1, 1], [2, "x"]]}, "waypoints"),
    ({"domain": "prisoner_escape", "waypoints": [[1, 1], [2, 2]], "costmap_id": "a b"}, "costmap_id"),
    ({"domain": "atlantis", "waypoints": [[1, 1], [2, 2]]}, "domain"),
    # the length overflowed to infinity, answered as a null length and cost
    ({"domain": "prisoner_escape", "waypoints": [[1, 1], [1e308, 1e308], [-1e308, -1e308]]}, "waypoints.1"),
])
def test_bad_requests_name_their_field(client: TestClient, body: dict, field: str) -> None:
    r = client.post("/v1/paths/score", json=body)
    assert r.status_code == 422 and r.json()["error"]["field"].startswith(field)


def test_expected_detections_come_from_the_hazard_and_only_where_its_calibration_holds(client: TestClient) -> None:
    """The served figure is the shipped hazard's reading of the path (``models.hazard``), quoted with the band of
    its calibration, and only where that calibration (measured on this build of the hazard) holds."""
    cal = json.loads((CHECKPOINT_DIR / "prisoner_escape_hazard_calibration.json").read_text())
    hazard, manifest = load_hazard("prisoner_escape")
    assert cal["hazard_sha256"] == manifest["sha256"]
    fit = cal["hazard"]["all"]
    assert fit["r2"] >= 0.6 and 0.8 <= fit["slope"] <= 1.25  # Prisoner's holds: its figure is served
    best = client.post("/v1/plan", json={**PLAN, "planner": "diffusion"}).json()["best"]
    want = float(hazard.expected_detections(np.array([best["waypoints"]]))[0][0])
    assert best["expected_detections"] == pytest.approx(want)
    band = cal["hazard"]["interval"]
    assert best["expected_detections_interval"] == pytest.approx([want * band["low"], want * band["high"]])
    scored = client.post("/v1/paths/score", json={"domain": "prisoner_escape", "waypoints": best["waypoints"]}).json()
    assert scored["expected_detections"] == pytest.approx(want) and scored["cost"] == pytest.approx(best["cost"])
    zone = {"id": "z", "shape": "circle", "center": [100, 100], "radius": 50, "cost": 0.5}  # zones: not calibrated
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": [zone]}).status_code == 200
    assert client.post("/v1/plan", json={**PLAN, "planner": "diffusion"}).json()["best"]["expected_detections"] is None
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}).status_code == 200
    paper = client.post("/v1/plan", json={**PLAN, "costmap_id": "prisoner_escape-paper"}).json()
    assert paper["measure"].startswith("risk") and paper["best"]["expected_detections"] is None
