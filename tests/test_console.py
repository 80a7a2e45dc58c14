"""The operator console in a real browser: Debian's Chromium, driven by Playwright, against a served instance
with an API key. It draws a zone, plans, moves the zone and plans again (``benchmarks/console_screenshot.py``'s
steps), resolves an edit conflict, watches a served episode and replays a benchmark's trails, and the browser
logs no error on the way."""

from __future__ import annotations

import http.server
import importlib.util
import io
import json
import math
import re
import threading
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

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

        # the plan tried on the server from the console: what it shows is the stored evaluation, and the episode it
        # replays stands at its first detection with the pursuers, their detection radii and the detection marked
        shown = done["evaluated"]["evaluation"]
        stored = httpx.get(f"{server.url}/v1/evaluations/{shown['evaluation_id']}").json()
        assert shown == stored and stored["status"] == "done" and stored["episodes"] == 100
        assert stored["plan_id"] == again["plan"]["plan_id"]
        replay = done["evaluated"]["replay"]
        seen = stored["results"][replay["trail"]["index"]]
        assert replay["trail"]["seed"] == seen["seed"] and replay["trail"]["detections"] == seen["detections"]
        if seen["first_detection_step"] is not None:
            assert replay["step"] == seen["first_detection_step"]
            assert page.locator("#episode path.detection").count() == 1
        radii = replay["trail"]["radii"][replay["step"]]
        assert page.locator("#episode circle.radius").count() == sum(r > 0 for r in radii)
        assert page.locator("#episode circle.pursuer").count() == len(radii)
        mean = stored["summary"]["detections"]["mean"]
        # as the console writes it (JavaScript's toFixed: an exact tie goes up, 11.25 -> 11.3, where Python's format
        # gives 11.2): the binary value itself rounded half up
        shown = Decimal(mean).quantize(Decimal("0.1"), rounding=ROUND_HALF_UP)
        assert f"{shown}" in page.inner_text("#eval-result")
        assert page.locator("#eval-histogram rect.bin").count() >= 1
        assert page.locator("#eval-episode-list option").count() == 100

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


def _pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3).astype(np.int64)


