"""Writes that happen once: an Idempotency-Key on every creating or advancing POST, a step's expected_step, both
lanes (the fast lane and FastAPI's routes answer alike: tests/service/test_service_input.py)."""

from __future__ import annotations

import warnings

import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from .common import DEFAULT, PLAN, episode_path


def keyed(key: str) -> dict[str, str]:
    return {"Idempotency-Key": key}


def plans_stored(client: TestClient) -> int:
    return len(client.get("/v1/plans", params={"limit": 100}).json()["items"])


def test_a_plan_retried_with_its_key_is_stored_once_and_answered_alike(client: TestClient) -> None:
    before = plans_stored(client)
    first = client.post("/v1/plan", json=PLAN, headers=keyed("plan-a"))
    again = client.post("/v1/plan", json=PLAN, headers=keyed("plan-a"))
    assert first.status_code == again.status_code == 200
    assert again.content == first.content and again.headers["idempotency-replayed"] == "true"
    assert "idempotency-replayed" not in first.headers
    assert plans_stored(client) == before + 1
    other = client.post("/v1/plan", json={**PLAN, "seed": 1}, headers=keyed("plan-a"))  # another body, same key
    assert other.status_code == 422 and other.json()["error"] == {
        "code": "idempotency_key_reused", "field": "Idempotency-Key", "message": other.json()["error"]["message"]}
    assert client.post("/v1/plan", json=PLAN, headers=keyed("plan-b")).json()["plan_id"] != first.json()["plan_id"]
    assert plans_stored(client) == before + 2


@pytest.mark.parametrize("key", [b"", b"a" * 256, b"with space", "é".encode()])
def test_a_malformed_key_is_refused_naming_the_header(client: TestClient, key: bytes) -> None:
    r = client.post("/v1/plan", json=PLAN, headers={b"Idempotency-Key": key})
    assert r.status_code == 422 and r.json()["error"]["field"] == "Idempotency-Key"


def test_an_episode_created_twice_with_one_key_is_one_episode(client: TestClient) -> None:
    _, path = episode_path()
    body = {"domain": "prisoner_escape", "waypoints": path, "seed": 3}
    first = client.post("/v1/episodes", json=body, headers=keyed("episode-a"))
    again = client.post("/v1/episodes", json=body, headers=keyed("episode-a"))
    assert first.status_code == again.status_code == 201 and first.content == again.content
    assert again.headers["location"] == first.headers["location"] == f"/v1/episodes/{first.json()['episode_id']}"
    ids = [e["episode_id"] for e in client.get("/v1/episodes", params={"limit": 100}).json()["items"]]
    assert ids.count(first.json()["episode_id"]) == 1


def test_a_step_retried_with_its_key_counts_once(client: TestClient) -> None:
    obs, path = episode_path()
    eid = client.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
    first = client.post(f"/v1/episodes/{eid}/step", json={"observation": obs}, headers=keyed("step-1"))
    again = client.post(f"/v1/episodes/{eid}/step", json={"observation": obs}, headers=keyed("step-1"))
    assert first.status_code == again.status_code == 200 and first.content == again.content
    assert first.json()["step"] == 1 and client.get(f"/v1/episodes/{eid}").json()["steps"] == 1
    assert client.post(f"/v1/episodes/{eid}/step", json={"observation": obs}, headers=keyed("step-2")).json()[
        "step"] == 2


def test_expected_step_replays_a_step_that_counted_and_refuses_one_that_cannot(client: TestClient) -> None:
    obs, path = episode_path()
    eid = client.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
    url = f"/v1/episodes/{eid}/step"
    first = client.post(url, json={"observation": obs, "expected_step": 0})
    again = client.post(url, json={"observation": obs, "expected_step": 0})  # the answer was lost: sent again
    assert first.status_code == again.status_code == 200 and first.json() == again.json()
    assert client.get(f"/v1/episodes/{eid}").json()["steps"] == 1
    ahead = client.post(url, json={"observation": obs, "expected_step": 5})
    assert ahead.status_code == 409 and ahead.json()["error"]["code"] == "step_mismatch"
    assert ahead.json()["error"]["field"] == "expected_step"
    changed = [*obs[:-1], obs[-1] * 0.5 + 0.1]  # step 0 again, with another observation: not the same step
    assert client.post(url, json={"observation": changed, "expected_step": 0}).status_code == 409
    assert client.post(url, json={"observation": obs, "expected_step": 1}).json()["step"] == 2
    assert client.get(f"/v1/episodes/{eid}").json()["steps"] == 2


def test_a_batch_retried_with_its_key_steps_each_episode_once(client: TestClient) -> None:
    obs, path = episode_path()
    eids = [client.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
            for _ in range(3)]
    body = {"steps": [{"episode_id": e, "observation": obs} for e in eids]}
    first = client.post("/v1/episodes/step", json=body, headers=keyed("batch-1"))
    again = client.post("/v1/episodes/step", json=body, headers=keyed("batch-1"))
    assert first.json() == again.json() and [r["status"] for r in first.json()["results"]] == [200] * 3
    assert [client.get(f"/v1/episodes/{e}").json()["steps"] for e in eids] == [1, 1, 1]
    # entries with their expected_step: one already taken (replayed), one new
    mixed = {"steps": [{"episode_id": eids[0], "observation": obs, "expected_step": 1},
                       {"episode_id": eids[0], "observation": obs, "expected_step": 1}]}
    out = client.post("/v1/episodes/step", json=mixed).json()["results"]
    assert [r["status"] for r in out] in ([200, 200], [200, 409])
    assert client.get(f"/v1/episodes/{eids[0]}").json()["steps"] == 2


def test_a_zone_and_a_copy_retried_with_their_keys_happen_once(client: TestClient) -> None:
    zone = {"shape": "circle", "center": [900, 900], "radius": 40}
    url = f"/v1/costmaps/{DEFAULT}/zones"
    first = client.post(url, json=zone, headers=keyed("zone-1"))
    again = client.post(url, json=zone, headers=keyed("zone-1"))
    assert first.status_code == again.status_code == 201 and first.content == again.content
    assert again.headers["location"] == first.headers["location"] and again.headers["etag"] == first.headers["etag"]
    assert len(client.get(f"/v1/costmaps/{DEFAULT}").json()["zones"]) == 1
    copied = client.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "once-copy"}, headers=keyed("copy-1"))
    recopied = client.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "once-copy"}, headers=keyed("copy-1"))
    assert copied.status_code == recopied.status_code == 201 and copied.content == recopied.content
    assert client.post(f"/v1/costmaps/{DEFAULT}/copy", json={"id": "once-copy"}).status_code == 409  # no key
    assert client.delete("/v1/costmaps/once-copy").status_code == 204
    assert client.put(f"/v1/costmaps/{DEFAULT}/zones", json={"zones": []}).status_code == 200
