#!/usr/bin/env bash
# The Debian packages `make test` needs, in one place: checked here, installed when missing (as root, with
# apt-get), or named with the command to run. `make test` runs this first; `.ci/run` is just `make test`.
#   docker-compose  tests/test_deployment.py checks the compose file (`docker-compose config`; no Docker engine)
#   chromium        tests/test_console.py drives the console through Playwright's pip package
#   postgresql      tests/test_store_contract.py and tests/test_replicas.py start a throwaway cluster
#   haproxy         tests/test_replicas.py and tests/test_deployment.py run the proxy in front of the replicas
# (`make serve` needs none of them: it serves with the embedded SQLite store.) DRP_NO_APT=1: only name them.
set -euo pipefail
missing=()
command -v docker-compose > /dev/null || missing+=(docker-compose)
command -v chromium > /dev/null || missing+=(chromium)
root="${DRP_SYSTEM_ROOT:-}"  # where /usr is (a test points it at an empty folder)
{ ls "$root"/usr/lib/postgresql/*/bin/initdb || command -v initdb; } > /dev/null 2>&1 || missing+=(postgresql)
command -v haproxy > /dev/null || [ -x "$root/usr/sbin/haproxy" ] || missing+=(haproxy)
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -eq 0 ] && [ -z "${DRP_NO_APT:-}" ] && command -v apt-get > /dev/null; then
  echo "installing the Debian packages the tests use: ${missing[*]}"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" > /dev/null
  exit 0
fi
echo "make test needs these Debian packages: ${missing[*]}" >&2
echo "install them, then run make test again:  sudo apt-get install -y ${missing[*]}" >&2
exit 1