def test_the_console_is_an_operators_tool(tmp_path: Path, browser) -> None:
    """The rest of what an operator needs, at 900 px wide: the world to open on, the mountain drawn, a scale and
    a readout in metres, layers that hide what they name (checked on screenshots), seeds shown exactly, the
    classical answer explained, one episode played from the console, undo and the keys, and nothing of a world
    left behind when switching to another. The browser logs no error on the way."""
    with running(tmp_path / "data") as server:
        page = browser.new_page(viewport={"width": 900, "height": 820})
        problems: list[str] = []
        page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(f"uncaught: {e}"))
        page.goto(f"{server.url}/console")
        state = steps.wait_ready(page)
        assert state["domain"] == "prisoner_escape"  # a paper world, not the first name (harbour)

        # 900 px: the header wraps instead of overflowing, and nothing lies over the map
        assert page.evaluate("() => { const h = document.querySelector('header'); "
                             "return h.scrollWidth <= h.clientWidth; }")
        board, panel = page.locator("#map").bounding_box(), page.locator("aside").bounding_box()
        assert board["x"] + board["width"] <= panel["x"] + 1 and board["width"] > 450
        assert page.locator("#map-area #colour-bar").count() == 0  # the colour bar is in the legend
        assert page.locator("#obstacles circle.mountain").count() == 1  # Prisoner's mountain, drawn as one

        # the scale bar and the cursor's readout, in metres and in cells
        page.mouse.move(*steps.screen_point(page, 1000, 500))
        readout = page.inner_text("#coords")
        assert "cells" in readout and "km east" in readout and "km north" in readout
        x, y = (float(v) for v in re.match(r"x (\d+), y (\d+) cells", readout).groups())
        assert abs(x - 1000) < 25 and abs(y - 500) < 25
        assert abs(float(re.search(r"· ([\d.]+) km east", readout)[1]) - x * 21 / 1000) < 0.01  # 21 m cells
        scale = page.evaluate("() => window.consoleState.scale")
        cells_per_px = page.evaluate("() => { const s = document.getElementById('map'); const v = s.viewBox.baseVal;"
                                     " return Math.max(v.width / s.clientWidth, v.height / s.clientHeight); }")
        assert 40 <= scale["px"] <= 160 and abs(scale["metres"] / scale["px"] - cells_per_px * 21) < 21 * 0.05 * (
            cells_per_px) + 1

        # layers: the risk layer off changes the picture; terrain and risk off leave the map's plain background
        shot = _pixels(page.locator("#map").screenshot())
        page.uncheck("#layers input[data-layer=risk]")
        no_risk = _pixels(page.locator("#map").screenshot())
        assert (np.abs(shot - no_risk).sum(axis=1) > 30).mean() > 0.05
        page.uncheck("#layers input[data-layer=terrain]")
        bare = _pixels(page.locator("#map").screenshot())
        background = np.array([0xCF, 0xD8, 0xDC])
        assert (np.abs(bare - background).sum(axis=1) < 12).mean() > 0.6
        assert page.locator("#heat").evaluate("e => getComputedStyle(e).display") == "none"
        page.check("#layers input[data-layer=risk]")
        page.check("#layers input[data-layer=terrain]")

        # the classical planner's answer, explained; the seed exactly as the server sent it
        steps.choose_tool(page, "start")
        page.mouse.click(*steps.screen_point(page, *steps.START))
        steps.choose_tool(page, "hideout")
        for h in ([323, 1623], [376, 1190], [909, 510]):
            page.mouse.click(*steps.screen_point(page, *h))
        page.select_option("#planner", "classical")
        page.fill("#samples", "30")
        page.click("#plan")
        page.wait_for_function("() => window.consoleState.plan && window.consoleState.score")
        plan_id = page.evaluate("() => window.consoleState.plan.plan_id")
        raw = httpx.get(f"{server.url}/v1/plans/{plan_id}").text
        assert page.inner_text("#plan-seed") == re.search(r'"seed":(\d+)', raw)[1]
        said = page.inner_text("#plan-result .answered")
        assert "3 classical routes (one per hideout)" in said and "30 samples asked for give 3" in said

        # one episode played from the console: a random seed, replayed on the map with play and pause
        page.click("#play-one")
        page.wait_for_function("() => window.consoleState.replay && window.consoleState.playing", timeout=60_000)
        page.wait_for_function("() => window.consoleState.replay.step > 5")
        page.click("#play")
        assert page.evaluate("() => window.consoleState.playing") is False
        held = page.evaluate("() => window.consoleState.replay.step")
        page.wait_for_timeout(200)
        assert page.evaluate("() => window.consoleState.replay.step") == held  # paused
        one = page.evaluate("() => window.consoleState.evaluation")
        assert one["episodes"] == 1 and 1 <= one["first_seed"] <= 2**53 - 1

        # undo, Escape and Delete, on a scratch copy
        page.click("#copy")
        page.wait_for_function("() => window.consoleState.costmap && !window.consoleState.costmap.default")
        steps.choose_tool(page, "circle")
        cx, cy = steps.screen_point(page, 1200, 1200)
        ex, ey = steps.screen_point(page, 1200, 1400)
        page.mouse.move(cx, cy)
        page.mouse.down()
        page.mouse.move(ex, ey)
        page.mouse.up()
        page.wait_for_function("() => window.consoleState.zones.length === 1")
        cid = page.evaluate("() => window.consoleState.costmap.id")
        zid = page.evaluate("() => window.consoleState.zones[0].id")
        steps.choose_tool(page, "polygon")  # a polygon begun, then dropped with Escape: nothing is added
        for p in ((600, 600), (900, 600), (800, 900)):
            page.mouse.click(*steps.screen_point(page, *p))
        assert page.locator("#draft polyline").count() == 1
        page.keyboard.press("Escape")
        assert page.locator("#draft *").count() == 0
        steps.choose_tool(page, "pan")
        page.click(f"#zones circle[data-zone='{zid}']")
        page.keyboard.press("Delete")
        page.wait_for_function("() => window.consoleState.zones.length === 0")
        assert httpx.get(f"{server.url}/v1/costmaps/{cid}").json()["zones"] == []
        page.click("#undo")  # the delete undone: the zone is back, as a new version
        page.wait_for_function("() => window.consoleState.zones.length === 1")
        back = httpx.get(f"{server.url}/v1/costmaps/{cid}").json()
        assert [z["id"] for z in back["zones"]] == [zid] and back["version"] == 4
        page.keyboard.press("Control+z")  # and the drawing undone too
        page.wait_for_function("() => window.consoleState.zones.length === 0")
        assert page.is_disabled("#undo")

        # another world: nothing of Prisoner's is left, and the console opens on it next time
        page.select_option("#domain", "narco_interdiction")
        page.wait_for_function("() => window.consoleState.ready && window.consoleState.domain === "
                               "'narco_interdiction'")
        after = page.evaluate("() => window.consoleState")
        assert after["plan"] is None and after["evaluation"] is None and after["replay"] is None
        assert after["episode"] is None and after["undo"] == [] and after["selected"] is None
        assert after["start"] is None and after["hideouts"] == [] and after["zones"] == []
        assert after["costmap"]["id"] == "narco_interdiction-default"
        for group in ("#candidates", "#best", "#before", "#markers", "#episode", "#draft", "#zones"):
            assert page.locator(f"{group} > *").count() == 0, group
        for listing in ("#eval-episode-list", "#trail-list", "#episode-list"):
            assert page.locator(f"{listing} option").count() == 0, listing
        assert page.inner_text("#eval-result") == "" and page.inner_text("#replay-label") == ""
        assert "narco_interdiction" in page.get_attribute("#terrain", "href")
        assert "narco_interdiction-default" in page.get_attribute("#heat", "href")
        assert page.locator("#obstacles circle.mountain").count() == 0
        page.goto(f"{server.url}/console")
        assert steps.wait_ready(page)["domain"] == "narco_interdiction"
        page.close()
    assert problems == [], problems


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


