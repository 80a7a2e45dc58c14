"""Where a plan's time goes: its FLOPs, this machine's matmul ceilings at the planner's shapes, and, per stage of an
in-process and a served plan, the microseconds spent (py-spy) beside what the stage's products would cost at the
ceiling. Then the speed goals of a plan.

    python benchmarks/plan_roofline.py [--plans 1500] [--seconds 6] [--repeats 2] [--precision fp32]

1. **FLOPs of one plan** (50 paths over 3 hideouts, the shipped Prisoner planner): torch's ``FlopCounterMode``
   around the denoiser's calls of one plan (the condition rows once, then the samples at every step).
2. **Ceilings**: ``torch.addmm`` at each product shape of a plan, one thread, fp32 and bf16, as GFLOP/s; and a
   large (1600 x 256) @ (256 x 256) product for the machine's peak.
3. **Stages**: ``py-spy record --nonblocking`` (no pauses of the process it samples) over a child process that
   plans ``--plans`` times in a row, and over the server (``python -m service``, one worker) while wrk sends plans
   from 1 client and then from 32. Each sample goes to the stage of its innermost frame in this repository
   (``stage_of``); a stage's µs per plan = its share of the samples x the CPU time per plan. The network's rows
   also give the time their products would take at the ceiling of their shape.
4. **Speed**: 50 paths in-process (median of ``--plans``), and plans/s and p50 under wrk with 1 and 32 clients, 1
   and 2 workers (benchmarks/wrk/plan.lua: 50 candidates, 3 hideouts), without the profiler attached.

Writes ``benchmarks/results/plan_roofline/roofline.md`` and ``runs.json``. Needs wrk and py-spy (root, or
ptrace allowed, to attach to the server).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from sim.machine import cpu_model

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from service_wrk import close, server, wrk  # noqa: E402

import models  # noqa: E402  (run as a script from the repository)
from models.dataset import episode_conditions  # noqa: E402
from models.diffusion.planner import DiffusionPlanner, native_bf16  # noqa: E402
from sim.domains import get_domain  # noqa: E402

DOMAIN = "prisoner_escape"
SAMPLES = 50
WARM = 20  # plans before the timed ones
RATE = 500  # py-spy samples per second and thread (each sample stands for 1 / RATE s of a running thread)
OUT = ROOT / "benchmarks" / "results" / "plan_roofline"
PY_SPY = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))


# ------------------------------------------------------------------------------------------------ FLOPs, ceilings
def plan_products(planner: DiffusionPlanner) -> list[tuple[str, int, int, int, int]]:
    """(name, rows, inner, outer, calls per plan) of every product of one plan of SAMPLES paths (the condition rows
    padded as the network pads them)."""
    c = planner.model.config
    steps = int(planner.scheduler.timesteps.numel())
    cond_rows = -(-steps // planner.model.min_rows) * planner.model.min_rows
    w = c.num_waypoints * 2
    return [("condition MLP", cond_rows, c.cond_dim + c.time_dim, c.hidden, 1),
            ("condition input share", cond_rows, c.cond_dim, c.hidden, 1),
            ("FiLM", cond_rows, c.hidden, 2 * c.hidden, c.blocks),
            ("sample input", SAMPLES, w, c.hidden, steps),
            ("block fc1, fc2", SAMPLES, c.hidden, c.hidden, 2 * c.blocks * steps),
            ("sample output", SAMPLES, c.hidden, w, steps)]


def counted_flops(planner: DiffusionPlanner, start: np.ndarray, hideouts: np.ndarray) -> int:
    """torch's own count of one plan's FLOPs (the eager module: the same operations as the scripted graph)."""
    from torch.utils.flop_counter import FlopCounterMode

    graph = planner.graph
    planner.graph = planner.model  # the eager module, whose operations the counter sees one by one
    try:
        with FlopCounterMode(display=False) as counter:
            planner.sample(start, hideouts, SAMPLES, seed=0)
    finally:
        planner.graph = graph
    return int(counter.get_total_flops())


def addmm_gflops(rows: int, inner: int, outer: int, dtype: torch.dtype, seconds: float = 0.3) -> float:
    a, w, b = torch.randn(rows, inner, dtype=dtype), torch.randn(inner, outer, dtype=dtype), torch.randn(outer,
                                                                                                         dtype=dtype)
    for _ in range(20):
        torch.addmm(b, a, w)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(50):
            torch.addmm(b, a, w)
        n += 50
    return 2 * rows * inner * outer * n / (time.perf_counter() - t0) / 1e9


# ------------------------------------------------------------------------------------------------ stages
def _line_of(func: object, text: str) -> int:
    lines, first = inspect.getsourcelines(func)  # type: ignore[arg-type]
    return first + next(i for i, line in enumerate(lines) if text in line)


NETWORK_LINES = {_line_of(DiffusionPlanner.denoise, "self.graph.conditioning("): "network: condition rows",
                 _line_of(DiffusionPlanner.denoise, "self.graph.from_conditioning("): "network: samples"}
BY_FUNCTION = [
    (r"PathGeometry\.(inpaint|project)|_project_land", "sampler: inpaint and project"),
    (r"DiffusionScheduler\.|denoise\.<locals>\.noise", "sampler: noise and scheduler step"),
    (r"PathGeometry\.repair", "sampler: repair"),
    (r"PathGeometry\.(clearance|cells|normalise|valid)", "sampler: validity check"),
    (r"DiffusionPlanner\.|_Job\.|PathGeometry\.", "sampler: bookkeeping"),
    (r"path_costs|path_pixels|Planning\.score", "service: scoring on the costmap"),
    (r"costmap_planner\.py|route_surface|ClassicalProposer", "service: classical route (auto)"),
    (r"put_plans|SqliteStore|PostgresStore|fast_json", "service: commit"),
    (r"blocked_by|candidate|rank|distinct|best_each|Planning\.plan_batch|PlanRecord", "service: ranking and records"),
    (r"MicroBatcher|batching", "service: micro-batching"),
    (r"fastlane\.py.*_plan \(|^_plan ", "service: answer JSON"),
    (r"parse_body|validation\.py", "service: request parsing"),
    (r"Planning\.plan |Planning\.plan$|Planning\.earlier|Planning\.outside|Costmaps|costmaps\.py|parse_point|"
     r"served_models|training_support", "service: request checks"),
    (r"connections\.py", "HTTP (uvicorn)"),
    (r"fastlane|telemetry|Telemetry", "service: fast lane and telemetry"),
]
# Where a thread waits, whatever py-spy's idle test says: a pool thread on its queue, the event loop in uvloop's C
# poll (its innermost Python frame is asyncio's runner), a condition variable.
IDLE = re.compile(r"^_worker \(concurrent/futures/thread\.py|^Runner\.run \(asyncio/runners\.py|"
                  r"^(Condition\.)?wait \(threading\.py|^select \(selectors\.py")


def stage_of(frames: list[str]) -> str | None:
    """The stage of one py-spy stack (outermost frame first): by its innermost frame in this repository; None for a
    thread that waits."""
    if frames and IDLE.match(frames[-1]):
        return None
    for frame in reversed(frames):
        if not any(f"{top}/" in frame for top in ("models", "service", "sim", "clients", "deploy")):
            continue
        if "DiffusionPlanner.denoise (" in frame:
            line = int(frame.rsplit(":", 1)[1].rstrip(")"))
            if line in NETWORK_LINES:
                return NETWORK_LINES[line]
        for pattern, stage in BY_FUNCTION:
            if re.search(pattern, frame):
                return stage
        return "other code of this repository"
    inner = frames[-1] if frames else ""
    if any(k in inner for k in ("uvicorn", "h11", "httptools", "starlette")):
        return "HTTP (uvicorn)"
    if "asyncio" in inner or "selectors" in inner:
        return "event loop"
    return "other (libraries, interpreter)"


def stage_shares(raw: Path, keep: str | None = None) -> tuple[Counter[str], int]:
    """Samples per stage of a py-spy raw (collapsed) file; ``keep``: only stacks containing it."""
    counts: Counter[str] = Counter()
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or (keep and keep not in stack):
            continue
        stage = stage_of(stack.split(";"))
        if stage is not None:
            counts[stage] += int(n)
    return counts, sum(counts.values())


CHILD = f"""
import os, sys, time, numpy as np, torch
sys.path.insert(0, os.getcwd())  # the code of the tree it runs in (--against), not the installed one
import models
from models.dataset import episode_conditions
from sim.domains import get_domain
torch.set_num_threads(1)
n, precision = int(sys.argv[1]), sys.argv[2]
planner = models.load_planner({DOMAIN!r}, **({{}} if precision == "fp32" else {{"precision": precision}}))
starts, hideouts, _ = episode_conditions(get_domain({DOMAIN!r}), np.arange(20_000, 20_100))
torch.set_num_threads(1)  # again: the engine's parallel kernels (numba's OpenMP layer) set OpenMP's count to theirs
for r in range({WARM}):
    planner.sample(starts[r], hideouts[r], {SAMPLES}, seed=r)
