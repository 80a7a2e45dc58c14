"""Create served episodes and write a wrk script that steps them with real observations.

    python benchmarks/wrk/make_step_script.py URL [--episodes 32] [--delay-ms 0] > /tmp/step.lua

stdout: the Lua script; stderr: the URL to give wrk. Each request steps the next episode in turn, so 32
connections keep 32 episodes going. ``--delay-ms`` makes every connection wait that long after each answer before
its next step (wrk's ``delay()``), as a client that simulates its own step between two requests: the server then
sees an offered rate instead of a closed loop, and wrk's latency is the server's answer time alone.
"""

from __future__ import annotations

import argparse
import json
import sys

import httpx
import numpy as np

import sim

parser = argparse.ArgumentParser()
parser.add_argument("url", nargs="?", default="http://127.0.0.1:8000")
parser.add_argument("--episodes", type=int, default=32)
parser.add_argument("--delay-ms", type=float, default=0.0)
args = parser.parse_args()
url = args.url.rstrip("/")
env = sim.make("prisoner_escape")
paths, bodies = [], []
for k in range(args.episodes):
    obs, info = env.reset(seed=1 + k)
    p = info["evader_position"]
    path = np.stack([np.linspace(p[0], 323, 10), np.linspace(p[1], 1623, 10)], axis=1).round().tolist()
    r = httpx.post(f"{url}/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path, "seed": k})
    paths.append(f"/v1/episodes/{r.json()['episode_id']}/step")
    bodies.append(json.dumps({"observation": obs.tolist()}))
lua = ['wrk.method = "POST"', 'wrk.headers["Content-Type"] = "application/json"',
       "paths = {" + ", ".join(f'"{p}"' for p in paths) + "}",
       "bodies = {" + ", ".join(f"[[{b}]]" for b in bodies) + "}",
       "i = 0",
       "request = function()\n  i = i % #paths + 1\n  return wrk.format(nil, paths[i], nil, bodies[i])\nend"]
if args.delay_ms > 0:
    lua.append(f"delay = function()\n  return {args.delay_ms:g}\nend")
print("\n".join(lua))
print(url, file=sys.stderr)
