"""The operator console in a real browser: Debian's Chromium, driven by Playwright, against a served instance
with an API key. It draws a zone, plans, moves the zone and plans again (``benchmarks/console_screenshot.py``'s
steps), resolves an edit conflict, watches a served episode and replays a benchmark's trails, and the browser
logs no error on the way."""

from __future__ import annotations

import http.server
import importlib.util
import json
import math
import threading
from pathlib import Path

import httpx
import pytest

import sim
from sim.runner import record_trails

from .conftest import system_tool
from .servers import running

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("console_screenshot", ROOT / "benchmarks" / "console_screenshot.py")
steps = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(steps)  # type: ignore[union-attr]
KEY = {"X-API-Key": "test-key-0123456789"}


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=system_tool("chromium", "chromium"), args=["--no-sandbox"])
        yield chromium
        chromium.close()


def test_the_console_draws_plans_resolves_conflicts_and_plays_episodes(tmp_path: Path, browser) -> None:
    with running(tmp_path / "data", DRP_API_KEY="test-key-0123456789") as server:
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        problems: list[str] = []
        page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(f"uncaught: {e}"))

        done = steps.drive(page, server.url, api_key="test-key-0123456789")

        # the scratch copy, and the zone drawn with the mouse: in the page's state and on the server
        cid = done["copied"]["costmap"]["id"]
        assert cid.startswith("prisoner_escape-default-copy-") and done["copied"]["zones"] == []
        zone = done["zoned"]["zones"][0]
        assert zone["impassable"] and zone["label"] == "roadblock" and zone["shape"] == "circle"
        assert math.dist(zone["center"], steps.ZONE_CENTRE) < 15 and abs(zone["radius"] - 250) < 15
        stored = httpx.get(f"{server.url}/v1/costmaps/{cid}").json()
        assert [z["id"] for z in stored["zones"]] == [zone["id"]]
        assert httpx.get(f"{server.url}/v1/costmaps/prisoner_escape-default").json()["zones"] == []

        # the plan: every candidate faint, the best strong, its cost broken down by segment
        plan = done["planned"]["plan"]
        assert len(plan["candidates"]) == 30 and len(plan["best"]["waypoints"]) == 10 and plan["best"]["valid"]
        assert math.dist(plan["best"]["waypoints"][0], steps.START) < 10
        score = done["planned"]["score"]
        assert math.isclose(sum(score["segment_costs"]), score["cost"], rel_tol=1e-6) and score["zones"] == []

        # the zone dragged, a new version; planned again, the old best kept for comparison
        moved = done["moved"]["zones"][0]
        assert math.dist(moved["center"], (steps.ZONE_CENTRE[0] - 300, steps.ZONE_CENTRE[1] - 250)) < 20
        assert done["moved"]["costmap"]["version"] == done["zoned"]["costmap"]["version"] + 1
        again = done["replanned"]
        assert again["before"] == plan["best"] and again["plan"]["plan_id"] != plan["plan_id"]
        drawn = page.get_attribute("#best-path", "points").split()
        assert len(drawn) == 10 and page.locator("#zones circle[data-zone]").count() == 1
        assert page.locator("#candidates polyline").count() == 30 and page.locator("#before polyline").count() == 1
        # the best-ranked candidates listed with who drew them and their expected detections: none here, the scratch
        # copy holding a zone (a zone's rate is the user's word, never calibrated)
        listed = page.locator("#plan-result table.candidates tr")
        assert listed.count() == 6, page.inner_html("#plan-result")
        first = listed.nth(1).inner_text().split("\t")
        assert first[1] in ("diffusion", "classical") and float(first[2]) > 0 and first[3] == "—", first

        # someone else edits first, the operator's zone included (a zone's delete is matched against the zone's own
        # ETag, which another zone's arrival leaves alone): the console shows their version and asks before deleting
        # on top of it
        stored = httpx.get(f"{server.url}/v1/costmaps/{cid}").json()
        theirs = [{k: v for k, v in z.items() if k not in ("active", "etag")} for z in stored["zones"]]
        theirs[0]["radius"] += 10
        theirs.append({"id": "theirs", "shape": "circle", "center": [600, 600], "radius": 100})
        other = httpx.put(f"{server.url}/v1/costmaps/{cid}/zones", headers=KEY, json={"zones": theirs})
        assert other.status_code == 200
        page.click(f"#zones circle[data-zone='{moved['id']}']")
        page.click("#zone-delete")
        page.wait_for_selector("#conflict[open]")
        assert "version" in page.inner_text("#conflict-text")
        page.click("#conflict-apply")
        page.wait_for_function("() => window.consoleState.zones.length === 1")
        final = page.evaluate("() => window.consoleState")
        assert final["conflicts"] == 1 and [z["id"] for z in final["zones"]] == ["theirs"]
        assert [z["id"] for z in httpx.get(f"{server.url}/v1/costmaps/{cid}").json()["zones"]] == ["theirs"]

        # a polygon, clicked vertex by vertex and closed with a double click
        steps.choose_tool(page, "polygon")
        corners = [(1800, 600), (2200, 600), (2000, 1000)]
        for x, y in corners[:-1]:
            page.mouse.click(*steps.screen_point(page, x, y))
        page.mouse.dblclick(*steps.screen_point(page, *corners[-1]))
        page.wait_for_function("() => window.consoleState.zones.length === 2")
        polygon = next(z for z in page.evaluate("() => window.consoleState.zones") if z["shape"] == "polygon")
        assert len(polygon["points"]) == 3
        assert all(math.dist(p, q) < 15 for p, q in zip(polygon["points"], corners, strict=True))

        # a served episode, watched from the store as it steps
        env = sim.make("prisoner_escape")
        obs, _ = env.reset(seed=5)
        eid = httpx.post(f"{server.url}/v1/episodes", headers=KEY, json={
            "domain": "prisoner_escape", "plan_id": plan["plan_id"], "seed": 1}).json()["episode_id"]
        for _ in range(3):
            act = httpx.post(f"{server.url}/v1/episodes/{eid}/step", headers=KEY,
                             json={"observation": obs.tolist()}).json()["action"]
            obs, *_ = env.step([act["speed"], act["heading"]])
        page.click("#refresh-episodes")
        page.wait_for_function("() => document.querySelectorAll('#episode-list option').length === 1")
        page.select_option("#episode-list", eid)
        page.click("#watch")
        page.wait_for_function("() => window.consoleState.episode && window.consoleState.episode.steps === 3")
        assert len(page.evaluate("() => window.consoleState.episode.positions")) == 3
        page.click("#stop-watch")

        # a benchmark's trails replayed step by step
        trails = tmp_path / "trails.json"
        played = record_trails("prisoner_escape", "global", "a_star", [1_000_001])
        trails.write_text(json.dumps({"domain": "prisoner_escape", "view": "global",
                                      "episodes": {"a_star": played}}))
        page.set_input_files("#trails-file", str(trails))
        page.wait_for_function("() => window.consoleState.episode && window.consoleState.episode.replay")
        page.fill("#replay-step", "5")
        page.dispatch_event("#replay-step", "input")
        assert page.evaluate("() => window.consoleState.episode.step") == 5
        assert page.locator("#episode circle.pursuer").count() == len(played[0]["pursuers"][5])

        # the key stays for the browser session
        page.reload()
        steps.wait_ready(page)
        assert page.input_value("#api-key") == "test-key-0123456789"
        page.close()
    # the only errors the browser logged: the one 412 the conflict was (Chromium logs every 4xx it fetched)
    assert [p for p in problems if "status of 412" not in p] == [], problems
    assert sum("status of 412" in p for p in problems) == 1


