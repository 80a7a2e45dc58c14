"""A client generated from ``/openapi.json`` by openapi-python-client works: every answer it meets is one the
document declares (a 404 for an unknown costmap is a parsed error, not ``UnexpectedStatus``), the API key goes
through the declared security scheme, and pages and stored plans parse."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import httpx

from ..servers import running
from .common import DEFAULT, PLAN


def _generate(doc: dict, where: Path) -> str:
    (where / "openapi.json").write_text(json.dumps(doc))
    done = subprocess.run([sys.executable, "-m", "openapi_python_client", "generate", "--path",
                           str(where / "openapi.json"), "--meta", "none", "--output-path", str(where / "gen_client")],
                          capture_output=True, text=True, timeout=300, cwd=where)
    assert done.returncode == 0, done.stdout + done.stderr
    # what the generator could not express (logged as warnings) is only the PNG bodies, as docs/clients.md says
    said = done.stdout + done.stderr
    warned = [line for line in said.splitlines() if line.startswith("WARNING parsing")]
    pngs = {"PUT /v1/costmaps/{costmap_id} within costmaps", "GET /v1/costmaps/{costmap_id}/image.png within costmaps",
            "GET /v1/costmaps/{costmap_id}/heat.png within costmaps", "GET /v1/domains/{name}/map.png within domains"}
    assert {w.removeprefix("WARNING parsing ").rstrip(".") for w in warned} == pngs, said
    assert "duplicate" not in said
    sys.path.insert(0, str(where))
    return "gen_client"


def test_a_generated_client_plans_pages_and_gets_typed_errors(tmp_path: Path) -> None:
    with running(tmp_path / "svc", DRP_API_KEY="test-key-0123456789") as server:
        pkg = _generate(httpx.get(f"{server.url}/openapi.json").json(), tmp_path)
        try:
            client_mod = importlib.import_module(pkg)
            models = importlib.import_module(f"{pkg}.models")
            api = {name: importlib.import_module(f"{pkg}.api.{tag}.{name}") for tag, name in (
                ("plans", "plan"), ("plans", "list_plans"), ("plans", "get_plan"), ("costmaps", "copy_costmap"),
                ("costmaps", "delete_costmap"), ("episodes", "create_episode"), ("episodes", "list_episodes"))}
            # the key through the document's security scheme (the generator's default header is Authorization)
            client = client_mod.AuthenticatedClient(base_url=server.url, token="test-key-0123456789", prefix="",
                                                    auth_header_name="X-API-Key", raise_on_unexpected_status=True)
            anonymous = client_mod.Client(base_url=server.url, raise_on_unexpected_status=True)

            request = models.PlanRequest.from_dict({**PLAN, "num_samples": 6})
            made = api["plan"].sync(client=client, body=request)
            assert isinstance(made, models.PlanResponse) and len(made.plan_id) == 32 and made.seed == 0
            lost = api["plan"].sync(client=client, body=models.PlanRequest.from_dict({**PLAN, "costmap_id": "no"}))
            assert isinstance(lost, models.ErrorResponse) and lost.error.code == "not_found"
            refused = api["plan"].sync_detailed(client=anonymous, body=request)
            assert refused.status_code == 401 and isinstance(refused.parsed, models.ErrorResponse)

            page = api["list_plans"].sync(client=client, limit=5)
            assert isinstance(page, models.PlanPage) and [p.plan_id for p in page.items] == [made.plan_id]
            stored = api["get_plan"].sync(plan_id=made.plan_id, client=client)
            assert isinstance(stored, models.Plan) and stored.request.seed == 0
            bad = api["get_plan"].sync(plan_id="nope", client=client)
            assert isinstance(bad, models.ErrorResponse) and bad.error.field == "plan_id"

            copy = api["copy_costmap"].sync(costmap_id=DEFAULT, client=client,
                                            body=models.CostmapCopy.from_dict({"id": "gen"}))
            assert isinstance(copy, models.CostmapInfo) and copy.id == "gen"
            taken = api["copy_costmap"].sync(costmap_id=DEFAULT, client=client,
                                             body=models.CostmapCopy.from_dict({"id": "gen"}))
            assert isinstance(taken, models.ErrorResponse) and taken.error.code == "costmap_exists"
            assert api["delete_costmap"].sync_detailed(costmap_id="gen", client=client).status_code == 204

            ep = api["create_episode"].sync(client=client, body=models.EpisodeCreate.from_dict(
                {"domain": "prisoner_escape", "plan_id": made.plan_id, "seed": 2}))
            assert isinstance(ep, models.Episode)
            listed = api["list_episodes"].sync(client=client)
            assert [e.episode_id for e in listed.items] == [ep.episode_id]
        finally:
            sys.path.remove(str(tmp_path))
            for name in [m for m in sys.modules if m == pkg or m.startswith(f"{pkg}.")]:
                del sys.modules[name]
