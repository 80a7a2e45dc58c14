"""POST /v1/plan (``service.planning``): the happy path, determinism, every refusal."""

from __future__ import annotations

import base64
import json
import warnings

import numpy as np
import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from .common import DEFAULT, PLAN, make_client


def test_plan_happy_path_and_determinism(client: TestClient) -> None:
    r = client.post("/v1/plan", json={**PLAN, "return_candidates": True, "num_samples": 30, "planner": "diffusion"})
    assert r.status_code == 200
    body = r.json()
    assert body["planner"] == "diffusion" and body["reason"] is None
    assert body["costmap_id"] == DEFAULT and body["costmap_version"] >= 1
    cands = body["candidates"]
    assert len(cands) == 30 and body["best"] == cands[0]
    costs = [c["cost"] for c in cands if c["valid"]]
    assert costs == sorted(costs)
    best = body["best"]
    assert best["waypoints"][0] == [2300.0, 2200.0] and best["waypoints"][-1] == PLAN["hideouts"][best["hideout_index"]]
    assert set(body["timings"]) == {"sample_ms", "score_ms", "total_ms", "batch_size", "classical_ms", "fallback_ms"}
    again = client.post("/v1/plan", json={**PLAN, "return_candidates": True, "num_samples": 30,
                                          "planner": "diffusion"}).json()
    assert again["best"] == best and again["plan_id"] != body["plan_id"]


@pytest.mark.parametrize(("change", "code", "field"), [
    ({"start": [9000, 10]}, "off_map", "start"),
    ({"start": [1600, 1800]}, "in_obstacle", "start"),
    ({"hideouts": [[323, 1623], [-5, 3]]}, "off_map", "hideouts.1"),
    ({"num_samples": 100_000}, "too_many_samples", "num_samples"),
    ({"num_samples": 0}, "invalid_request", "num_samples"),
    ({"hideouts": []}, "invalid_request", "hideouts"),
    ({"domain": "mars"}, "unknown_domain", "domain"),
    ({"costmap_id": "narco_interdiction-default"}, "costmap_domain", "costmap_id"),
    ({"start": [1, 2, 3]}, "invalid_request", "start"),
])
def test_plan_validation_errors(client: TestClient, change, code, field) -> None:
    r = client.post("/v1/plan", json={**PLAN, **change})
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["code"] == code and (err["field"] or "").startswith(field)


def test_unknown_costmap_is_404(client: TestClient) -> None:
    r = client.post("/v1/plan", json={**PLAN, "costmap_id": "nope"})
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
    assert client.get("/v1/nothing-here").json()["error"]["code"] == "not_found"
    wrong = client.get("/v1/plan")
    assert wrong.status_code == 405 and wrong.json()["error"]["code"] == "method_not_allowed"


def test_a_plan_without_seed_returns_the_seed_that_replays_it(client: TestClient) -> None:
    ask = {k: v for k, v in PLAN.items() if k != "seed"} | {"num_samples": 8, "planner": "diffusion",
                                                           "return_candidates": True}
    first, second = client.post("/v1/plan", json=ask).json(), client.post("/v1/plan", json=ask).json()
    assert first["seed"] != second["seed"]  # random without a seed (63 bits: equal by chance ~never)
    again = client.post("/v1/plan", json={**ask, "seed": first["seed"]}).json()
    assert again["seed"] == first["seed"]
    assert [c["waypoints"] for c in again["candidates"]] == [c["waypoints"] for c in first["candidates"]]
    assert [c["waypoints"] for c in second["candidates"]] != [c["waypoints"] for c in first["candidates"]]


