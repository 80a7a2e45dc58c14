"""The README's quick start, exactly as written: its ``bash quickstart`` blocks run in order in one shell against a
real server started as the README says (``make serve``, on the port in DRP_PORT, a fresh store), and their printed
answers are checked, as is what the server logged at start."""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path

import httpx

from .servers import running

ROOT = Path(__file__).resolve().parent.parent
README_URL = "http://127.0.0.1:8000"
HEX32 = re.compile(r"^[0-9a-f]{32}$")
PNG = b"\x89PNG\r\n\x1a\n"


def quickstart_blocks(text: str) -> list[str]:
    return re.findall(r"^```bash quickstart\n(.*?)^```$", text, flags=re.S | re.M)


def run_blocks(blocks: list[str], base_url: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    script = cwd / "quickstart.sh"
    script.write_text("\n".join(blocks).replace(README_URL, base_url))
    return subprocess.run(["bash", "-euo", "pipefail", str(script)], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_the_readme_quick_start_runs_as_written(tmp_path: Path) -> None:
    blocks = quickstart_blocks((ROOT / "README.md").read_text())
    assert len(blocks) == 4, ("the quick start has four uses: plan, a danger zone and a replan, a served episode, "
                              "the plan tried on the server")
    assert all(README_URL in b for b in blocks), "each block talks to the server of `make serve`"

    with running(tmp_path / "data", make_serve=True) as server:
        started = server.log.read_text()
        done = run_blocks(blocks, server.url, tmp_path)
        assert done.returncode == 0, done.stderr
        lines = done.stdout.splitlines()
        assert len(lines) == 7, done.stdout
        plan, zone, replan = (json.loads(line) for line in lines[:3])
        step = json.loads(lines[4])

        # 1. a plan: its id, who answered, a path of num_waypoints points, and a picture of it
        assert HEX32.match(plan["plan_id"]), plan
        assert plan["planner"] in {"diffusion", "classical"}
        assert plan["planner"] == "diffusion" or plan["reason"], plan
        assert plan["waypoints"] == 10 and plan["hideout"] in {0, 1, 2}
        assert (tmp_path / "plan.png").read_bytes().startswith(PNG)

        # 2. a zone on a scratch copy of the default costmap; the replan on the copy avoids it, and says the old
        # path is cut; the copy is deleted and the shared default was never touched
        copy = zone["id"]
        assert copy.startswith("prisoner_escape-default-copy-") and zone["zones"] == ["roadblock"], zone
        assert zone["version"] == 2
        assert HEX32.match(replan["plan_id"]) and replan["plan_id"] != plan["plan_id"], replan
        assert replan["costmap_id"] == copy and replan["costmap_version"] == 2
        assert replan["old_path_still_valid"] is False, replan
        assert replan["length"] != plan["length"]
        assert (tmp_path / "replan.png").read_bytes().startswith(PNG)
        assert lines[3] == "delete the copy: 204"
        assert httpx.get(f"{server.url}/v1/costmaps/{copy}").status_code == 404
        assert httpx.get(f"{server.url}/v1/costmaps/prisoner_escape-default").json()["zones"] == []

        # 3. a served step: the SAC low level's action for the documented observation, at most the evader's
        # speed, headed within 60 degrees of the way to the replanned path's first waypoint from the start
        action = step["action"]
        assert 0 < action["speed"] <= 15 and math.isfinite(action["heading"]), step
        first = httpx.get(f"{server.url}/v1/plans/{replan['plan_id']}").json()["best"]["waypoints"][1]
        toward = math.atan2(first[1] - 2200, first[0] - 2300)
        off = abs((action["heading"] - toward + math.pi) % (2 * math.pi) - math.pi)
        assert off < math.radians(60), (step, first)
        assert math.isclose(math.hypot(*action["vector"]) * 15, action["speed"], rel_tol=1e-6)
        assert step["waypoint_index"] == 1 and step["step"] == 1 and step["finished"] is False
        assert lines[5] == "end the episode: 204"

        # 4. the first plan tried in 100 episodes on the server: a rate, a mean inside its interval, and the
        # plan's own expectation beside it (the default costmap's hazard is calibrated)
        tried = json.loads(lines[6])
        assert tried["status"] == "done" and tried["episodes_done"] == 100, tried
        assert 0 <= tried["success_rate"] <= 1
        spread = tried["detections"]
        assert spread["interval"]["low"] <= spread["mean"] <= spread["interval"]["high"]
        assert tried["expected"] == plan["expected_detections"]

    # what the server said it loaded: every domain's models with their versions, the store, the settings
    for domain in ("prisoner_escape", "narco_interdiction"):
        assert re.search(rf"service: domain {domain}: diffusion {domain}_diffusion [0-9a-f]{{12}}, policy ", started)
    assert f"service: store {(tmp_path / 'data').resolve()}" in started
    assert "settings: api key off (writes are open), workers 1" in started


def test_the_harness_fails_on_a_broken_block(tmp_path: Path) -> None:
    """The blocks run with -e and pipefail: a failing command stops the run with a non-zero status."""
    broken = ["echo one", "false | jq -r .plan_id", "echo never"]
    done = run_blocks(broken, "http://127.0.0.1:9", tmp_path)
    assert done.returncode != 0 and "never" not in done.stdout
