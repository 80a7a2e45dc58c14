"""Create a served episode and write a wrk script that steps it with a real observation (stdout: the script;
stderr: the step URL to give wrk)."""

from __future__ import annotations

import json
import sys

import httpx
import numpy as np

import sim

url = sys.argv[1].rstrip("/") if len(sys.argv) > 1 else "http://127.0.0.1:8000"
env = sim.make("prisoner_escape")
obs, info = env.reset(seed=1)
p = info["evader_position"]
path = np.stack([np.linspace(p[0], 323, 10), np.linspace(p[1], 1623, 10)], axis=1).round().tolist()
eid = httpx.post(f"{url}/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path}).json()["episode_id"]
body = json.dumps({"observation": obs.tolist()})
print(f'wrk.method = "POST"\nwrk.headers["Content-Type"] = "application/json"\nwrk.body = [[{body}]]')
print(f"{url}/v1/episodes/{eid}/step", file=sys.stderr)
