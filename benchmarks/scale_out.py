"""Scale-out: the store backends and deployments side by side, and what one Python process gets from the client.

    python benchmarks/scale_out.py [--seconds 5] [--repeats 2] [--only stores|client|costs]
                                   [--out benchmarks/results/scale_out]

Three parts, each setting started fresh (``deploy.local``: throwaway PostgreSQL, replicas, HAProxy), back to back:

- ``stores``: plans/s (wrk, 50 candidates, 32 connections) and steps/s (wrk, 32 served episodes, one connection
  each, closed loop), each after 2 s of the same load unmeasured, on SQLite with 1 and 2 workers, and on
  PostgreSQL with 1 and 2 replicas behind HAProxy. SQLite's 2 workers behind the same HAProxy too: on shared
  cores the proxy's own CPU is part of the replicas' loss, and this row tells it apart from the store's.
- ``client``: steps/s over 32 episodes from one Python process with the project's client, per way in: one call
  per step (the async client, 32 at once), ``step_many`` (all 32 per call; and two calls of 16 in flight), the
  stream (all 32 per round; and two sockets of 16), on SQLite with 1 and 2 workers; then the stream paced at
  2,000 steps/s: each step's latency from send to answer.
- ``costs``: what each store call costs in-process, per backend (µs): the store's cost per request.

The machine's speed drifts by tens of percent within minutes: the tables give medians over the repeats, and the
settings of one repeat run back to back. wrk, the client and the server share the machine's cores.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import tempfile
import time
import uuid
from collections.abc import Awaitable, Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from service_wrk import step_script, wrk  # noqa: E402  (the sibling benchmark's wrk runner)

from clients import AsyncPlannerClient, PlannerClient  # noqa: E402
from deploy.local import Haproxy, LocalPostgres, ServiceProcess, replicated  # noqa: E402
from service.records import EpisodeRecord, PlanRecord  # noqa: E402
from service.schemas.plan import Candidate  # noqa: E402
from service.store import SqliteStore, Store  # noqa: E402
from service.store.postgres import PostgresStore  # noqa: E402
from sim.domains import DOMAINS  # noqa: E402
from sim.policies.common import ObservationReader  # noqa: E402

WAYPOINTS = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()
READER = ObservationReader.for_domain(DOMAINS["prisoner_escape"])


def _observation(k: int) -> np.ndarray:
    obs = np.zeros(READER.size)
    obs[READER.position_slice] = np.array([2300 - (k % 300), 2200 - (k % 100)]) / READER.scale
    return obs


# ------------------------------------------------------------------------------------------------ deployments
@contextmanager
def deployment(name: str) -> Iterator[str]:
    """The URL a client uses for this setting, everything stopped on exit."""
    if name.startswith("sqlite"):
        server = ServiceProcess(Path(tempfile.mkdtemp(prefix="drp-scale-")), workers=int(name.split("-")[1]))
        try:
            server.wait_ready()
            if not name.endswith("proxy"):
                yield server.url
                return
            proxy = Haproxy([server.url])  # the same hop as the replicas', in front of the SQLite workers
            try:
                proxy.wait_ready()
                yield proxy.url
            finally:
                proxy.stop()
        finally:
            server.stop()
        return
    env = {"DRP_STORE_SYNCHRONOUS_COMMIT": "false"} if name.endswith("async-2") else {}
    with replicated(int(name[-1]), **env) as (_, _, proxy):
        yield proxy.url


SETTINGS = {"sqlite-1": "SQLite, 1 worker", "sqlite-2": "SQLite, 2 workers",
            "sqlite-2-proxy": "SQLite, 2 workers behind HAProxy",
            "postgres-1": "PostgreSQL, 1 replica behind HAProxy", "postgres-2": "PostgreSQL, 2 replicas behind HAProxy",
            "postgres-async-2": "PostgreSQL, 2 replicas behind HAProxy, DRP_STORE_SYNCHRONOUS_COMMIT=false"}


WARM_UP_S = 2.0  # wrk's unmeasured run before each measured one
DRAIN_S = 0.5  # after it, for the requests it left in flight


def stores_part(seconds: float) -> dict[str, dict[str, float]]:
    out = {}
    for name in SETTINGS:
        with deployment(name) as url:
            # warmed first: each replica fills its own caches (the classical route's searches, the costmaps), and
            # within a few seconds' measurement that start-up is a share that grows with the number of replicas
            wrk(url, HERE / "wrk" / "plan.lua", 1, 32, WARM_UP_S)
            plans = wrk(url, HERE / "wrk" / "plan.lua", 1, 32, seconds)
            script = step_script(url, 0.0)
            wrk(url, script, 32, 32, WARM_UP_S)
            # wrk quits with a step of each episode in flight, which the server still applies: without a pause, the
            # measured run's first step of an episode can race it and get the 409 of a concurrent step
            time.sleep(DRAIN_S)
            steps = wrk(url, script, 32, 32, seconds)
            script.unlink()
        out[name] = {"plans_per_s": plans.rate, "plans_p50_ms": plans.p50_ms, "plan_errors": plans.errors,
                     "steps_per_s": steps.rate, "steps_p50_ms": steps.p50_ms, "step_errors": steps.errors}
        print(f"  {name}: {plans.rate:,.0f} plans/s, {steps.rate:,.0f} steps/s", file=sys.stderr)
    return out


# ------------------------------------------------------------------------------------------------ the client
def _episodes(url: str, n: int = 32) -> list[str]:
    with PlannerClient(url) as c:
        return [c.create_episode("prisoner_escape", waypoints=WAYPOINTS, seed=k).episode_id for k in range(n)]


def _closed_loop(seconds: float, round_: Callable[[int], int]) -> float:
    t0, n, k = time.perf_counter(), 0, 0
    while time.perf_counter() - t0 < seconds:
        n += round_(k)
        k += 1
    return n / (time.perf_counter() - t0)


def _async_loops(url: str, parts: list[list[str]], seconds: float,
                 loop: Callable[[AsyncPlannerClient, list[str], Callable[[], bool]], Awaitable[int]]) -> float:
    """Steps/s of ``loop(client, part, running)`` run concurrently for each part, on one async client."""
    async def run() -> float:
        async with AsyncPlannerClient(url) as c:
            t0 = time.perf_counter()
            done = await asyncio.gather(*(loop(c, part, lambda: time.perf_counter() - t0 < seconds)
                                          for part in parts))
            return sum(done) / (time.perf_counter() - t0)

    return asyncio.run(run())


def per_step(url: str, eps: list[str], seconds: float) -> float:
    async def one(c: AsyncPlannerClient, part: list[str], running: Callable[[], bool]) -> int:
        k = 0
        while running():
            await c.step(part[0], _observation(k))
            k += 1
        return k

    return _async_loops(url, [[e] for e in eps], seconds, one)


def step_many(url: str, eps: list[str], seconds: float, client: PlannerClient | None = None) -> float:
    with client or PlannerClient(url) as c:
        return _closed_loop(seconds, lambda k: len(c.step_many([(e, _observation(k)) for e in eps])))


def step_many_httpx(url: str, eps: list[str], seconds: float) -> float:
    """As ``step_many``, through httpx (a custom transport turns the client's keep-alive connection off)."""
    import httpx

    return step_many(url, eps, seconds, PlannerClient(url, transport=httpx.HTTPTransport()))


def step_many_two(url: str, eps: list[str], seconds: float) -> float:
    async def half(c: AsyncPlannerClient, part: list[str], running: Callable[[], bool]) -> int:
        done = k = 0
        while running():
            done += len(await c.step_many([(e, _observation(k)) for e in part]))
            k += 1
        return done

    return _async_loops(url, [eps[:16], eps[16:]], seconds, half)


def stream(url: str, eps: list[str], seconds: float) -> float:
    with PlannerClient(url) as c, c.stream() as s:
        return _closed_loop(seconds, lambda k: len(s.step_many([(e, _observation(k)) for e in eps])))


def stream_two(url: str, eps: list[str], seconds: float) -> float:
    async def half(c: AsyncPlannerClient, part: list[str], running: Callable[[], bool]) -> int:
        done = k = 0
        async with c.stream() as s:
            while running():
                done += len(await s.step_many([(e, _observation(k)) for e in part]))
                k += 1
        return done

    return _async_loops(url, [eps[:16], eps[16:]], seconds, half)


def paced(url: str, eps: list[str], seconds: float, rate: float = 2000.0) -> dict[str, float]:
    """The stream at an offered rate: one observation every 1/rate s, round-robin over the episodes, each
    episode's next one only after its previous answer came (as a simulator steps); latency = send to answer."""
    async def run() -> dict[str, float]:
        async with AsyncPlannerClient(url) as c, c.stream() as s:
            sent: list[float] = []
            latencies: list[float] = []
            waiting = {e: asyncio.Event() for e in eps}
            for e in eps:
                waiting[e].set()
            t0 = time.perf_counter()

            async def receive() -> None:
                while True:
                    got = await s.receive()
                    latencies.append(time.perf_counter() - sent[len(latencies)])
                    waiting[got.episode_id].set()

            receiver = asyncio.create_task(receive())
            k = 0
            while time.perf_counter() - t0 < seconds:
                due = t0 + k / rate
                if (wait := due - time.perf_counter()) > 0:
                    await asyncio.sleep(wait)
                e = eps[k % len(eps)]
                await waiting[e].wait()
                waiting[e].clear()
                sent.append(time.perf_counter())
                await s.send(e, _observation(k))
                k += 1
            while len(latencies) < len(sent):
                await asyncio.sleep(0.01)
            receiver.cancel()
            ms = np.array(latencies) * 1e3
            return {"offered_per_s": rate, "achieved_per_s": len(sent) / (time.perf_counter() - t0),
                    "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99))}

    return asyncio.run(run())


WAYS = {"per_step": ("one call per step (async client, 32 at once)", per_step),
        "step_many": ("step_many, 32 per call", step_many),
        "step_many_httpx": ("step_many, 32 per call, through httpx", step_many_httpx),
        "step_many_two": ("step_many, two calls of 16 in flight", step_many_two),
        "stream": ("stream, 32 per round", stream),
        "stream_two": ("stream, two sockets of 16", stream_two)}


def client_part(seconds: float) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for name in ("sqlite-1", "sqlite-2"):
        with deployment(name) as url:
            eps = _episodes(url)
            out[name] = {way: fn(url, eps, seconds) for way, (_, fn) in WAYS.items()}
            out[name]["paced"] = paced(url, _episodes(url), seconds)
        print(f"  {name}: " + ", ".join(f"{w} {v:,.0f}" for w, v in out[name].items() if w != "paced"),
              file=sys.stderr)
    return out


# ------------------------------------------------------------------------------------------------ store costs
def _time(fn: Callable[[], object], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def store_costs(store: Store) -> dict[str, float]:
    """µs per call of what a request does to the store."""
    best = Candidate(waypoints=[(float(x), float(y)) for x, y in WAYPOINTS], hideout_index=0, cost=1.0,
                     length=2000.0, valid=True)
    rng = np.random.default_rng(0)
    # 16 different paths of 10 waypoints, as the service stores: about 3 kB of JSON that compresses as little as a
    # real plan's (16 copies of one path would shrink to a tenth and flatter the compression)
    drawn = [np.round(rng.uniform(0, 2428, (16, 10, 2)), 2).tolist() for _ in range(64)]

    def plans(n: int) -> list[PlanRecord]:
        return [PlanRecord(uuid.uuid4().hex, "prisoner_escape", {"start": [2300, 2200]}, "c", 1, best, seed=0,
                           candidate_paths=drawn[k % len(drawn)]) for k in range(n)]

    eps = [EpisodeRecord(uuid.uuid4().hex, "prisoner_escape", "global", [tuple(p) for p in WAYPOINTS], 1, False,
                         "sac", 0, k, False, datetime.now(UTC).isoformat()) for k in range(32)]
    for e in eps:
        store.put_episode(e)
    state = {e.episode_id: e for e in eps}

    def advance(n: int) -> None:
        batch = [state[e.episode_id] for e in eps[:n]]
        nxt = [replace(e, steps=e.steps + 1) for e in batch]
        store.advance_episodes([(e.steps, x) for e, x in zip(batch, nxt, strict=True)],
                               positions=[(1200.0, 900.0)] * n)
        state.update({x.episode_id: x for x in nxt})

    ids = [e.episode_id for e in eps]
    return {"plan, 1 a commit": _time(lambda: store.put_plans(plans(1)), 200),
            "plans, 32 a commit (per plan)": _time(lambda: store.put_plans(plans(32)), 30) / 32,
            "episode read": _time(lambda: store.get_episode(ids[0]), 500),
            "32 episodes read (per episode)": _time(lambda: store.get_episodes(ids), 200) / 32,
            "step, 1 a commit": _time(lambda: advance(1), 300),
            "steps, 32 a commit (per step)": _time(lambda: advance(32), 100) / 32,
            "costmap version check": _time(lambda: store.costmap_version("none"), 500)}


def thread_costs() -> dict[str, float]:
    """µs of wall and of CPU per pass of an actor-sized MLP (32 rows) in a new thread, with and without torch's
    thread count set in that thread (what the batch threads now do): the CPU beyond the wall is OpenMP spinning."""
    import threading

    import torch

    torch.set_num_threads(1)
    net = torch.nn.Sequential(torch.nn.Linear(37, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256), torch.nn.ReLU(),
                              torch.nn.Linear(256, 4))
    x = torch.zeros(32, 37)
    out: dict[str, float] = {}

    def run(label: str, setup: bool) -> None:
        if setup:
            torch.set_num_threads(1)
        c0, t0 = time.thread_time(), time.perf_counter()
        with torch.inference_mode():
            for _ in range(2000):
                net(x)
        out[f"{label}: wall"] = (time.perf_counter() - t0) / 2000 * 1e6
        out[f"{label}: CPU of the process"] = 0.0  # filled below from the process clock
        out[f"{label}: CPU of the thread"] = (time.thread_time() - c0) / 2000 * 1e6

    for label, setup in (("thread without setup", False), ("thread with setup", True)):
        p0 = time.process_time()
        t = threading.Thread(target=run, args=(label, setup))
        t.start()
        t.join()
        out[f"{label}: CPU of the process"] = (time.process_time() - p0) / 2000 * 1e6
    return out


def costs_part() -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {"threads": thread_costs()}
    with tempfile.TemporaryDirectory() as d:
        sqlite = SqliteStore(Path(d) / "service.sqlite3")
        out["sqlite"] = store_costs(sqlite)
        sqlite.close()
    pg = LocalPostgres().start()
    try:
        store = PostgresStore(pg.url)
        out["postgres"] = store_costs(store)
        store.close()
    finally:
        pg.stop()
    return out


# ------------------------------------------------------------------------------------------------ tables
def _median(runs: list[dict], *keys: str) -> float:
    values = []
    for r in runs:
        for k in keys:
            r = r[k]
        values.append(r)
    return statistics.median(values)


def tables(runs: list[dict]) -> str:
    lines = []
    stores = [r["stores"] for r in runs if "stores" in r]
    if stores:
        lines += ["| setting | plans/s ↑ | plan p50 ms ↓ | steps/s ↑ | step p50 ms ↓ | errors |",
                  "|---|---|---|---|---|---|"]
        for name, label in SETTINGS.items():
            plans, steps = _median(stores, name, "plans_per_s"), _median(stores, name, "steps_per_s")
            errors = sum(s[name]["plan_errors"] + s[name]["step_errors"] for s in stores)
            lines.append(f"| {label} | {plans:,.0f} | {_median(stores, name, 'plans_p50_ms'):.1f} | {steps:,.0f} | "
                         f"{_median(stores, name, 'steps_p50_ms'):.2f} | {errors} |")
        def ratio(name: str, base: str, key: str) -> str:
            # per repeat, then the median: the two settings of one repeat ran minutes apart, the repeats maybe an
            # hour apart, and the machine's speed drifts in between
            per = [s[name][key] / s[base][key] for s in stores]
            spread = f" ({min(per):.0%}-{max(per):.0%})" if len(per) > 1 else ""
            return f"{statistics.median(per):.0%}{spread}"

        lines += ["", "PostgreSQL behind HAProxy against SQLite (medians of the repeats' ratios, their range in "
                  f"brackets): plans {ratio('postgres-1', 'sqlite-1', 'plans_per_s')} (1 replica vs 1 worker), "
                  f"{ratio('postgres-2', 'sqlite-2', 'plans_per_s')} (2 replicas vs 2 workers); steps "
                  f"{ratio('postgres-1', 'sqlite-1', 'steps_per_s')}, {ratio('postgres-2', 'sqlite-2', 'steps_per_s')}."
                  " Against SQLite's 2 workers behind the same proxy (the store's share alone): plans "
                  f"{ratio('postgres-2', 'sqlite-2-proxy', 'plans_per_s')}, steps "
                  f"{ratio('postgres-2', 'sqlite-2-proxy', 'steps_per_s')}; with asynchronous commits plans "
                  f"{ratio('postgres-async-2', 'sqlite-2-proxy', 'plans_per_s')}, steps "
                  f"{ratio('postgres-async-2', 'sqlite-2-proxy', 'steps_per_s')}.", ""]
    clients = [r["client"] for r in runs if "client" in r]
    if clients:
        lines += ["| way in (one Python process, 32 episodes) | SQLite, 1 worker: steps/s ↑ | 2 workers: steps/s ↑ |",
                  "|---|---|---|"]
        for way, (label, _) in WAYS.items():
            lines.append(f"| {label} | {_median(clients, 'sqlite-1', way):,.0f} | "
                         f"{_median(clients, 'sqlite-2', way):,.0f} |")
        lines += ["", "| stream paced at 2,000 steps/s | achieved/s | p50 ms ↓ | p99 ms ↓ |", "|---|---|---|---|"]
        for name in ("sqlite-1", "sqlite-2"):
            lines.append(f"| {SETTINGS[name]} | {_median(clients, name, 'paced', 'achieved_per_s'):,.0f} | "
                         f"{_median(clients, name, 'paced', 'p50_ms'):.2f} | "
                         f"{_median(clients, name, 'paced', 'p99_ms'):.2f} |")
        lines.append("")
    costs = [r["costs"] for r in runs if "costs" in r]
    if costs and "threads" in costs[0]:
        lines += ["| actor-sized MLP pass, 32 rows, in a new thread | µs |", "|---|---|"]
        lines += [f"| {n} | {_median(costs, 'threads', n):,.0f} |" for n in costs[0]["threads"]]
        lines.append("")
    if costs:
        names = list(costs[0]["sqlite"])
        lines += ["| store call (in-process) | SQLite µs ↓ | PostgreSQL µs ↓ |", "|---|---|---|"]
        lines += [f"| {n} | {_median(costs, 'sqlite', n):,.0f} | {_median(costs, 'postgres', n):,.0f} |"
                  for n in names]
        lines.append("")
    speeds = [r["reference_ms"] for r in runs if "reference_ms" in r]
    if speeds:
        lines += ["The machine's speed at the start and end of each repeat (`reference_ms`: a fixed piece of "
                  "pure-Python work, ms, lower is faster): "
                  + "; ".join(f"repeat {k + 1}: {a:.1f} / {b:.1f}" for k, (a, b) in enumerate(speeds)) + ".", ""]
    return "\n".join(lines)


def reference_ms() -> float:
    """The machine's speed now: a fixed piece of pure-Python work (the interpreter's share dominates the service's
    requests), the median of 5 timings in ms, lower when faster. It shows which repeats ran in one of the machine's
    slow stretches; it is not part of any setting's figure."""
    def work() -> float:
        t0 = time.perf_counter()
        total = 0
        for i in range(300_000):
            total += i * i % 7
        return (time.perf_counter() - t0) * 1e3

    return statistics.median(work() for _ in range(5))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--only", choices=["stores", "client", "costs"], action="append")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "scale_out")
    args = parser.parse_args()
    parts = args.only or ["stores", "client", "costs"]
    runs = []
    for rep in range(args.repeats):
        print(f"repeat {rep + 1}/{args.repeats}", file=sys.stderr)
        run: dict = {"reference_ms": [reference_ms()]}
        if "stores" in parts:
            run["stores"] = stores_part(args.seconds)
        if "client" in parts:
            run["client"] = client_part(args.seconds)
        if "costs" in parts:
            run["costs"] = costs_part()
        run["reference_ms"].append(reference_ms())
        runs.append(run)
    table = tables(runs)
    print(f"\n{args.repeats} repeats of {args.seconds:g} s per row; medians\n\n{table}")
    args.out.mkdir(parents=True, exist_ok=True)
    name = "" if len(parts) == 3 else "_" + "_".join(parts)  # a partial run does not replace the full tables
    only = "".join(f" --only {p}" for p in parts) if name else ""
    (args.out / f"runs{name}.json").write_text(json.dumps(runs, indent=1))
    (args.out / f"table{name}.md").write_text(f"`python benchmarks/scale_out.py --seconds {args.seconds:g} --repeats "
                                              f"{args.repeats}{only}` ({datetime.now(UTC):%Y-%m-%d}; medians)"
                                              f"\n\n{table}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
