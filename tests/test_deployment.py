"""What a deployment gets: the licence pyproject names, a Docker image that runs as a non-root user with its
caches on a volume and a health check that waits for the first start, and a compose file Debian's docker-compose
accepts."""

from __future__ import annotations

import json
import re
import subprocess
import time
import tomllib
from pathlib import Path

import httpx

from deploy.local import Haproxy, free_port

from .conftest import system_tool

COMPOSE = ("docker-compose", "docker-compose")  # the program, and the Debian package that has it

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
    done = subprocess.run([system_tool(*COMPOSE), "config"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert re.search(r"start_period: (3m|180s)", done.stdout)
    # the api's, the bench's and the two replicas' caches, on one volume
    assert done.stdout.count("planner-cache:/cache") == 4


def test_the_replicas_profile_puts_two_api_replicas_on_postgres_behind_haproxy() -> None:
    done = subprocess.run([system_tool(*COMPOSE), "--profile", "replicas", "config"], cwd=ROOT, capture_output=True,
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
    checked = subprocess.run([system_tool("haproxy", "haproxy"), "-c", "-f", str(ROOT / "deploy" / "haproxy.cfg")],
                             capture_output=True,
                             text=True, timeout=30)
    assert checked.returncode == 0, checked.stdout + checked.stderr


def test_ci_runs_only_the_readme_test_command_and_it_names_missing_packages(tmp_path: Path) -> None:
    """.ci/run needs nothing that `make test` does not do itself; without the four tools (and without apt), the
    packages step of `make test` names each package and the line that installs them."""
    commands = [line for line in (ROOT / ".ci" / "run").read_text().splitlines()
                if line.strip() and not line.startswith("#") and not line.startswith(("set ", "cd "))]
    assert commands == ["make test"]
    assert "system-packages" in re.search(r"^test: (.*)$", (ROOT / "Makefile").read_text(), flags=re.M).group(1)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("bash", "ls", "id"):  # a machine with a shell and none of the four
        (bin_dir / tool).symlink_to(system_tool(tool, "coreutils"))
    done = subprocess.run([str(bin_dir / "bash"), str(ROOT / "deploy" / "system_packages.sh")], capture_output=True,
                          text=True, timeout=60,
                          env={"PATH": str(bin_dir), "DRP_NO_APT": "1", "DRP_SYSTEM_ROOT": str(tmp_path)})
    assert done.returncode == 1
    assert "sudo apt-get install -y docker-compose chromium postgresql haproxy" in done.stderr


def test_the_proxys_own_errors_use_the_apis_envelope() -> None:
    """With no replica up, HAProxy answers itself: a 503 in the API's JSON envelope, with Retry-After, never its
    HTML page (deploy/errors/*.http)."""
    system_tool("haproxy", "haproxy")
    proxy = Haproxy([f"http://127.0.0.1:{free_port()}"])  # nothing listens there
    try:
        for _ in range(100):
            try:
                r = httpx.get(proxy.url + "/v1/plans", timeout=2)
                break
            except httpx.TransportError:  # not listening yet
                time.sleep(0.05)
        assert r.status_code == 503 and r.headers["content-type"] == "application/json"
        assert r.headers["retry-after"] == "1" and r.json()["error"]["code"] == "no_replica"
    finally:
        proxy.stop()
    for code in (429, 502, 503, 504):  # each file is a whole HTTP answer whose Content-Length is its body's
        head, body = (ROOT / "deploy" / "errors" / f"{code}.http").read_bytes().split(b"\r\n\r\n", 1)
        assert head.startswith(f"HTTP/1.1 {code} ".encode()) and f"Content-Length: {len(body)}".encode() in head
        assert set(json.loads(body)["error"]) == {"code", "message", "field"}