times = []
cpu0 = time.process_time()
for r in range(n):
    t0 = time.perf_counter()
    planner.sample(starts[r % 100], hideouts[r % 100], {SAMPLES}, seed=r)
    times.append(time.perf_counter() - t0)
print("RESULT", np.median(times) * 1e3, (time.process_time() - cpu0) / n * 1e6)
"""


def in_process(plans: int, precision: str, profile: bool, tree: Path = ROOT) -> dict:
    """Median ms of one plan, CPU µs per plan and (``profile``) the stages' samples of a child process (running the
    code of ``tree``)."""
    with tempfile.TemporaryDirectory() as tmp:
        script, raw = Path(tmp) / "plans.py", Path(tmp) / "raw.txt"
        script.write_text(CHILD)
        cmd = [sys.executable, str(script), str(plans), precision]
        if profile:
            cmd = [PY_SPY, "record", "--nonblocking", "-r", str(RATE), "-f", "raw", "-o", str(raw), "--", *cmd]
        out = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, check=True).stdout
        median_ms, cpu_us = map(float, re.search(r"^RESULT (\S+) (\S+)$", out, re.M).groups())  # type: ignore[union-attr]
        result: dict = {"median_ms": median_ms, "cpu_us_per_plan": cpu_us}
        if profile:
            counts, _ = stage_shares(raw, keep="sample_many")
            result["stages"] = {k: v / RATE / (plans + WARM) * 1e6 for k, v in counts.items()}
    return result


def served_profile(clients: int, seconds: float) -> dict:
    """Stages of the server's CPU time per plan while wrk keeps ``clients`` plans in flight."""
    srv = server(True)
    try:
        wrk(srv.url, HERE / "wrk" / "plan.lua", 1, clients, 2)  # warm: numba caches, route caches
        with tempfile.TemporaryDirectory() as tmp:
            raw = Path(tmp) / "raw.txt"
            spy = subprocess.Popen([PY_SPY, "record", "--nonblocking", "-r", str(RATE), "-f", "raw", "-o", str(raw),
                                    "-d", str(int(seconds) + 1), "--pid", str(srv.proc.pid)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            time.sleep(0.5)
            cpu0 = _cpu_seconds(srv.proc.pid)
            run = wrk(srv.url, HERE / "wrk" / "plan.lua", 1, clients, seconds)
            cpu = _cpu_seconds(srv.proc.pid) - cpu0
            spy.wait(60)
            counts, _ = stage_shares(raw)
        plans = run.rate * seconds
        return {"clients": clients, "plans_per_s": run.rate, "p50_ms": run.p50_ms, "cpu_us_per_plan": cpu / plans * 1e6,
                "stages": {k: v / RATE / plans * 1e6 for k, v in counts.items()}}
    finally:
        close(srv)


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def served_speed(seconds: float) -> dict[str, dict]:
    rows = {}
    for workers in (1, 2):
        srv = server(True, workers)
        try:
            wrk(srv.url, HERE / "wrk" / "plan.lua", 1, 8, 2)  # warm
            for clients in (1, 32):
                run = wrk(srv.url, HERE / "wrk" / "plan.lua", 1, clients, seconds)
                rows[f"{workers} worker(s), {clients} client(s)"] = {"plans_per_s": run.rate, "p50_ms": run.p50_ms,
                                                                   "p99_ms": run.p99_ms, "errors": run.errors}
        finally:
            close(srv)
    return rows


SERVED_ROWS = """
import sys
sys.path.insert(0, "benchmarks")
import service_wrk as sw
import httpx
srv = sw.server(True, 1)
try:
    # a first plan compiles what the tree's numba cache lacks (a fresh worktree has none), then wrk warms up
    first = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623]], "num_samples": 50}
    httpx.post(srv.url + "/v1/plan", json=first, timeout=300).raise_for_status()
    sw.wrk(srv.url, sw.HERE / "wrk" / "plan.lua", 1, 8, 2)
    for clients in (1, 32):
        run = sw.wrk(srv.url, sw.HERE / "wrk" / "plan.lua", 1, clients, float(sys.argv[1]))
        print("ROW", clients, run.rate, run.p50_ms)
finally:
    sw.close(srv)
"""


def against(commit: str, rounds: int, seconds: float, plans: int) -> str:
    """This tree and ``commit`` (a temporary git worktree) alternately, ``rounds`` times: served plans with 1 and 32
    clients (one worker) and 50 paths in-process, each tree's own code."""
    with tempfile.TemporaryDirectory(prefix="drp-against-") as tmp:
        other = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", str(other), commit], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            rows: dict[str, list[list[float]]] = {"this tree": [], commit: []}
            for r in range(rounds):
                print(f"round {r + 1}/{rounds}", file=sys.stderr)
                for name, tree in (("this tree", ROOT), (commit, other)):
                    out = subprocess.run([sys.executable, "-c", SERVED_ROWS, str(seconds)], cwd=tree, check=True,
                                         capture_output=True, text=True).stdout
                    served = [line.split()[2:] for line in out.splitlines() if line.startswith("ROW ")]
                    local = in_process(plans, "fp32", profile=False, tree=tree)["median_ms"]
                    rows[name].append([float(served[0][0]), float(served[0][1]), float(served[1][0]), local])
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(other)], cwd=ROOT, capture_output=True)
    lines = [f"This tree against commit {commit}, alternately, {rounds} rounds (one worker; wrk {seconds:g} s per "
             f"row; `python benchmarks/plan_roofline.py --against {commit}`):\n",
             "| round | tree | 1 client plans/s | 1 client p50 ms | 32 clients plans/s | 50 paths in-process ms |",
             "|---|---|---|---|---|---|"]
    for r in range(rounds):
        for name in rows:
            a, b, c, d = rows[name][r]
            lines.append(f"| {r + 1} | {name} | {a:.0f} | {b:.2f} | {c:.0f} | {d:.2f} |")
    for name in rows:
        med = [statistics.median(v[i] for v in rows[name]) for i in range(4)]
        lines.append(f"| median | {name} | {med[0]:.0f} | {med[1]:.2f} | {med[2]:.0f} | {med[3]:.2f} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------ report
def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plans", type=int, default=1500, help="plans per in-process run")
    parser.add_argument("--seconds", type=float, default=6.0, help="per wrk run")
    parser.add_argument("--repeats", type=int, default=2, help="of the speed rows (medians)")
    parser.add_argument("--precision", default="fp32", help="the planner's precision for the stages and speeds")
    parser.add_argument("--against", metavar="COMMIT", help="only compare this tree with COMMIT, back to back "
                        "(writes against.md)")
    args = parser.parse_args()
    if shutil.which("wrk") is None:
        parser.error("wrk is not installed (apt-get install wrk)")
    if args.against:
        table = against(args.against, 3, args.seconds, args.plans)
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / "against.md").write_text(table)
        print(table)
        return 0
    torch.set_num_threads(1)
    planner = models.load_planner(DOMAIN, precision=args.precision)
    starts, hideouts, _ = episode_conditions(get_domain(DOMAIN), np.arange(20_000, 20_001))
    torch.set_num_threads(1)  # as in CHILD
    products = plan_products(planner)
    ceilings = {name: {d: addmm_gflops(m, k, n, dt) for d, dt in (("fp32", torch.float32), ("bf16", torch.bfloat16))}
                for name, m, k, n, _ in products}
    peak = {d: addmm_gflops(1600, 256, 256, dt) for d, dt in (("fp32", torch.float32), ("bf16", torch.bfloat16))}
    print("ceilings measured", file=sys.stderr)
    inproc = [in_process(args.plans, args.precision, profile=(r == 0)) for r in range(args.repeats)]
    print("in-process plans measured", file=sys.stderr)
    served = [served_profile(c, args.seconds) for c in (1, 32)]
    print("served plans profiled", file=sys.stderr)
    speeds = [served_speed(args.seconds) for _ in range(args.repeats)]
    runs = {"machine": {"processor": cpu_model(), "cpu_capability":
                        torch.backends.cpu.get_cpu_capability(), "native_bf16": native_bf16(),
                        "torch": torch.__version__, "cores": os.cpu_count()},
            "precision": args.precision, "counted_flops": counted_flops(planner, starts[0], hideouts[0]),
            "products": [{"name": n, "rows": m, "inner": k, "outer": o, "calls": c, "gflops": ceilings[n]}
                         for n, m, k, o, c in products],
            "peak_gflops": peak, "in_process": inproc, "served": served, "speed": speeds,
            "command": "python benchmarks/plan_roofline.py " + " ".join(sys.argv[1:]),
            "git_commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                         text=True).stdout.strip()}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "runs.json").write_text(json.dumps(runs, indent=1))
    report = render(runs)
    (OUT / "roofline.md").write_text(report)
    print(report)
    return 0


def render(runs: dict) -> str:
    m, prec = runs["machine"], runs["precision"]
    lines = [f"Machine: {m['processor']}, {m['cores']} cores, torch {m['torch']} (CPU capability "
             f"{m['cpu_capability']}, native bf16: {'yes' if m['native_bf16'] else 'no'}); one torch thread; "
             f"planner precision {prec}. `{runs['command']}` at commit {runs.get('git_commit', '?')}\n"]
    products = runs["products"]
    analytic = sum(2 * p["rows"] * p["inner"] * p["outer"] * p["calls"] for p in products)
    lines += [f"**FLOPs of one plan** ({SAMPLES} paths): {analytic / 1e6:.1f} M from the shapes below, "
              f"{runs['counted_flops'] / 1e6:.1f} M counted by torch's FlopCounterMode.\n",
              "| product | shape (rows x inner x outer) | calls per plan | MFLOP per plan | fp32 GFLOP/s | "
              "bf16 GFLOP/s "
              "| µs per plan at the ceiling |", "|---|---|---|---|---|---|---|"]
    at_ceiling = {"network: condition rows": 0.0, "network: samples": 0.0}
    for p in products:
        flops = 2 * p["rows"] * p["inner"] * p["outer"] * p["calls"]
        us = flops / (p["gflops"][prec] * 1e9) * 1e6
        at_ceiling["network: condition rows" if p["rows"] != SAMPLES else "network: samples"] += us
        lines.append(f"| {p['name']} | {p['rows']} x {p['inner']} x {p['outer']} | {p['calls']} | {flops / 1e6:.2f} | "
                     f"{p['gflops']['fp32']:.0f} | {p['gflops']['bf16']:.1f} | {us:.0f} |")
    pk = runs["peak_gflops"]
    lines.append(f"| (peak: 1600 x 256 x 256) | | | | {pk['fp32']:.0f} | {pk['bf16']:.1f} | |\n")
    inproc, served = runs["in_process"], runs["served"]
    cpu_in = statistics.median(r["cpu_us_per_plan"] for r in inproc)
    columns = [("in-process", cpu_in, inproc[0]["stages"])] + [
        (f"served, {s['clients']} client(s)", s["cpu_us_per_plan"], s["stages"]) for s in served]
    stages = sorted({k for _, _, st in columns for k in st}, key=lambda k: -max(st.get(k, 0) for _, _, st in columns))
    head = "| stage | " + " | ".join(f"{name} µs" for name, _, _ in columns) + " | µs at the matmul ceiling |"
    lines += [f"**Where a plan's CPU time goes** (py-spy's samples of running threads, each 1/{RATE} s, per plan; "
              "the served columns cover every thread of the server; 'not attributed' is the CPU time (from /proc) "
              "that no sample of Python code accounts for: uvloop's and httptools' C code under the event loop, "
              "waits counted as running):\n", head, "|---" * (head.count("|") - 1) + "|"]
    for k in stages:
        cells = " | ".join(f"{st.get(k, 0):.0f}" for _, cpu, st in columns)
        ceiling = f"{at_ceiling[k]:.0f}" if k in at_ceiling else "—"
        lines.append(f"| {k} | {cells} | {ceiling} |")
    lines.append("| not attributed | " + " | ".join(f"{cpu - sum(st.values()):.0f}" for _, cpu, st in columns)
                 + " | — |")
    lines.append("| **total CPU per plan** | " + " | ".join(f"**{cpu:.0f}**" for _, cpu, _ in columns) + f" | "
                 f"{sum(at_ceiling.values()):.0f} |\n")
    speed = runs["speed"]
    lines += ["**Speed** (medians of the repeats; wrk and the server share the 2 cores):\n",
              "| measure | value | goal |", "|---|---|---|",
              f"| 50 paths in-process, median ms | {statistics.median(r['median_ms'] for r in inproc):.2f} | ≤ 1.5 |"]
    for key in speed[0]:
        rate = statistics.median(s[key]["plans_per_s"] for s in speed)
        p50 = statistics.median(s[key]["p50_ms"] for s in speed)
        goal = "≥ 1,500 plans/s" if key == "2 worker(s), 32 client(s)" else ("p50 ≤ 3 ms" if key.endswith(
            " 1 client(s)") and key.startswith("1 ") else "")
        lines.append(f"| plans, {key}: plans/s, p50 ms | {rate:,.0f}, {p50:.2f} | {goal} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