def test_stored_plans_read_back_and_list_newest_first_by_page(tmp_path) -> None:
    with make_client(tmp_path) as c:
        made = [c.post("/v1/plan", json={**PLAN, "seed": s, "num_samples": 6}).json() for s in range(5)]
        world = c.get("/v1/domains/narco_interdiction").json()
        x0, x1, y0, y1 = world["spawn"]["box"]
        narco = c.post("/v1/plan", json={"domain": "narco_interdiction", "start": [(x0 + x1) / 2, (y0 + y1) / 2],
                                         "hideouts": world["hideouts"]["known"][:1], "num_samples": 4}).json()
        one = c.get(f"/v1/plans/{made[2]['plan_id']}").json()
        assert one["best"] == made[2]["best"] and one["seed"] == 2 and one["planner"] == made[2]["planner"]
        assert one["request"]["hideouts"] == PLAN["hideouts"] and one["costmap_id"] == DEFAULT
        assert np.allclose(one["candidate_paths"][0], made[2]["best"]["waypoints"], atol=0.01)  # kept to 0.01 cell
        assert c.get(f"/v1/plans/{'0' * 32}").status_code == 404
        bad = c.get("/v1/plans/not-an-id")
        assert bad.status_code == 422 and bad.json()["error"]["field"] == "plan_id"

        seen, cursor = [], None
        while True:
            page = c.get("/v1/plans", params={"domain": "prisoner_escape", "limit": 2,
                                              **({"cursor": cursor} if cursor else {})}).json()
            assert len(page["items"]) <= 2
            seen += [p["plan_id"] for p in page["items"]]
            cursor = page["next_cursor"]
            if cursor is None:
                break
        assert seen == [p["plan_id"] for p in reversed(made)]  # newest first, each once, narco's left out
        everything = c.get("/v1/plans", params={"limit": 100}).json()
        assert everything["items"][0]["plan_id"] == narco["plan_id"]
        assert len(everything["items"]) == 6 and everything["next_cursor"] is None
        for params, field in (({"cursor": "garbage!"}, "cursor"), ({"limit": 0}, "limit"),
                              ({"limit": 101}, "limit")):
            r = c.get("/v1/plans", params=params)
            assert r.status_code == 422 and r.json()["error"]["field"] == field


def _cursor(value: object) -> str:
    return base64.urlsafe_b64encode(json.dumps(value).encode()).decode().rstrip("=")


@pytest.mark.parametrize("listing", ["/v1/plans", "/v1/episodes"])
def test_a_crafted_cursor_or_domain_filter_is_a_422_that_names_it(client: TestClient, listing: str) -> None:
    # a lone surrogate could not be encoded for the store (a 500) and a NUL made PostgreSQL fail (a false 503)
    crafted = [_cursor(["\ud800", "x"]), _cursor(["\u0000", "0" * 32]), _cursor({"a": 1, "b": 2}),
               _cursor(["2026-12-18T00:00:00+00:00", "not-an-id"]), _cursor(["x", "0" * 32, "y"])]
    for cursor in crafted:
        r = client.get(listing, params={"cursor": cursor})
        assert (r.status_code, r.json()["error"]["field"]) == (422, "cursor"), cursor
    for domain in ("\x00", "a\x00b", "Prisoner", "x" * 64):
        r = client.get(listing, params={"domain": domain})
        assert (r.status_code, r.json()["error"]["field"]) == (422, "domain"), domain
    assert client.get(listing, params={"cursor": _cursor(["2026-12-18T00:00:00+00:00", "0" * 32])}).status_code == 200



def test_drawn_seeds_are_exact_in_every_json_client(client: TestClient) -> None:
    """At most 2**53 - 1 (a JavaScript number holds it exactly); a request's seed past it is a 422 naming it."""
    body = {k: v for k, v in PLAN.items() if k != "seed"}
    seeds = [client.post("/v1/plan", json={**body, "num_samples": 2}).json()["seed"] for _ in range(12)]
    assert all(0 <= s <= 2**53 - 1 for s in seeds) and len(set(seeds)) == 12
    r = client.post("/v1/plan", json={**PLAN, "seed": 2**53})
    assert r.status_code == 422 and r.json()["error"]["field"] == "seed"


@pytest.mark.parametrize("planner", ["diffusion", "classical"])
def test_a_plan_asked_in_metres_is_the_plan_in_cells_in_metres(client: TestClient, planner: str) -> None:
    cell = client.get("/v1/domains/prisoner_escape").json()["cell_size_m"]
    body = {**PLAN, "return_candidates": True, "num_samples": 8, "planner": planner}
    cells = client.post("/v1/plan", json=body).json()
    metres = client.post("/v1/plan", json={**body, "units": "m", "start": [v * cell for v in PLAN["start"]],
                                           "hideouts": [[v * cell for v in h] for h in PLAN["hideouts"]]}).json()
    assert (cells["units"], metres["units"]) == ("cells", "m")
    assert len(metres["candidates"]) == len(cells["candidates"])
    for m, c in zip(metres["candidates"], cells["candidates"], strict=True):
        assert np.allclose(m["waypoints"], np.asarray(c["waypoints"]) * cell)
        assert m["length"] == pytest.approx(c["length"] * cell)
        assert (m["cost"], m["valid"], m["hideout_index"]) == (c["cost"], c["valid"], c["hideout_index"])
    stored = client.get(f"/v1/plans/{metres['plan_id']}").json()
    assert stored["request"]["units"] == "cells" and stored["request"]["start"] == PLAN["start"]  # kept in cells
    r = client.post("/v1/plan", json={**body, "units": "m", "start": [1e9, 0]})
    assert r.status_code == 422 and r.json()["error"]["field"] == "start"
