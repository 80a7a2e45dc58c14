"""Two API replicas on one PostgreSQL behind HAProxy, all real processes on loopback (``deploy.local``): what one
replica writes the other serves, one episode stepped through both counts every step once, and a replica killed
with SIGKILL under load loses no acknowledged write while the other goes on.

One test, in phases, because the cluster takes seconds to start and the last phase kills a replica."""

from __future__ import annotations

import json
import threading
import time

import httpx
import numpy as np

from deploy.local import replicated
from sim.domains import DOMAINS
from sim.policies.common import ObservationReader

WAYPOINTS = np.stack([np.linspace(2300, 323, 10), np.linspace(2200, 1623, 10)], axis=1).round().tolist()
READER = ObservationReader.for_domain(DOMAINS["prisoner_escape"])


def _obs(k: int) -> list[float]:
    obs = np.zeros(READER.size)
    obs[READER.position_slice] = np.array([2300 - 5 * k, 2200 - 2 * k]) / READER.scale
    return obs.tolist()


def _zone(zid: str, x: float) -> dict:
    return {"id": zid, "shape": "circle", "center": [x, 1200.0], "radius": 40.0, "cost": 0.8}


def test_two_replicas_behind_haproxy_share_one_store(tmp_path) -> None:
    with replicated(2) as (_, (first, second), proxy):
        one, two, via_proxy = httpx.Client(base_url=first.url), httpx.Client(base_url=second.url), \
            httpx.Client(base_url=proxy.url)
        # ---- a zone edited through one replica is seen through the other, at the same version
        r = one.post("/v1/costmaps/prisoner_escape-default/copy", json={"id": "shared"})
        assert r.status_code == 201, r.text
        r = one.post("/v1/costmaps/shared/zones", json=_zone("wall", 1000.0))
        assert r.status_code == 201, r.text
        seen = two.get("/v1/costmaps/shared").json()
        assert [z["id"] for z in seen["zones"]] == ["wall"] and seen["etag"] == r.headers["etag"]
        plan = two.post("/v1/plan", json={"domain": "prisoner_escape", "start": [2300, 2200],
                                          "hideouts": [[323, 1623]], "costmap_id": "shared", "seed": 1})
        assert plan.status_code == 200 and plan.json()["costmap_version"] == seen["version"]
        # an If-Match of the old version, sent to the other replica, is refused: the version is shared
        stale = two.post("/v1/costmaps/shared/zones", json=_zone("late", 900.0), headers={"If-Match": '"shared-v1"'})
        assert stale.status_code == 412

        # ---- one episode stepped alternately through both replicas keeps an exact count
        eid = one.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": WAYPOINTS, "seed": 3}
                       ).json()["episode_id"]
        for k in range(20):
            r = (one, two)[k % 2].post(f"/v1/episodes/{eid}/step", json={"observation": _obs(k)})
            assert r.status_code == 200 and r.json()["step"] == k + 1, r.text
        batched = two.post("/v1/episodes/step", json={"steps": [{"episode_id": eid, "observation": _obs(20)}]})
        assert batched.json()["results"][0]["step"]["step"] == 21
        assert one.get(f"/v1/episodes/{eid}").json()["steps"] == 21
        assert len(two.get(f"/v1/episodes/{eid}/trail").json()["positions"]) == 21

        # ---- through the proxy, one episode's steps reach one replica (it holds the episode's copy); plans spread
        def answered(route: str) -> list[float]:
            line = f'drp_requests_total{{method="POST",route="{route}",status="200"}} '
            return [sum(float(x.split(" ")[-1]) for x in c.get("/metrics").text.splitlines() if x.startswith(line))
                    for c in (one, two)]

        steps_before, plans_before = answered("/v1/episodes/{episode_id}/step"), answered("/v1/plan")
        for k in range(10):
            r = via_proxy.post(f"/v1/episodes/{eid}/step", json={"observation": _obs(21 + k)})
            assert r.status_code == 200 and r.json()["step"] == 22 + k, r.text
            assert via_proxy.post("/v1/plan", json={"domain": "prisoner_escape", "start": [2300, 2200],
                                                    "hideouts": [[323, 1623]], "seed": k}).status_code == 200
        steps = [a - b for a, b in zip(answered("/v1/episodes/{episode_id}/step"), steps_before, strict=True)]
        plans = [a - b for a, b in zip(answered("/v1/plan"), plans_before, strict=True)]
        assert sorted(steps) == [0, 10] and plans == [5, 5]

        # ---- SIGKILL one replica under load through the proxy: no acknowledged write is lost
        acknowledged: dict[str, list] = {"zones": [], "episodes": [], "steps": []}
        after_kill = threading.Event()
        acked_after_kill = [0]
        dropped: list[str] = []  # connections the proxy closed without an answer
        failed: list[tuple[int, str | None, str]] = []  # its 5xx answers
        stop = threading.Event()
        lock = threading.Lock()

        def writer(k: int) -> None:
            with httpx.Client(base_url=proxy.url, timeout=10) as c:
                n = 0
                while not stop.is_set():
                    n += 1
                    try:
                        if n % 3 == 0:
                            if n > 60:  # 20 zones a writer: the four stay under the costmap's 100
                                continue
                            zid = f"w{k}-{n}"
                            r = c.post("/v1/costmaps/shared/zones", json=_zone(zid, 400.0 + n % 50))
                            ok, record = r.status_code == 201, ("zones", zid)
                        elif n % 3 == 1:
                            r = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": WAYPOINTS})
                            ok, record = r.status_code == 201, ("episodes", r.json().get("episode_id")
                                                                if r.status_code == 201 else None)
                        else:
                            mine = [e for e in acknowledged["episodes"] if e.startswith(f"{k}:")] or None
                            if mine is None:
                                continue
                            target = mine[-1].split(":", 1)[1]
                            r = c.post(f"/v1/episodes/{target}/step", json={"observation": _obs(n)})
                            ok, record = r.status_code == 200, ("steps", (target, r.json().get("step")
                                                                          if r.status_code == 200 else None))
                    except httpx.HTTPError:
                        # not acknowledged: a request the killed replica never answered. On a kept-alive
                        # connection's later request HAProxy closes the connection without an answer, as a server
                        # closing an idle keep-alive connection would, so the client may retry (the typed client
                        # does, with its Idempotency-Key); a connection's first request gets the 502 (below)
                        continue
                    if not ok:
                        continue
                    with lock:
                        kind, value = record
                        acknowledged[kind].append(f"{k}:{value}" if kind == "episodes" else value)
                        if after_kill.is_set():
                            acked_after_kill[0] += 1

        def fresh_connections() -> None:  # one request per connection: each is its connection's first
            with httpx.Client(base_url=proxy.url, timeout=10, limits=httpx.Limits(max_keepalive_connections=0)) as c:
                while not stop.is_set():
                    try:
                        r = c.post("/v1/plan", json={"domain": "prisoner_escape", "start": [2300, 2200],
                                                     "hideouts": [[323, 1623]], "num_samples": 100})
                    except httpx.HTTPError as exc:
                        with lock:
                            dropped.append(repr(exc))
                        continue
                    if r.status_code >= 500:
                        with lock:
                            failed.append((r.status_code, r.headers.get("content-type"), r.text))

        threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
        threads += [threading.Thread(target=fresh_connections) for _ in range(2)]
        for t in threads:
            t.start()
        time.sleep(2.0)
        first.kill9()
        after_kill.set()
        time.sleep(3.0)
        stop.set()
        for t in threads:
            t.join(30)
        assert acked_after_kill[0] > 20  # the survivor went on answering through the proxy
        # a connection's first request in flight on the killed replica is answered by the proxy: a 502 in the API's
        # envelope (the write was not acknowledged), never a dropped connection (docs/service.md, the proxy)
        assert dropped == []
        assert all(status in (502, 503) and kind == "application/json" and set(json.loads(body)["error"]) ==
                   {"code", "message", "field"} for status, kind, body in failed), failed
        assert sum(len(v) for v in acknowledged.values()) > 50
        final = two.get("/v1/costmaps/shared").json()
        assert set(acknowledged["zones"]) <= {z["id"] for z in final["zones"]}
        for e in acknowledged["episodes"]:
            assert two.get(f"/v1/episodes/{e.split(':', 1)[1]}").status_code == 200
        highest: dict[str, int] = {}
        for target, step in acknowledged["steps"]:
            highest[target] = max(highest.get(target, 0), step)
        for target, step in highest.items():
            stored = two.get(f"/v1/episodes/{target}").json()["steps"]
            assert stored >= step  # every acknowledged step is there (one more if the kill cut its answer off)
            assert stored <= step + 1
        assert via_proxy.get("/readyz").status_code == 200  # HAProxy took the dead replica out of rotation
        for c in (one, two, via_proxy):
            c.close()
