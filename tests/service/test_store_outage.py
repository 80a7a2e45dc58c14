"""A PostgreSQL outage under load, as a fault test (the scenario: ``benchmarks/store_outage.py``): the database is
stopped (immediate: connections cut) while a client plans and writes zones, then started again.

- ``/healthz`` never touches the store, and the event loop never waits on it: every probe answers fast, throughout.
- ``/readyz`` answers within its deadline (0.8 s) whatever the store does: 503 during the outage, 200 after.
- A write during the outage is a 503 ``store_unavailable`` with ``Retry-After`` within the acquire time-out (1 s),
  not after the pool's 30 s.
- The service is ready again within 5 s of the database's return, however long the outage was.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("store_outage", ROOT / "benchmarks" / "store_outage.py")
scenario = importlib.util.module_from_spec(_spec)  # type: ignore[arg-type]
_spec.loader.exec_module(scenario)  # type: ignore[union-attr]


@pytest.mark.parametrize("outage_s", [pytest.param(10, id="10s"), pytest.param(120, id="120s",
                                                                                 marks=pytest.mark.slow)])
def test_a_database_outage_under_load_never_freezes_the_replica(tmp_path: Path, outage_s: float) -> None:
    run = scenario.outage(outage_s, tmp_path / "data")
    got = run["summary"]
    assert got["healthz_probes_during"] > 0 and got["healthz_all_200"], got
    assert got["healthz_p99_ms"] <= 100, got  # the event loop is free throughout
    assert got["readyz_max_ms"] <= 1000, got  # every readiness probe within its deadline
    assert got["readyz_503_during"] > 0, got  # the outage showed
    assert got["ready_after_return_s"] <= 5.0, got  # ready again within 5 s of the database's return
    assert got["writes_refused_during"] > 0 and got["refused_all_503_with_retry_after"], got  # none dropped
    assert got["refused_max_ms"] <= 2000, got  # within the acquire time-out, not the pool's 30 s
    assert got["writes_ok_after"] > 0, got  # and writes succeed again