@pytest.mark.slow
def test_the_console_uploads_a_world_shows_its_problems_fits_it_and_opens_it(tmp_path: Path, browser) -> None:
    """A world of one's own from the console: a bad file's problems by line, then the good one checked, fitted (tiny
    stage sizes), watched to the end, and opened on the map."""
    from .tiny_world import write_world

    text = write_world(tmp_path).read_text()
    bad = text.replace("[[350, 40]]", "[[160, 100]]")
    tiny = json.dumps({"paths": 60, "diffusion_minutes": 0.05, "sac_steps": 256, "num_envs": 32,
                       "costmap_episodes": 20, "eval_episodes": 2})
    with running(tmp_path / "data", DRP_API_KEY="test-key-0123456789", DRP_FIT_UPDATE_S="0.5") as server:
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        problems: list[str] = []
        page.on("pageerror", lambda e: problems.append(f"uncaught: {e}"))
        page.goto(f"{server.url}/console")
        page.wait_for_function("() => window.consoleState.world !== null")
        page.fill("#api-key", "test-key-0123456789")
        page.dispatch_event("#api-key", "change")
        page.set_input_files("#fit-files", [{"name": "yard.toml", "mimeType": "text/plain", "buffer": bad.encode()}])
        page.click("#upload-world")
        page.wait_for_function("() => document.querySelector('#world-result li') !== null")
        line = bad.splitlines().index("known = [[160, 100]]") + 1
        said = page.inner_text("#world-result li")
        assert said == f"line {line}: hideouts.known[0]: (160, 100) is inside an obstacle"
        assert page.is_disabled("#start-fit")
        page.set_input_files("#fit-files", [{"name": "yard.toml", "mimeType": "text/plain", "buffer": text.encode()}])
        page.click("#upload-world")
        page.wait_for_function("() => window.consoleState.upload && window.consoleState.upload.name === 'tiny_yard'")
        assert "tiny_yard stored" in page.inner_text("#world-result")
        page.fill("#fit-plan", tiny)
        page.fill("#fit-budget", "5")
        page.click("#start-fit")
        page.wait_for_function("() => window.consoleState.fit && window.consoleState.fit.progress.stage === 'sac'",
                               timeout=120_000)
        assert "stage sac" in page.inner_text("#fit-result")
        assert 0 < page.evaluate("() => document.getElementById('fit-bar').value") < 1
        page.wait_for_function("() => window.consoleState.domain === 'tiny_yard'", timeout=180_000)
        assert page.evaluate("() => window.consoleState.fit.status") == "done"
        assert page.evaluate("() => document.getElementById('fit-bar').value") == 1
        assert page.input_value("#domain") == "tiny_yard"
        assert problems == []
