"""What a deployment gets: the licence pyproject names, a Docker image that runs as a non-root user with its
caches on a volume and a health check that waits for the first start, and a compose file Debian's docker-compose
accepts."""

from __future__ import annotations

import re
import subprocess
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_licence_file_is_the_one_pyproject_names() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = project["license"]
    assert project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert declared == "MIT" and text.startswith("MIT License") and "WITHOUT WARRANTY OF ANY KIND" in text


def test_the_image_runs_unprivileged_with_writable_caches_and_a_patient_health_check() -> None:
    docker = (ROOT / "Dockerfile").read_text()
    user = re.findall(r"^USER (\S+)", docker, flags=re.M)
    assert user and user[-1] not in ("root", "0")
    assert docker.index("USER ") > docker.index("pip install")  # installed as root, run as the user
    assert re.search(r"^VOLUME \[\"/data\", \"/cache\"\]", docker, flags=re.M)
    assert "DRP_CACHE_DIR=/cache" in docker and "NUMBA_CACHE_DIR=/cache/numba" in docker
    assert "chown planner:planner /data /cache" in docker
    assert re.search(r"^HEALTHCHECK .*--start-period=\d+s", docker, flags=re.M)
    assert re.search(r"^ARG TORCH_INDEX_URL=https://download\.pytorch\.org/whl/cpu$", docker, flags=re.M)
    assert '--index-url "$TORCH_INDEX_URL"' in docker
    assert "COPY pyproject.toml README.md LICENSE" in docker


def test_docker_compose_accepts_the_compose_file() -> None:
    done = subprocess.run(["docker-compose", "config"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert re.search(r"start_period: (3m|180s)", done.stdout)
    # the api's, the bench's and the two replicas' caches, on one volume
    assert done.stdout.count("planner-cache:/cache") == 4


def test_the_replicas_profile_puts_two_api_replicas_on_postgres_behind_haproxy() -> None:
    done = subprocess.run(["docker-compose", "--profile", "replicas", "config"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert out.count("DRP_STORE_URL") == 2 and "postgresql://planner:" in out and "@postgres:5432/planner" in out
    assert "haproxy.cfg" in out and "pg_isready" in out
    haproxy = (ROOT / "deploy" / "haproxy.cfg").read_text()
    # the proxy health-checks both replicas on /readyz and retries refused connections elsewhere
    assert "option httpchk GET /readyz" in haproxy and "retry-on conn-failure" in haproxy
    # both backends (one episode's steps, hashed; the rest, round robin) list both replicas
    assert re.findall(r"^\s+server (api-\d) \1:8000 check$", haproxy, flags=re.M) == ["api-1", "api-2"] * 2
    checked = subprocess.run(["haproxy", "-c", "-f", str(ROOT / "deploy" / "haproxy.cfg")], capture_output=True,
                             text=True, timeout=30)
    assert checked.returncode == 0, checked.stdout + checked.stderr
