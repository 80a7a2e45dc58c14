"""Strict requests on every route with a body: an unknown field is a 422 that names it (a typo such as
``num_sample`` must not pass with the default in force), and a plan of another domain is refused wherever a plan
is referenced."""

from __future__ import annotations

import warnings

import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from .common import DEFAULT, PLAN, episode_path, make_client

ZONE = {"shape": "circle", "center": [1000, 1600], "radius": 300}


@pytest.mark.parametrize("fast_lane", [True, False])
def test_a_misspelt_plan_field_is_refused_in_both_lanes(tmp_path, fast_lane: bool) -> None:
    with make_client(tmp_path, fast_lane=fast_lane) as c:
        r = c.post("/v1/plan", json={**PLAN, "num_sample": 5})
        assert r.status_code == 422 and r.json()["error"]["field"] == "num_sample"
        assert "unknown field" in r.json()["error"]["message"]


def test_every_body_refuses_unknown_fields(client: TestClient) -> None:
    obs, path = episode_path()
    ep = client.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
    plan = client.post("/v1/plan", json={**PLAN, "num_samples": 4}).json()["plan_id"]
    cases = [
        ("post", "/v1/paths/score", {"domain": "prisoner_escape", "waypoints": path, "colour": 1}, "colour"),
        ("post", f"/v1/costmaps/{DEFAULT}/zones", {**ZONE, "radius_m": 3}, "radius_m"),
        ("put", f"/v1/costmaps/{DEFAULT}/zones", {"zones": [ZONE], "replace": True}, "replace"),
        ("put", f"/v1/costmaps/{DEFAULT}/zones", [{**ZONE, "colour": "red"}], "zones.0.colour"),
        ("post", "/v1/episodes", {"domain": "prisoner_escape", "waypoints": path, "sead": 3}, "sead"),
        ("post", f"/v1/episodes/{ep}/step", {"observation": obs, "obs": obs}, "obs"),
        ("put", f"/v1/episodes/{ep}/plan", {"plan_id": plan, "index": 2}, "index"),
        ("post", "/v1/policy/act", {"domain": "prisoner_escape", "observations": [[0.0] * 27], "seed": 1}, "seed"),
        ("post", f"/v1/costmaps/{DEFAULT}/copy", {"name": "x"}, "name"),
        ("put", "/v1/costmaps/strict?domain=prisoner_escape", {"grid": [[0.5]], "x": 1}, "x"),
    ]
    for method, url, body, field in cases:
        r = getattr(client, method)(url, json=body)
        assert (r.status_code, r.json()["error"]["field"]) == (422, field), (url, r.json())
    assert client.get(f"/v1/costmaps/{DEFAULT}").json()["zones"] == []  # nothing refused was written
    assert client.get("/v1/costmaps/strict").status_code == 404


def test_a_plan_of_another_domain_is_refused_wherever_it_is_referenced(tmp_path) -> None:
    _, path = episode_path()
    with make_client(tmp_path) as c:
        plan = c.post("/v1/plan", json={**PLAN, "num_samples": 4}).json()["plan_id"]
        narco = c.get("/v1/domains/narco_interdiction").json()
        x0, x1, y0, y1 = narco["spawn"]["box"]
        start = [(x0 + x1) / 2, (y0 + y1) / 2]
        ep = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
        answers = [
            c.post("/v1/episodes", json={"domain": "narco_interdiction", "plan_id": plan}),
            c.post("/v1/plan", json={"domain": "narco_interdiction", "start": start, "from_plan_id": plan}),
            c.get("/v1/costmaps/narco_interdiction-default/image.png", params={"plan_id": plan}),
        ]
        assert [(r.status_code, r.json()["error"]["code"]) for r in answers] == [(422, "plan_domain")] * 3
        assert [r.json()["error"]["field"] for r in answers] == ["plan_id", "from_plan_id", "plan_id"]
        nplan = c.post("/v1/plan", json={"domain": "narco_interdiction", "start": start,
                                         "hideouts": narco["hideouts"]["known"][:1], "num_samples": 4}).json()
        switch = c.put(f"/v1/episodes/{ep}/plan", json={"plan_id": nplan["plan_id"]})
        assert switch.status_code == 422 and switch.json()["error"]["code"] == "plan_domain"


@pytest.mark.parametrize("fast_lane", [True, False])
def test_a_compressed_body_is_a_415_in_both_lanes_and_on_every_route(tmp_path, fast_lane: bool) -> None:
    import gzip
    import json

    # the service never inflates a body: gzip used to read as JSON that is not valid (422 on the body)
    packed = {"content-type": "application/json", "content-encoding": "gzip"}
    with make_client(tmp_path, fast_lane=fast_lane) as c:
        for method, url, body in (("post", "/v1/plan", PLAN),
                                  ("post", f"/v1/costmaps/{DEFAULT}/zones", ZONE),
                                  ("put", "/v1/costmaps/packed?domain=prisoner_escape", [[0.5]])):
            r = getattr(c, method)(url, content=gzip.compress(json.dumps(body).encode()), headers=packed)
            assert (r.status_code, r.json()["error"]["field"]) == (415, "Content-Encoding"), url
        plain = c.post("/v1/plan", content=json.dumps(PLAN).encode(),
                       headers={"content-type": "application/json", "content-encoding": "identity"})
        assert plain.status_code == 200
        assert c.get(f"/v1/costmaps/{DEFAULT}").json()["zones"] == []


def test_rules_across_fields_and_unknown_plans_name_a_field(client: TestClient) -> None:
    # they were 422s and 404s with "field": null
    act = {"domain": "prisoner_escape", "observations": [[0.0] * 27, [0.0] * 27]}
    _, path = episode_path()
    cases = [
        (client.post("/v1/policy/act", json={**act, "seeds": [1, 2]}), 422, "steps"),
        (client.post("/v1/policy/act", json={**act, "seeds": [1], "steps": [0]}), 422, "steps"),
        (client.post("/v1/episodes", json={"domain": "prisoner_escape"}), 422, "waypoints"),
        (client.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": "0" * 32, "waypoints": path}),
         422, "waypoints"),
        (client.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": "0" * 32}), 404, "plan_id"),
    ]
    for r, status, field in cases:
        assert (r.status_code, r.json()["error"]["field"]) == (status, field), r.json()
    assert client.post("/v1/policy/act", json={**act, "seeds": [1, 2], "steps": [0, 0]}).status_code == 200
