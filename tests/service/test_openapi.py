"""The OpenAPI document as a product: every field described, limits and statuses declared, the API key as a
security scheme, media types, and /docs and /redoc that need no outside host."""

from __future__ import annotations

import json
import re
import warnings
from typing import Any

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

READS = ("/v1/paths/score",)  # a POST that writes nothing: no key needed
REQUESTS = ("PlanRequest", "PathScoreRequest", "ZoneIn", "ZoneList", "EpisodeCreate", "EpisodePlanSwitch",
            "StepRequest", "ActRequest", "CostmapCopy", "EvaluationRequest", "WorldUpload", "FitRequest", "FitPlan")


def _properties(schemas: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    return [(name, field, prop) for name, schema in schemas.items()
            for field, prop in schema.get("properties", {}).items()]


def test_every_field_is_described_and_every_request_field_has_an_example(client: TestClient) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    undocumented = [f"{n}.{f}" for n, f, p in _properties(schemas)
                    if not p.get("description") and "$ref" not in p and n not in ("HTTPValidationError",
                                                                                   "ValidationError")]
    assert undocumented == []
    flags_and_choices = ("boolean",)
    no_example = [f"{n}.{f}" for n, f, p in _properties(schemas) if n in REQUESTS and not p.get("examples")
                  and p.get("type") not in flags_and_choices and "enum" not in p and "default" not in p
                  and "$ref" not in p]
    assert no_example == []


def test_limits_are_schema_constraints_with_integer_bounds(client: TestClient) -> None:
    doc = client.get("/openapi.json")
    assert "e+18" not in doc.text  # the seed bound is written as an integer, not as 9.223372036854776e+18
    schemas = doc.json()["components"]["schemas"]
    plan = schemas["PlanRequest"]["properties"]
    array = next(s for s in plan["hideouts"]["anyOf"] if s.get("type") == "array")
    assert array["maxItems"] == 12 and array["minItems"] == 1  # on the array itself, where generators read it
    count = next(s for s in plan["num_samples"]["anyOf"] if s.get("type") == "integer")
    assert count["maximum"] == 200 and isinstance(count["maximum"], int)
    seed = next(s for s in plan["seed"]["anyOf"] if s.get("type") == "integer")
    assert seed["maximum"] == 2**53 - 1 and isinstance(seed["minimum"], int)  # exact in every JSON client
    assert "200" in plan["num_samples"]["description"]
    assert schemas["ZoneList"]["properties"]["zones"]["maxItems"] == 100
    points = next(s for s in schemas["ZoneIn"]["properties"]["points"]["anyOf"] if s.get("type") == "array")
    assert points["maxItems"] == 64
    assert schemas["Plan"]["properties"]["request"] == {"$ref": "#/components/schemas/PlanRequest",
                                                          **{k: v for k, v in schemas["Plan"]["properties"][
                                                              "request"].items() if k != "$ref"}}


def test_every_route_declares_its_statuses_media_types_and_the_key(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    assert doc["components"]["securitySchemes"]["ApiKey"] == {
        "type": "apiKey", "in": "header", "name": "X-API-Key",
        "description": doc["components"]["securitySchemes"]["ApiKey"]["description"]}
    paths = doc["paths"]
    plan = paths["/v1/plan"]["post"]
    assert {"400", "401", "403", "404", "413", "422", "503"} <= set(plan["responses"])
    assert plan["security"] == [{"ApiKey": []}]
    assert "security" not in paths["/v1/plans"]["get"]  # reads need no key
    for path, ops in paths.items():
        for method, op in ops.items():
            codes = set(op["responses"])
            if "requestBody" in op:
                assert {"413", "422"} <= codes, (method, path)
            if method != "get" and path not in READS:
                assert {"401", "403"} <= codes and op.get("security") == [{"ApiKey": []}], (method, path)
            if "{" in path:
                assert "404" in codes, (method, path)
    assert "image/png" in paths["/v1/costmaps/{costmap_id}/image.png"]["get"]["responses"]["200"]["content"]
    assert "text/plain; version=0.0.4" in paths["/metrics"]["get"]["responses"]["200"]["content"]
    upload = paths["/v1/costmaps/{costmap_id}"]["put"]["requestBody"]["content"]
    assert {"image/png", "application/octet-stream", "application/json"} <= set(upload)
    for route in ("/v1/plans", "/v1/plans/{plan_id}", "/v1/episodes", "/v1/domains"):
        assert "get" in paths[route]
    assert "delete" in paths["/v1/costmaps/{costmap_id}"] and "post" in paths["/v1/costmaps/{costmap_id}/copy"]


def test_docs_and_redoc_need_no_outside_host(client: TestClient) -> None:
    for page in ("/docs", "/redoc"):
        html = client.get(page)
        assert html.status_code == 200
        assert re.findall(r"(?:https?:)?//[a-z0-9.-]+\.[a-z]{2,}", html.text) == [], page
        assets = re.findall(r"""(?:src|href)=["'](/[^"']+)""", html.text) + re.findall(r"""url: ?['"](/[^'"]+)""",
                                                                                     html.text)
        assert assets, page
        for asset in assets:
            assert client.get(asset).status_code == 200, asset
    # the scripts themselves fetch nothing outside either: ReDoc's one picture from its CDN is replaced
    redoc = client.get("/docs-assets/redoc.standalone.js")
    assert redoc.status_code == 200 and "cdn.redoc.ly" not in redoc.text and len(redoc.text) > 500_000
    assert "validatorUrl" in client.get("/docs").text  # Swagger UI asks no validator.swagger.io for a badge


def test_the_document_validates_as_openapi_3_1(client: TestClient) -> None:
    from openapi_spec_validator import OpenAPIV31SpecValidator

    doc = client.get("/openapi.json").json()
    assert doc["openapi"].startswith("3.1")
    errors = [str(e).splitlines()[0] for e in OpenAPIV31SpecValidator(doc).iter_errors()]
    assert errors == []
    # and the validator is not blind: a media type with a description (the error this test first found) fails
    put = doc["paths"]["/v1/costmaps/{costmap_id}"]["put"]
    put["requestBody"]["content"]["image/png"]["description"] = "not allowed here"
    assert list(OpenAPIV31SpecValidator(doc).iter_errors())


def test_any_route_declares_405_and_503_and_the_keyed_writes_their_header(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    keyed = []
    for path, item in doc["paths"].items():
        for method, op in item.items():
            assert {"405", "503"} <= set(op["responses"]), (method, path)
            if "requestBody" in op:
                assert "415" in op["responses"], (method, path)
            if any(p["name"] == "Idempotency-Key" for p in op.get("parameters", [])):
                keyed.append((method, path))
    assert sorted(keyed) == sorted([("post", "/v1/plan"), ("post", "/v1/episodes"),
                                    ("post", "/v1/episodes/{episode_id}/step"), ("post", "/v1/episodes/step"),
                                    ("post", "/v1/costmaps/{costmap_id}/zones"),
                                    ("post", "/v1/costmaps/{costmap_id}/copy")])
    assert "409" in doc["paths"]["/v1/costmaps/{costmap_id}/zones"]["post"]["responses"]  # duplicate_zone_id
    assert "304" in doc["paths"]["/v1/costmaps/{costmap_id}"]["get"]["responses"]
    # and the statuses really come: a 405 and a 415 in the envelope
    r = client.patch("/v1/plan", json={})
    assert r.status_code == 405 and r.json()["error"]["code"] == "method_not_allowed"
    r = client.post("/v1/plan", content=b"x", headers={"Content-Type": "application/json", "Content-Encoding": "gzip"})
    assert r.status_code == 415 and r.json()["error"]["code"] == "unsupported_encoding"


def test_the_documents_examples_of_a_plan_and_an_episode_are_accepted(client: TestClient) -> None:
    """A reader who copies an example from /docs gets an answer, not a 422 (the episode's waypoints example had
    crossed the Prisoner mountain's keep-out)."""
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    plan = schemas["PlanRequest"]["examples"][0]
    assert client.post("/v1/plan", json=plan).status_code == 200
    field = schemas["EpisodeCreate"]["properties"]["waypoints"]  # its examples on the field, or on its array form
    waypoints = (field if "examples" in field else next(s for s in field["anyOf"] if "examples" in s))["examples"][0]
    r = client.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": waypoints})
    assert r.status_code == 201, r.text
    zone = schemas["ZoneIn"]["examples"]
    assert all(client.post("/v1/costmaps/prisoner_escape-default/zones", json=z).status_code == 201 for z in zone)
    assert client.put("/v1/costmaps/prisoner_escape-default/zones", json={"zones": []}).status_code == 200


def _resolve(doc: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in schema:
        schema = doc["components"]["schemas"][schema["$ref"].rsplit("/", 1)[-1]]
    return schema


def example_bodies(doc: dict[str, Any], schema: dict[str, Any]) -> list[Any]:
    """What a reader of /docs is shown to send: the schema's own examples, else one body of each property's first
    example (what Swagger UI's "Try it out" fills in)."""
    schema = _resolve(doc, schema)
    if schema.get("examples"):
        return list(schema["examples"])
    if "anyOf" in schema:
        return next((b for s in schema["anyOf"] if s.get("type") != "null" and (b := example_bodies(doc, s))), [])
    if schema.get("type") == "array" and "items" in schema:
        return [[b] for b in example_bodies(doc, schema["items"])[:1]]
    body = {}
    for name, prop in schema.get("properties", {}).items():
        found = prop.get("examples") or next((s["examples"] for s in prop.get("anyOf", []) if s.get("examples")), None)
        if found:
            body[name] = found[0]
        elif (inner := example_bodies(doc, prop)):
            body[name] = inner[0]
    return [body] if body else []


def test_every_request_example_in_the_document_is_accepted(client: TestClient) -> None:
    """Every body example of every operation, sent to it as /docs shows it, is taken: no 400, 409, 415 or 422
    (ids in examples that name nothing here may be a 404, which is an answer about the id, not the body)."""
    doc = client.get("/openapi.json").json()
    plan = client.post("/v1/plan", json=doc["components"]["schemas"]["PlanRequest"]["examples"][0]).json()
    episode = client.post("/v1/episodes", json={"domain": "prisoner_escape", "plan_id": plan["plan_id"]}).json()
    ids = {"costmap_id": "examples-scratch", "episode_id": episode["episode_id"], "plan_id": plan["plan_id"]}
    assert client.post("/v1/costmaps/prisoner_escape-default/copy", json={"id": ids["costmap_id"]}).status_code == 201
    # reports go to a hazard: a copy of its own (the scratch gets an uploaded grid from PUT's example first)
    assert client.post("/v1/costmaps/prisoner_escape-default/copy", json={"id": "examples-reports"}).status_code == 201
    refused = []
    sent = 0
    for path, item in doc["paths"].items():
        for method, op in item.items():
            content = op.get("requestBody", {}).get("content", {}) if isinstance(op, dict) else {}
            if "application/json" not in content:
                continue
            media = content["application/json"]
            bodies = ([media["example"]] if "example" in media else []) + example_bodies(doc, media["schema"])
            assert bodies, f"{method.upper()} {path} shows no example body"
            named = {**ids, "costmap_id": "examples-reports"} if path.endswith("/reports") else ids
            url = re.sub(r"\{(\w+)\}", lambda m, named=named: named[m[1]], path)
            params = {p["name"]: p["schema"]["examples"][0] for p in op.get("parameters", [])
                      if p["in"] == "query" and p.get("required")}
            for body in bodies:
                sent += 1
                r = client.request(method.upper(), url, json=body, params=params)
                if r.status_code in (400, 409, 415, 422) or r.status_code >= 500:
                    refused.append(f"{method.upper()} {path} {json.dumps(body)[:80]}: {r.status_code} {r.text[:160]}")
    assert sent >= 12
    assert refused == [], "\n".join(refused)