ATTACK = """<!doctype html><title>elsewhere</title><script>
(async () => {
  const s = "%(server)s", eid = "%(eid)s", obs = JSON.stringify({observation: %(obs)s});
  const tries = [
    [s + "/v1/episodes/" + eid + "/step", obs],  // no-cors: sent as text/plain
    [s + "/v1/costmaps/prisoner_escape-default/copy", null],
    [s + "/v1/domains/prisoner_escape/reload", null],
  ];
  for (const [url, body] of tries)
    for (let k = 0; k < 3; k++)
      await fetch(url, {method: "POST", mode: "no-cors", body}).catch(() => null);
  document.title = "done";
})();
</script>"""


def test_a_page_on_another_origin_changes_nothing_without_a_key(tmp_path: Path, browser) -> None:
    """The cross-site writes a probe made in Chromium (default mode, no DRP_API_KEY): a page served from another
    port posts with fetch(..., {mode: "no-cors"}), which needs no CORS answer. None of it may take effect."""
    with running(tmp_path / "data") as server:
        env = sim.make("prisoner_escape")
        obs, _ = env.reset(seed=3)
        plan = httpx.post(f"{server.url}/v1/plan", json={"domain": "prisoner_escape", "start": [2300, 2200],
                                                          "hideouts": [[323, 1623]], "seed": 0}).json()
        eid = httpx.post(f"{server.url}/v1/episodes", json={"domain": "prisoner_escape",
                                                           "plan_id": plan["plan_id"]}).json()["episode_id"]
        costmaps = {c["id"] for c in httpx.get(f"{server.url}/v1/costmaps").json()}
        elsewhere = _page_server({"html": (ATTACK % {"server": server.url, "eid": eid,
                                                     "obs": json.dumps(obs.tolist())}).encode()})
        try:
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{elsewhere.server_address[1]}/")
            page.wait_for_function("() => document.title === 'done'", timeout=30_000)
            page.close()
        finally:
            elsewhere.shutdown()
        assert httpx.get(f"{server.url}/v1/episodes/{eid}").json()["steps"] == 0
        assert {c["id"] for c in httpx.get(f"{server.url}/v1/costmaps").json()} == costmaps


