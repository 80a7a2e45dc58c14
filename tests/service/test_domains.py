"""/v1/domains (``service.served_models``, ``routers/domains``): the served worlds as a user sees them."""

from __future__ import annotations

import warnings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from .common import make_client


def test_the_paper_worlds_are_described_with_their_models(client: TestClient) -> None:
    listed = {d["name"]: d for d in client.get("/v1/domains").json()}
    assert {"prisoner_escape", "narco_interdiction"} <= set(listed)
    pe = client.get("/v1/domains/prisoner_escape").json()
    assert pe == listed["prisoner_escape"]
    assert pe["extent"] == {"width": 2428, "height": 2428} and pe["source"] == "built-in"
    assert pe["obstacles"]["deflecting_circles"] == [{"center": [1600.0, 1800.0], "radius": 140.0}]
    assert len(pe["cameras"]) == 49 and not any(c["known"] for c in pe["cameras"])
    assert pe["spawn"] == {"rect": [2078, 2078, 2427, 2427], "box": [2078, 2427, 2078, 2427], "polygon": None}
    assert [p["name"] for p in pe["pursuers"]] == ["helicopter", "search_party"]
    assert "south-west" in pe["frame"]
    versions = {m["name"]: m["version"] for m in pe["models"]}
    assert set(versions) == {"prisoner_escape_diffusion", "prisoner_escape_policy_global",
                             "prisoner_escape_policy_local", "prisoner_escape_hazard", "prisoner_escape_costmap"}
    assert all(len(v) == 12 for v in versions.values())
    narco = listed["narco_interdiction"]
    assert narco["obstacles"]["obstacle_cells"] > 1_000_000  # the land
    # the reference's plane is kept off land, as the boats are; only the first build's flies over it
    assert [p["crosses_obstacles"] for p in narco["pursuers"]] == [False, False, False]
    assert narco["cameras"] == []


def test_an_unknown_domain_is_a_404(client: TestClient) -> None:
    for r in (client.get("/v1/domains/atlantis"), client.post("/v1/domains/atlantis/reload")):
        assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"


def test_a_reload_needs_the_key_and_swaps_in_fresh_models(tmp_path) -> None:
    with make_client(tmp_path, domains=("prisoner_escape",), bundles_dir=None, api_key="test-key-0123456789") as c:
        assert c.post("/v1/domains/prisoner_escape/reload").status_code == 401
        assert c.post("/v1/domains/prisoner_escape/reload", headers={"X-API-Key": "no"}).status_code == 403
        before = c.app.state.services.served.domains["prisoner_escape"]
        r = c.post("/v1/domains/prisoner_escape/reload", headers={"X-API-Key": "test-key-0123456789"})
        assert r.status_code == 200
        after = c.app.state.services.served.domains["prisoner_escape"]
        assert after is not before and after.planner is not before.planner  # loaded again, not the same objects
        assert [m["version"] for m in r.json()["models"]] == \
            [m["version"] for m in c.get("/v1/domains/prisoner_escape").json()["models"]]  # the same files


def test_the_planner_precision_is_a_setting_and_is_shown(tmp_path, monkeypatch) -> None:
    """DRP_PLANNER_PRECISION: bf16 serves the rounded planner; auto follows the CPU (here told it has no bf16)."""
    monkeypatch.setattr("models.diffusion.planner.native_bf16", lambda: False)
    for setting, served in (("bf16", "bf16"), ("auto", "fp32")):
        with make_client(tmp_path / setting, planner_precision=setting, domains=("prisoner_escape",)) as c:
            info = c.get("/v1/domains/prisoner_escape").json()
            diffusion = next(m for m in info["models"] if m["kind"] == "diffusion")
            assert diffusion["summary"]["precision"] == served
            r = c.post("/v1/plan", json={"domain": "prisoner_escape", "start": [2300, 2200],
                                         "hideouts": [[323, 1623]], "num_samples": 8, "seed": 1})
            assert r.status_code == 200, r.text
