"""``python -m service.warm``: compile, once, every numba kernel a request or a vector batch runs, into numba's
on-disk cache (``cache=True``), and build every served world's terrain into its cache.

``make`` runs it right after installing, so that a fresh server's start, its first plan and its first step, and a
first vector batch of 1,024 envs, load compiled code instead of compiling it (a minute and more on two cores).
Each served world gets a plan from each planner (the diffusion planner with its validity check and scoring, the
classical one on a zone's costmap), an episode and its single and batched steps; the simulator runs a batch on its
serial kernel and one on its parallel kernel. Everything happens in-process against a throwaway store.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np


def warm_simulator(domains: list[str]) -> None:
    """Reset and step a batch on the serial kernel and one on the parallel kernel of each world."""
    import sim
    from sim.engine import PARALLEL_MIN_BATCH

    for name in domains:
        for size in (1, max(PARALLEL_MIN_BATCH, 64)):
            env = sim.make_vec(name, num_envs=size)
            env.reset(seed=0)
            for _ in range(3):
                env.step(np.zeros((size, 2), dtype=np.float32))
            env.close()


def warm_service(data_dir: Path) -> list[str]:
    """One plan per planner, an episode and its steps, on each served world; returns the worlds' names."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient

    import sim
    from service.app import create_app
    from service.config import Settings

    names = []
    with TestClient(create_app(Settings(data_dir=data_dir, rate_limit=0))) as client:
        for info in client.get("/v1/domains").json():
            name = info["name"]
            names.append(name)
            obs, reset = sim.make(name).reset(seed=0)
            start = [float(v) for v in reset["evader_position"]]
            hideouts = [list(map(float, h)) for h in info["hideouts"]["known"][:2]]
            costmap = f"{name}-warm"
            client.post(f"/v1/costmaps/{name}-default/copy", json={"id": costmap})
            centre = [(start[0] + hideouts[0][0]) / 2, (start[1] + hideouts[0][1]) / 2]
            client.post(f"/v1/costmaps/{costmap}/zones", json={"shape": "circle", "center": centre, "radius": 5.0,
                                                               "cost": 1.0})
            plan = None
            for planner, costmap_id in (("diffusion", None), ("classical", costmap), ("auto", costmap)):
                body = {"domain": name, "start": start, "hideouts": hideouts, "seed": 0, "planner": planner,
                        **({"costmap_id": costmap_id} if costmap_id else {})}
                answer = client.post("/v1/plan", json=body)
                if answer.status_code == 200 and plan is None:
                    plan = answer.json()["plan_id"]
            if plan is None:
                continue
            episode = client.post("/v1/episodes", json={"domain": name, "plan_id": plan, "seed": 0}).json()
            client.post(f"/v1/episodes/{episode['episode_id']}/step", json={"observation": obs.tolist()})
            client.post("/v1/episodes/step", json={"steps": [{"episode_id": episode["episode_id"],
                                                              "observation": obs.tolist()}]})
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m service.warm", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="drp-warm-") as tmp:
        names = warm_service(Path(tmp))
    served = time.perf_counter()
    warm_simulator(names)
    print(f"compiled and cached: {len(names)} worlds' plans and steps in {served - t0:.0f} s, their simulator "
          f"batches in {time.perf_counter() - served:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
