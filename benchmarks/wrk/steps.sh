#!/usr/bin/env bash
# Served steps under wrk: 32 episodes, closed loop and paced (each connection waits DELAY ms after every answer),
# with 1 and 2 server workers. Usage: bash benchmarks/wrk/steps.sh [seconds] [delay_ms]
set -euo pipefail
SECONDS_PER_RUN=${1:-6}
DELAY=${2:-15}
PY=${PY:-.venv/bin/python}
for workers in 1 2; do
  port=$((18000 + workers))
  data=$(mktemp -d)
  DRP_DATA_DIR=$data $PY -m service --port $port --workers $workers >/dev/null 2>&1 &
  pid=$!
  until curl -sf http://127.0.0.1:$port/readyz >/dev/null; do sleep 0.5; done
  for delay in 0 $DELAY; do
    $PY benchmarks/wrk/make_step_script.py http://127.0.0.1:$port --episodes 32 --delay-ms $delay \
      > /tmp/steps_$port.lua 2>/dev/null
    echo "== workers=$workers, 32 episodes, delay ${delay} ms"
    wrk -t1 -c32 -d${SECONDS_PER_RUN}s --latency -s /tmp/steps_$port.lua http://127.0.0.1:$port \
      | grep -E "Requests/sec|50%|99%|Non-2xx" || true
  done
  pkill -f "service --port $port" || true; wait $pid 2>/dev/null || true; sleep 1
done
