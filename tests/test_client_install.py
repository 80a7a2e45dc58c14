"""The typed client installs on its own: ``pip install '.[client]'`` into an empty virtual environment pulls none of
the service's, the simulator's or the trainers' libraries, and the client plans, reads the plan back and runs an
episode's steps against a real server."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

from .servers import running

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("shapes", "sim", "models", "service", "clients", "deploy")
# What the client must not bring: each is tens to thousands of megabytes, or a server's part.
HEAVY = {"torch", "numba", "llvmlite", "scipy", "ompl", "opencv-python-headless", "fastapi", "uvicorn", "psycopg",
         "safetensors", "gymnasium", "matplotlib"}

CLIENT_SCRIPT = """
import json, sys
from clients import PlannerClient

client = PlannerClient(sys.argv[1])
plan = client.plan("prisoner_escape", start=[2200, 2300], hideouts=[[300, 2000], [1100, 1450]], seed=3)
again = client.get_plan(plan.plan_id)
episode = client.create_episode("prisoner_escape", plan_id=plan.plan_id, seed=3)
size = client.domain("prisoner_escape").observation.size
step = client.step(episode.episode_id, [0.5] * size)
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {"torch", "numba", "fastapi", "sim", "models"})
print(json.dumps({"planner": plan.planner, "valid": plan.best.valid, "waypoints": len(plan.best.waypoints),
                  "same": again.best.waypoints == plan.best.waypoints, "step": step.step, "imported": heavy}))
"""


def source_copy(dest: Path) -> Path:
    """The project's packages and metadata, without the checkpoints, caches or anything a build would write into
    the checkout."""
    skip = shutil.ignore_patterns("__pycache__", "checkpoints", "*.pyc")
    for name in PACKAGES:
        shutil.copytree(ROOT / name, dest / name, ignore=skip)
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, dest / name)
    return dest


def test_the_client_extra_installs_alone_and_plans_against_a_server(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    source = source_copy(tmp_path / "src")
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", f"{source}[client]"],
                   check=True, timeout=600, capture_output=True, text=True)
    listed = subprocess.run([str(python), "-m", "pip", "list", "--format", "json"], check=True, capture_output=True,
                            text=True, timeout=120).stdout
    installed = {p["name"].lower() for p in json.loads(listed)}
    assert "diffusion-rl-planner" in installed and {"httpx", "pydantic", "orjson", "websockets"} <= installed
    assert not installed & HEAVY, f"the client extra pulled {sorted(installed & HEAVY)}"

    with running(tmp_path / "data") as server:
        out = subprocess.run([str(python), "-c", CLIENT_SCRIPT, server.url], cwd=tmp_path, capture_output=True,
                             text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    answer = json.loads(out.stdout)
    assert answer["valid"] is True and answer["waypoints"] == 10 and answer["same"] is True
    assert answer["step"] == 1
    assert answer["imported"] == [], f"the client imported {answer['imported']}"
