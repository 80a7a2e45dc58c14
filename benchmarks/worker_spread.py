"""How a 2-worker server's keep-alive connections spread over its workers, and what that does to plans/s.

    python benchmarks/worker_spread.py [--starts 3] [--seconds 5] [--out benchmarks/results/worker_spread]

Each start is a fresh ``python -m service --workers 2`` on SQLite (``deploy.local.ServiceProcess``). As soon as it
answers, wrk opens 32 connections and plans (50 candidates) for ``--seconds``; midway, the established connections
are counted per worker process (Linux's /proc). ``--root`` runs the server of another checkout (a worktree of an
older commit) with this script's measurement.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from service_wrk import wrk  # noqa: E402

from deploy.local import ServiceProcess  # noqa: E402


def one_start(seconds: float, root: Path) -> dict:
    server = ServiceProcess(Path(tempfile.mkdtemp(prefix="drp-spread-")), workers=2, root=root)
    try:
        server.wait_ready()
        out: dict = {}
        load = threading.Thread(target=lambda: out.update(r=wrk(server.url, HERE / "wrk" / "plan.lua", 1, 32,
                                                                  seconds)))
        load.start()
        time.sleep(seconds / 2)
        held = sorted(server.connections().values(), reverse=True)
        load.join()
        return {"connections_per_worker": held, "plans_per_s": out["r"].rate}
    finally:
        server.stop()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--starts", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "worker_spread")
    parser.add_argument("--root", type=Path, default=HERE.parent, help="the checkout whose server runs")
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=args.root).stdout.strip()
    runs = []
    for k in range(args.starts):
        runs.append(one_start(args.seconds, args.root))
        print(f"start {k + 1}: {runs[-1]}", file=sys.stderr)
    lines = [f"`python benchmarks/worker_spread.py --starts {args.starts} --seconds {args.seconds:g}` (commit "
             f"{commit}, {datetime.now(UTC):%Y-%m-%d}; SQLite, 2 workers, wrk's 32 connections opened as the port "
             "answers)",
             "", "| start | connections per worker | plans/s ↑ |", "|---|---|---|"]
    lines += [f"| {k + 1} | {' : '.join(map(str, r['connections_per_worker']))} | {r['plans_per_s']:,.0f} |"
              for k, r in enumerate(runs)]
    table = "\n".join(lines) + "\n"
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "runs.json").write_text(json.dumps({"commit": commit, "runs": runs}, indent=1))
    (args.out / "table.md").write_text(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
