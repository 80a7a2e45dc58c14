"""The service's speed goals under wrk (C, light on the CPU), repeated back to back, as a markdown table.

    python benchmarks/service_wrk.py [--seconds 6] [--repeats 3] [--only plans|steps]

Each repeat starts a fresh server per setting (``python -m service``, a temporary store) and runs, one after the
other:

- plans (50 candidates over 3 hideouts, benchmarks/wrk/plan.lua) with 1, 8 and 32 connections, batching on and
  off (``DRP_BATCHING``);
- steps of 32 served episodes, one wrk thread and connection each (benchmarks/wrk/make_step_script.py): closed
  loop, and paced (every client waits 12 ms on average after each answer, as one that simulates its own step),
  batching on and off, with 1 and 2 server workers.

The machine's speed drifts by tens of percent within minutes, so the table gives the median over repeats, and the
batching gain is the median of the per-repeat ratios (on and off ran back to back). wrk shares the 2 cores with the
server. Needs ``wrk`` on the PATH (Debian: ``apt-get install wrk``).
"""

from __future__ import annotations

import argparse
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from deploy.local import ServiceProcess  # noqa: E402  (run as a script from the repository)

PACE_MS = 12.0


@dataclass
class Run:
    rate: float
    p50_ms: float
    p99_ms: float
    errors: int


def server(batching: bool, workers: int = 1) -> ServiceProcess:
    """A fresh server with a temporary store, ready (stop it with ``close``)."""
    started = ServiceProcess(Path(tempfile.mkdtemp(prefix="drp-bench-")), workers,
                             DRP_BATCHING=str(batching).lower())
    try:
        started.wait_ready()
    except (RuntimeError, TimeoutError):
        close(started)
        raise
    return started


def close(started: ServiceProcess) -> None:
    started.stop()
    shutil.rmtree(started.log.parent, ignore_errors=True)


def _ms(text: str) -> float:
    value, unit = re.fullmatch(r"([\d.]+)(us|ms|s)", text).groups()  # type: ignore[union-attr]
    return float(value) * {"us": 1e-3, "ms": 1.0, "s": 1e3}[unit]


def wrk(url: str, script: Path, threads: int, connections: int, seconds: float) -> Run:
    out = subprocess.run(["wrk", f"-t{threads}", f"-c{connections}", f"-d{seconds:g}s", "--latency", "-s",
                          str(script), url], capture_output=True, text=True, check=True).stdout
    rate = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))  # type: ignore[union-attr]
    p50 = _ms(re.search(r"^\s+50%\s+(\S+)$", out, re.M).group(1))  # type: ignore[union-attr]
    p99 = _ms(re.search(r"^\s+99%\s+(\S+)$", out, re.M).group(1))  # type: ignore[union-attr]
    errors = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    return Run(rate, p50, p99, int(errors.group(1)) if errors else 0)


def step_script(url: str, delay_ms: float) -> Path:
    path = Path(tempfile.mkstemp(suffix=".lua")[1])
    lua = subprocess.run([sys.executable, str(HERE / "wrk" / "make_step_script.py"), url, "--episodes", "32",
                          "--threads", "32", "--delay-ms", str(delay_ms)], capture_output=True, text=True,
                         check=True).stdout
    path.write_text(lua)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", choices=["plans", "steps"])
    args = parser.parse_args()
    if shutil.which("wrk") is None:
        parser.error("wrk is not installed (apt-get install wrk)")
    rows: dict[str, list[Run]] = {}
    plan_ratio: list[float] = []
    for rep in range(args.repeats):
        print(f"repeat {rep + 1}/{args.repeats}", file=sys.stderr)
        if args.only != "steps":
            at32 = {}
            for batching in (True, False):
                srv = server(batching)
                try:
                    for c in (1, 8, 32):
                        run = wrk(srv.url, HERE / "wrk" / "plan.lua", 1, c, args.seconds)
                        rows.setdefault(f"plans, {c} client(s), batching {'on' if batching else 'off'}",
                                        []).append(run)
                        if c == 32:
                            at32[batching] = run.rate
                finally:
                    close(srv)
            plan_ratio.append(at32[True] / at32[False])
        if args.only != "plans":
            for workers, batching in ((1, True), (1, False), (2, True)):
                srv = server(batching, workers)
                try:
                    for delay, label in ((0.0, "closed loop"), (PACE_MS, f"paced {PACE_MS:g} ms")):
                        script = step_script(srv.url, delay)
                        run = wrk(srv.url, script, 32, 32, args.seconds)
                        script.unlink()
                        rows.setdefault(f"steps, 32 episodes, {label}, {workers} worker(s), batching "
                                        f"{'on' if batching else 'off'}", []).append(run)
                finally:
                    close(srv)
    print(f"\n{args.repeats} repeats of {args.seconds:g} s per row; medians\n")
    print("| load | per s | p50 ms | p99 ms | non-2xx |")
    print("|---|---|---|---|---|")
    for name, runs in rows.items():
        print(f"| {name} | {statistics.median(r.rate for r in runs):,.0f} | "
              f"{statistics.median(r.p50_ms for r in runs):.2f} | {statistics.median(r.p99_ms for r in runs):.1f} | "
              f"{sum(r.errors for r in runs)} |")
    if plan_ratio:
        print(f"\nplans at 32 clients, batching on / off, per repeat: {', '.join(f'{x:.2f}' for x in plan_ratio)}"
              f" (median {statistics.median(plan_ratio):.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
