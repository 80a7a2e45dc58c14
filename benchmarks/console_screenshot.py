"""The console's screenshot for the README: a served instance, Debian's Chromium driven by Playwright, and the
operator's steps (a scratch copy of the default costmap, an impassable zone drawn with the mouse, a plan from a
clicked start to the world's hideouts, the same plan again after the zone moved, the plan tried in 100 episodes on
the server and one of them replayed to its first detection).

    python benchmarks/console_screenshot.py [--out docs/console.png] [--chromium /usr/bin/chromium]

``drive`` is also what ``tests/test_console.py`` runs, in the same browser.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from deploy.local import ServiceProcess  # noqa: E402  (run as a script from the repository)

CHROMIUM = "/usr/bin/chromium"

# the operator's steps, in the map's cells (Prisoner Escape): a roadblock across the first route, then moved
ZONE_CENTRE, ZONE_EDGE = (1500, 1900), (1500, 2150)
START = (2300, 2200)


def screen_point(page: Any, x: float, y: float) -> tuple[float, float]:
    """Where the map's cell (x, y) is on the page."""
    return tuple(page.evaluate("""([x, y]) => {
        const svg = document.getElementById("map");
        const p = svg.createSVGPoint();
        p.x = x; p.y = window.consoleState.world.extent.height - y;
        const q = p.matrixTransform(svg.getScreenCTM());
        return [q.x, q.y];
    }""", [x, y]))


def choose_tool(page: Any, name: str) -> None:
    page.check(f"input[name=tool][value={name}]")


def wait_ready(page: Any, costmap_version: int | None = None) -> dict[str, Any]:
    page.wait_for_function("() => window.consoleState && window.consoleState.ready")
    if costmap_version is not None:
        page.wait_for_function(f"() => window.consoleState.costmap.version >= {costmap_version}")
    return page.evaluate("() => window.consoleState")


def drive(page: Any, base_url: str, api_key: str | None = None) -> dict[str, Any]:
    """The steps above; returns the console's state after each: ``copied``, ``zoned``, ``planned``, ``moved``,
    ``replanned``, ``evaluated``. ``api_key``: typed into the console first, as an operator would."""
    page.goto(f"{base_url}/console?domain=prisoner_escape")
    wait_ready(page)
    if api_key:
        page.fill("#api-key", api_key)
        page.dispatch_event("#api-key", "change")
    page.click("#copy")
    page.wait_for_function("() => window.consoleState.costmap && !window.consoleState.costmap.default")
    copied = wait_ready(page)

    choose_tool(page, "circle")
    page.fill("#zone-cost", "1")
    page.check("#zone-impassable")
    page.fill("#zone-label", "roadblock")
    cx, cy = screen_point(page, *ZONE_CENTRE)
    ex, ey = screen_point(page, *ZONE_EDGE)
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move((cx + ex) / 2, (cy + ey) / 2)
    page.mouse.move(ex, ey)
    page.mouse.up()
    page.wait_for_function("() => window.consoleState.zones.length === 1")
    zoned = wait_ready(page)

    choose_tool(page, "start")
    page.mouse.click(*screen_point(page, *START))
    page.click("#known-hideouts")
    page.fill("#samples", "30")
    page.select_option("#planner", "diffusion")
    page.click("#plan")
    page.wait_for_function("() => window.consoleState.plan && window.consoleState.score")
    planned = wait_ready(page)

    # move the zone (drag it in pan mode), then plan again: the old best stays, dashed, for comparison
    choose_tool(page, "pan")
    cx, cy = screen_point(page, *ZONE_CENTRE)  # again: the plan's table beside the map may have moved it
    page.mouse.move(cx, cy)
    page.mouse.down()
    tx, ty = screen_point(page, ZONE_CENTRE[0] - 300, ZONE_CENTRE[1] - 250)
    page.mouse.move((cx + tx) / 2, (cy + ty) / 2)
    page.mouse.move(tx, ty)
    page.mouse.up()
    moved = wait_ready(page, zoned["costmap"]["version"] + 1)
    page.click("#plan")
    page.wait_for_function(f"() => window.consoleState.plan.plan_id !== '{planned['plan']['plan_id']}' "
                           "&& window.consoleState.before")
    page.wait_for_function("() => window.consoleState.score")
    replanned = wait_ready(page)

    # try the plan on the server: 100 episodes, their detections against the plan's expectation, then one of them
    # (the first that was seen) replayed to its first detection, with the pursuers and their detection radii
    page.fill("#eval-episodes", "100")
    page.click("#evaluate")
    page.wait_for_function("() => window.consoleState.evaluation", timeout=120_000)
    results = page.evaluate("() => window.consoleState.evaluation.results")
    seen = next((e for e in results if e["first_detection_step"] is not None), results[0])
    page.select_option("#eval-episode-list", str(seen["index"]))
    page.wait_for_function(f"() => window.consoleState.replay && window.consoleState.replay.trail.index === "
                           f"{seen['index']}")
    page.fill("#replay-step", str(seen["first_detection_step"] or 0))
    page.dispatch_event("#replay-step", "input")
    page.locator("#evaluate-form").scroll_into_view_if_needed()
    evaluated = wait_ready(page)
    return {"copied": copied, "zoned": zoned, "planned": planned, "moved": moved, "replanned": replanned,
            "evaluated": evaluated}


@contextlib.contextmanager
def served(data_dir: Path) -> Iterator[str]:
    server = ServiceProcess(data_dir)
    try:
        server.wait_ready()
        yield server.url
    finally:
        server.stop()


def main(argv: list[str] | None = None) -> int:
    from playwright.sync_api import sync_playwright

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "console.png")
    p.add_argument("--chromium", default=CHROMIUM)
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp, served(Path(tmp)) as url, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=a.chromium, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        steps = drive(page, url)
        page.screenshot(path=str(a.out))
        browser.close()
    plan = steps["replanned"]["plan"]
    print(f"{a.out}: plan {plan['plan_id'][:8]} ({plan['planner']}), {len(plan['candidates'])} candidates, "
          f"zones {[z['id'] for z in steps['replanned']['zones']]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
