"""Create served episodes and write a wrk script that steps them with real observations.

    python benchmarks/wrk/make_step_script.py URL [--episodes 32] [--threads 32] [--delay-ms 0] > /tmp/step.lua
    wrk -t32 -c32 -d6s --latency -s /tmp/step.lua URL

stdout: the Lua script; stderr: the URL to give wrk. wrk thread k steps episodes k, k + T, k + 2T, ... in turn
(T = ``--threads``, which must match wrk's ``-t``). With one connection per thread (``-t32 -c32``) each episode
has one client stepping it, as in real use: several connections of one thread could step the same episode at once,
and the server answers the later of two such steps with 409.

``--delay-ms`` makes every connection wait after each answer before its next step (wrk's ``delay()``), as a
client that simulates its own step between two requests: uniform between half and one and a half times the delay,
so that clients that started together drift apart instead of arriving in bursts. The server then sees an offered
rate instead of a closed loop, and wrk's latency is the server's answer time alone.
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
parser.add_argument("--threads", type=int, default=32, help="wrk's -t")
parser.add_argument("--delay-ms", type=float, default=0.0)
args = parser.parse_args()
if not 1 <= args.threads <= args.episodes:
    parser.error("--threads must be between 1 and --episodes: every wrk thread needs an episode of its own")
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
       f"threads = {args.threads}", "made = 0",
       # setup runs in the main Lua state once per thread, before the thread's own state exists
       "setup = function(thread)\n  thread:set('tid', made)\n  made = made + 1\nend",
       "i = -1",
       "request = function()\n  local mine = math.max(1, math.floor((#paths - tid - 1) / threads) + 1)\n"
       "  i = (i + 1) % mine\n  local k = tid + i * threads + 1\n"
       "  return wrk.format(nil, paths[k], nil, bodies[k])\nend"]
if args.delay_ms > 0:  # uniform on [0.5, 1.5] x the delay: clients that started together drift apart, no bursts
    lua += ["init = function(args)\n  math.randomseed(tid + 1)\nend",
            f"delay = function()\n  return {args.delay_ms:g} * (0.5 + math.random())\nend"]
print("\n".join(lua))
print(url, file=sys.stderr)
