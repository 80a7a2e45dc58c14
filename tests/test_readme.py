"""The README's numbers come from committed artifacts: its Table I summary is regenerated and compared."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_readme_table1_summary_is_what_the_artifacts_give(tmp_path: Path) -> None:
    check = subprocess.run([sys.executable, "benchmarks/summary.py", "--check"], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    assert check.returncode == 0, check.stderr
    # and the check can fail: a README whose cell was edited by hand is caught
    edited = tmp_path / "README.md"
    edited.write_text((ROOT / "README.md").read_text().replace("| yes |", "| no |", 1))
    bad = subprocess.run([sys.executable, "benchmarks/summary.py", "--check", "--readme", str(edited)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and "differs from the artifacts" in bad.stderr


def test_the_readme_plan_requests_work(tmp_path: Path) -> None:
    """Every ``curl ... /v1/plan -d '{...}'`` in the README, through the app with the shipped models and bundles."""
    import json
    import re

    from .service.common import make_client

    bodies = [json.loads(b) for b in re.findall(r"/v1/plan -H 'content-type: application/json' -d '(\{.*?\})'",
                                                (ROOT / "README.md").read_text(), flags=re.S)]
    assert {b["domain"] for b in bodies} >= {"prisoner_escape", "harbour"}
    with make_client(tmp_path) as client:
        for body in bodies:
            r = client.post("/v1/plan", json=body)
            assert r.status_code == 200, (body, r.text)
            path = r.json()["best"]["waypoints"]
            assert path[0] == body["start"] and path[-1] in body["hideouts"]
