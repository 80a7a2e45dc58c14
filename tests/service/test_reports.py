"""``/v1/costmaps/{id}/reports`` (``service.reports``): played episodes move the hazard's counts, a repeat changes
nothing, a delete undoes exactly what the report added, and bad reports get a 422 that names the field."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

import sim
from models.hazard import load_hazard

from .common import DEFAULT, PLAN, make_client

# A trail across the middle of the map, seen on every other step of its second half
TRAIL = [[1200.0 + 10 * k, 1000.0] for k in range(60)]
SEEN = [k >= 30 and k % 2 == 0 for k in range(60)]


def grid_of(client: TestClient, cid: str) -> np.ndarray:
    return client.app.state.services.costmaps.get(cid).grid.copy()  # type: ignore[attr-defined]


def test_reports_move_the_counts_a_repeat_changes_nothing_and_a_delete_undoes_them(client: TestClient) -> None:
    hazard, _ = load_hazard("prisoner_escape")
    before = grid_of(client, DEFAULT)
    np.testing.assert_array_equal(before, hazard.rate)  # the default is the shipped hazard
    version = client.get(f"/v1/costmaps/{DEFAULT}").json()["version"]
    line = {"domain": "prisoner_escape", "waypoints": [TRAIL[0], TRAIL[-1]]}
    cost_before = client.post("/v1/paths/score", json=line).json()["cost"]

    r = client.post(f"/v1/costmaps/{DEFAULT}/reports", json={"reports": [{"id": "run-1", "trail": TRAIL,
                                                                           "detected": SEEN}]})
    assert r.status_code == 200, r.json()
    body = r.json()
    assert body["added"] == ["run-1"] and body["already"] == [] and body["reports"] == 1
    assert body["costmap"]["version"] == version + 1 and r.headers["etag"] == body["costmap"]["etag"]
    after = grid_of(client, DEFAULT)
    # where the trail was seen the rate rises, where it ran unseen it falls; elsewhere near nothing moves
    seen_px = (hazard.rate.shape[0] - 1 - 1000 // 10, (1200 + 10 * 40) // 10)
    unseen_px = (hazard.rate.shape[0] - 1 - 1000 // 10, (1200 + 10 * 5) // 10)
    assert after[seen_px] > before[seen_px] and after[unseen_px] < before[unseen_px]
    # far west of the trail only the map-wide rate, towards which rarely seen pixels are pooled, moved: a little
    assert np.abs(after - before)[:, :100].max() < 1e-4 < after[seen_px] - before[seen_px]
    assert client.post("/v1/paths/score", json=line).json()["cost"] != cost_before
    listed = client.get(f"/v1/costmaps/{DEFAULT}/reports").json()
    assert [i["id"] for i in listed["items"]] == ["run-1"] and listed["steps"] == 60 and listed["detections"] == 15

    again = client.post(f"/v1/costmaps/{DEFAULT}/reports", json={"reports": [{"id": "run-1", "trail": TRAIL,
                                                                               "detected": SEEN}]}).json()
    assert again["added"] == [] and again["already"] == ["run-1"] and again["costmap"]["version"] == version + 1
    np.testing.assert_array_equal(grid_of(client, DEFAULT), after)  # counted once

    gone = client.delete(f"/v1/costmaps/{DEFAULT}/reports/run-1")
    assert gone.status_code == 200 and gone.json()["version"] == version + 2
    np.testing.assert_array_equal(grid_of(client, DEFAULT), before)  # exactly the shipped hazard again
    assert client.post("/v1/paths/score", json=line).json()["cost"] == cost_before
    assert client.get(f"/v1/costmaps/{DEFAULT}/reports").json()["items"] == []
    assert client.delete(f"/v1/costmaps/{DEFAULT}/reports/run-1").status_code == 404


def test_a_served_episodes_stored_trail_is_reported_and_a_copy_keeps_the_reports(tmp_path) -> None:
    env = sim.make("prisoner_escape")
    obs, info = env.reset(seed=1_000_001)
    with make_client(tmp_path) as c:
        plan = c.post("/v1/plan", json={**PLAN, "start": info["evader_position"].tolist(), "seed": 1}).json()
        eid = c.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan["plan_id"]}).json()[
            "episode_id"]
        for _ in range(5):
            assert c.post(f"/v1/episodes/{eid}/step", json={"observation": obs.tolist()}).status_code == 200
        short = c.post(f"/v1/costmaps/{DEFAULT}/reports", json={"reports": [
            {"id": "ep", "episode_id": eid, "detected": [True] * 4}]})
        assert short.status_code == 422 and short.json()["error"]["field"] == "reports.0.detected"
        r = c.post(f"/v1/costmaps/{DEFAULT}/reports", json={"reports": [
            {"id": "ep", "episode_id": eid, "detected": [True] * 5}]})
        assert r.status_code == 200, r.json()
        item = c.get(f"/v1/costmaps/{DEFAULT}/reports").json()["items"][0]
        assert item["source"] == f"episode:{eid}" and item["steps"] == 5 and item["detections"] == 5
        copy = c.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "mine"}).json()
        assert copy["measure"] == "hazard"
        assert [i["id"] for i in c.get("/v1/costmaps/mine/reports").json()["items"]] == ["ep"]
        np.testing.assert_array_equal(grid_of(c, "mine"), grid_of(c, DEFAULT))
        assert c.delete("/v1/costmaps/mine/reports/ep").status_code == 200  # the copy's own: the default keeps it
        hazard, _ = load_hazard("prisoner_escape")
        np.testing.assert_array_equal(grid_of(c, "mine"), hazard.rate)
        assert len(c.get(f"/v1/costmaps/{DEFAULT}/reports").json()["items"]) == 1


@pytest.mark.parametrize(("body", "status", "field"), [
    ({"reports": [{"id": "a", "trail": [[5, 5], [99999, 5]], "detected": [False, True]}]}, 422, "reports.0.trail.1"),
    ({"reports": [{"id": "a", "trail": [[5, 5], [6, 5]], "detected": [True]}]}, 422, "reports.0.detected"),
    ({"reports": [{"id": "a", "trail": [[5, 5]], "detected": [True]},
                  {"id": "a", "trail": [[5, 5]], "detected": [True]}]}, 422, "reports.1.id"),
    ({"reports": [{"id": "a", "trail": [[5, 5]], "episode_id": "0" * 32, "detected": [True]}]}, 422, "reports.0"),
    ({"reports": [{"id": "a", "episode_id": "0" * 32, "detected": [True]}]}, 404, "reports.0.episode_id"),
    ({"reports": [{"id": "a", "trail": [[5, 5]], "detected": [1]}]}, 422, "reports.0.detected.0"),
    ({"reports": [{"id": "a/b", "trail": [[5, 5]], "detected": [True]}]}, 422, "reports.0.id"),
    ({"reports": [{"id": f"r{k}", "trail": [[5, 5]], "detected": [True]} for k in range(101)]}, 422, "reports"),
    ({"reports": [{"id": "a", "trail": [[5, 5]] * 20_001, "detected": [True] * 20_001}]}, 422, "reports.0.trail"),
    ({"reports": []}, 422, "reports"),
])
def test_a_bad_report_is_refused_naming_its_field_and_counts_nothing(client: TestClient, body: dict, status: int,
                                                                     field: str) -> None:
    version = client.get(f"/v1/costmaps/{DEFAULT}").json()["version"]
    r = client.post(f"/v1/costmaps/{DEFAULT}/reports", json=body)
    assert r.status_code == status, r.json()
    assert r.json()["error"]["field"] == field
    assert client.get(f"/v1/costmaps/{DEFAULT}").json()["version"] == version


def test_non_finite_positions_and_costmaps_that_are_no_hazard_are_refused(client: TestClient) -> None:
    nan = client.post(f"/v1/costmaps/{DEFAULT}/reports", content=b'{"reports": [{"id": "a", "trail": [[NaN, 5]], '
                      b'"detected": [true]}]}', headers={"content-type": "application/json"})
    assert nan.status_code == 422 and nan.json()["error"]["field"].startswith("reports.0.trail.0")
    paper = client.post("/v1/costmaps/prisoner_escape-paper/reports",
                        json={"reports": [{"id": "a", "trail": [[5, 5]], "detected": [True]}]})
    assert paper.status_code == 409 and paper.json()["error"]["code"] == "not_a_hazard"
    missing = client.post("/v1/costmaps/nowhere/reports",
                          json={"reports": [{"id": "a", "trail": [[5, 5]], "detected": [True]}]})
    assert missing.status_code == 404
    stale = client.post(f"/v1/costmaps/{DEFAULT}/reports", headers={"if-match": '"prisoner_escape-default-v0"'},
                        json={"reports": [{"id": "a", "trail": [[5, 5]], "detected": [True]}]})
    assert stale.status_code == 412
    assert client.get(f"/v1/costmaps/{DEFAULT}/reports").json()["items"] == []
