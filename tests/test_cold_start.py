"""The install compiles what a fresh process runs: after ``python -m service.warm`` (``make`` runs it once), a new
process that plans on every served world with both planners, steps an episode and runs a vector batch of 1,024
envs loads every numba kernel from the cache and compiles none."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

WORKLOAD = """
import json, sys, tempfile, warnings
from pathlib import Path
import numpy as np
warnings.simplefilter("ignore")
from fastapi.testclient import TestClient
from numba.core.registry import CPUDispatcher
import sim
from service.app import create_app
from service.config import Settings

with tempfile.TemporaryDirectory() as tmp, TestClient(create_app(Settings(data_dir=Path(tmp)))) as c:
    for info in c.get("/v1/domains").json():
        name = info["name"]
        obs, reset = sim.make(name).reset(seed=5)
        start = [float(v) for v in reset["evader_position"]]
        hideouts = [list(map(float, h)) for h in info["hideouts"]["known"]]
        for planner in ("diffusion", "fallback"):
            r = c.post("/v1/plan", json={"domain": name, "start": start, "hideouts": hideouts, "planner": planner,
                                         "num_samples": 30})
            assert r.status_code == 200, r.text
        ep = c.post("/v1/episodes", json={"domain": name, "plan_id": r.json()["plan_id"]}).json()
        assert c.post(f"/v1/episodes/{ep['episode_id']}/step", json={"observation": obs.tolist()}).status_code == 200
env = sim.make_vec("prisoner_escape", num_envs=1024)
env.reset(seed=1)
env.step(np.zeros((1024, 2), dtype=np.float32))
found = {}
for name, module in list(sys.modules.items()):
    if name.split(".")[0] in ("sim", "models", "service"):
        for attr, value in vars(module).items():
            if isinstance(value, CPUDispatcher):
                found[f"{name}.{attr}"] = [sum(value.stats.cache_hits.values()), sum(value.stats.cache_misses.values())]
print(json.dumps(found))
"""


def test_a_fresh_process_compiles_nothing_after_the_install_warmed_the_cache() -> None:
    out = subprocess.run([sys.executable, "-c", WORKLOAD], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    kernels = json.loads(out.stdout.strip().splitlines()[-1])
    compiled = {name: misses for name, (_, misses) in kernels.items() if misses}
    assert not compiled, (f"compiled in a fresh process, not loaded from numba's cache: {compiled}; "
                          "python -m service.warm (make runs it at install) must run them")
    assert sum(hits for hits, _ in kernels.values()) >= 5  # the engine's, the validity check's, the planners'