ALLOWED = """<!doctype html><title>allowed</title><script>
(async () => {
  const s = "%(server)s";
  const plan = await fetch(s + "/v1/plan", {method: "POST", headers: {"content-type": "application/json"},
    body: JSON.stringify({domain: "prisoner_escape", start: [2300, 2200], hideouts: [[323, 1623]], seed: 0})});
  const answer = await plan.json();
  const episode = await fetch(s + "/v1/episodes", {method: "POST", headers: {"content-type": "application/json",
    "idempotency-key": "page-1"}, body: JSON.stringify({domain: "prisoner_escape", plan_id: answer.plan_id})});
  const made = await episode.json();
  document.title = [plan.status, answer.planner, episode.status, episode.headers.get("location") || "",
                    made.episode_id].join(" ");
})().catch(e => { document.title = "failed " + e; });
</script>"""


def _page_server(page: dict[str, bytes]) -> http.server.ThreadingHTTPServer:
    """A server on another port (another origin) that serves ``page["html"]``, read when asked for."""
    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("content-type", "text/html")
            self.end_headers()
            self.wfile.write(page["html"])

        def log_message(self, *args: object) -> None:
            pass

    elsewhere = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=elsewhere.serve_forever, daemon=True).start()
    return elsewhere


def test_a_page_on_an_origin_in_drp_cors_origins_plans_and_reads_the_answer(tmp_path: Path, browser) -> None:
    """With DRP_CORS_ORIGINS naming the page's origin, Chromium's real CORS requests (a preflight for the JSON
    content type and the Idempotency-Key header, then the write) are taken, and the page reads the answers and
    the exposed Location header. The same writes from an origin not listed are refused (the test above)."""
    page = {"html": b""}
    elsewhere = _page_server(page)
    origin = f"http://127.0.0.1:{elsewhere.server_address[1]}"
    try:
        with running(tmp_path / "data", DRP_CORS_ORIGINS=origin) as server:
            page["html"] = (ALLOWED % {"server": server.url}).encode()
            tab = browser.new_page()
            tab.goto(origin + "/")
            tab.wait_for_function("() => document.title !== 'allowed'", timeout=30_000)
            title = tab.title()
            tab.close()
            preflight = httpx.options(f"{server.url}/v1/plan", headers={"Origin": origin,
                                                                         "Access-Control-Request-Method": "POST"})
            stranger = httpx.options(f"{server.url}/v1/plan", headers={"Origin": "http://elsewhere.example",
                                                                        "Access-Control-Request-Method": "POST"})
    finally:
        elsewhere.shutdown()
    assert preflight.status_code == 204 and preflight.headers["access-control-allow-origin"] == origin
    assert "idempotency-key" in preflight.headers["access-control-allow-headers"]
    assert "access-control-allow-origin" not in stranger.headers
    status, planner, created, location, episode_id = title.split(" ")
    assert (status, created) == ("200", "201") and planner in ("diffusion", "classical"), title
    assert location == f"/v1/episodes/{episode_id}"
