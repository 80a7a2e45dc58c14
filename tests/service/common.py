"""What the service tests share: a plan request, the default costmap's id, an app on a fresh store, a path."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

import sim
from service.app import create_app
from service.config import Settings

PLAN = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190], [909, 510]],
        "seed": 0}
DEFAULT = "prisoner_escape-default"


def make_client(tmp_path: Path, **kw: Any) -> TestClient:
    return TestClient(create_app(Settings(data_dir=tmp_path, **kw)))


def episode_path(seed: int = 9) -> tuple[list[float], list[list[float]]]:
    """An observation of a fresh episode, and a straight path from its evader to a hideout."""
    obs, info = sim.make("prisoner_escape").reset(seed=seed)
    p = info["evader_position"]
    return obs.tolist(), np.stack([np.linspace(p[0], 323, 10), np.linspace(p[1], 1623, 10)], axis=1).round().tolist()
