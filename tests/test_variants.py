"""Domain variants for Table II: new cameras/sensors, the original's planner and low level, a costmap of their own."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from models.checkpoint import CHECKPOINT_DIR
from models.costmap import costmap_path, load_costmap, main, risk_rule
from models.trained_actor import actor_path
from sim.domains import (
    NARCO_INTERDICTION,
    NARCO_INTERDICTION_NEW_SENSORS,
    PRISONER_ESCAPE,
    PRISONER_ESCAPE_NEW_CAMERAS,
    get_domain,
)
from sim.engine import BatchedEngine
from sim.world import get_world

VARIANTS = [("prisoner_escape_new_cameras", "prisoner_escape"),
            ("narco_interdiction_new_sensors", "narco_interdiction")]


@pytest.mark.parametrize(("variant", "original"), VARIANTS)
def test_a_variant_reuses_the_originals_policies_and_planner_files(variant: str, original: str) -> None:
    for view in ("global", "local"):
        assert actor_path(variant, view) == CHECKPOINT_DIR / f"{original}_sac_{view}.safetensors"
        assert actor_path(variant, view, "sac_only") == CHECKPOINT_DIR / f"{original}_sac_rl_{view}.safetensors"
    assert get_domain(variant).model_domain == original
    assert get_domain(original).model_domain == original


@pytest.mark.parametrize(("variant", "original"), VARIANTS)
def test_a_variant_has_its_own_costmap_file_and_the_originals_risk_rule(variant: str, original: str) -> None:
    assert costmap_path(variant).name == f"{variant}_costmap.safetensors"
    assert costmap_path(variant) != costmap_path(original)
    # method.md / narco_interdiction.md §1: ε = 20 (Prisoner) and 30 (Narco), σ = 24 in both
    eps = {"prisoner_escape": 20.0, "narco_interdiction": 30.0}[original]
    assert (risk_rule(variant).epsilon, risk_rule(variant).sigma) == (eps, 24.0)


@pytest.mark.parametrize(("variant", "original"), [(PRISONER_ESCAPE_NEW_CAMERAS, PRISONER_ESCAPE),
                                                   (NARCO_INTERDICTION_NEW_SENSORS, NARCO_INTERDICTION)],
                         ids=lambda c: c.name)
def test_a_variant_differs_only_in_its_cameras(variant, original) -> None:
    assert variant.with_options(name=original.name, models_from=None, cameras=original.cameras,
                                seeded_cameras=original.seeded_cameras, description=original.description) == original
    a, b = BatchedEngine(variant, 1, waypoints=True), BatchedEngine(original, 1, waypoints=True)
    assert a.layout == b.layout  # the reused policies' input is the same vector
    a.reset(seeds=[11])
    b.reset(seeds=[11])  # and an episode starts the same (cameras draw nothing at reset)
    np.testing.assert_array_equal(a.state.evader_pos, b.state.evader_pos)
    np.testing.assert_array_equal(a.state.hideouts, b.state.hideouts)
    np.testing.assert_array_equal(a.state.pursuer_pos, b.state.pursuer_pos)


def test_the_prisoner_new_cameras_are_49_new_positions() -> None:
    old = {(c.x, c.y) for c in get_world(PRISONER_ESCAPE).cameras}
    new = [(c.x, c.y) for c in get_world(PRISONER_ESCAPE_NEW_CAMERAS).cameras]
    assert len(new) == 49 and not old & set(new)
    assert all(not c.known for c in get_world(PRISONER_ESCAPE_NEW_CAMERAS).cameras)


def test_the_narco_new_sensors_follow_the_spec_rules_at_new_positions() -> None:
    world = get_world(NARCO_INTERDICTION_NEW_SENSORS)
    assert get_world(NARCO_INTERDICTION).cameras == ()  # the reference's Narco has none: every sensor is new
    # new against the layout of the first build (seed 1, narco_interdiction_sensors), which the rules also drew
    old = np.array([(c.x, c.y) for c in get_world(get_domain("narco_interdiction_sensors")).cameras])
    new = np.array([(c.x, c.y) for c in world.cameras])
    assert world.land is not None and world.land_distance is not None
    # narco_interdiction.md §3.2: 40 unknown sensors on water, 20 within 1,500 cells of the coast, pairwise >= 200
    assert len(new) == 40 and all(not c.known for c in world.cameras)
    xs, ys = new[:, 0].astype(int), new[:, 1].astype(int)
    assert (world.land[xs, ys] == 0).all()
    assert (world.land_distance[xs, ys] <= 1500.0).sum() >= 20
    gaps = np.hypot(*(new[:, None] - new[None]).transpose(2, 0, 1)) + np.eye(len(new)) * 1e9
    assert gaps.min() >= 200.0
    # a new layout: no sensor where an old one was, and most far from every old one (beyond 2 full-speed detection
    # radii of a sensor on the most visible water, 2 * 12 * 2.0 * 0.193 * 30 = 2 * 139)
    to_old = np.hypot(*(new[:, None] - old[None]).transpose(2, 0, 1)).min(axis=1)
    assert to_old.min() > 0.0 and (to_old > 2 * 139.0).mean() >= 0.5


def test_the_narco_new_sensor_costmap_builds_to_its_own_file(tmp_path: Path) -> None:
    # The code path of `python -m models.costmap --domain narco_interdiction_new_sensors`, with a scripted method in
    # place of the hierarchy (the Narco low level is not shipped yet): its own file, Narco's grid and rule.
    assert main(["--domain", "narco_interdiction_new_sensors", "--episodes", "2", "--batch", "2", "--threads", "1",
                 "--method", "straight", "--out", str(tmp_path)]) == 0
    weights = tmp_path / "narco_interdiction_new_sensors_costmap.safetensors"
    assert weights.exists() and (tmp_path / "narco_interdiction_new_sensors_costmap.png").exists()
    grid, resolution, manifest = load_costmap("narco_interdiction_new_sensors", weights)
    assert grid.shape == (354, 789) and resolution == 10.0  # §3.7: 789 × 354 pixels
    assert manifest["models_from"] == "narco_interdiction" and manifest["rule"]["epsilon"] == 30.0
    assert manifest["metrics"]["episodes"] == 2
    assert math.isclose(grid.max(), 1.0)  # land pixels are 1


def test_the_old_costmap_row_plays_the_original_selection_on_the_new_cameras() -> None:
    # diffusion_rl_map_old_costmap on the variant selects on prisoner_escape's costmap: same start and hideouts
    # (cameras draw nothing at reset), same planner, same costmap, so the same waypoints as diffusion_rl_map there.
    from sim.runner import prepare

    seeds = [1_000_001, 1_000_002]
    plugins = ["models.learned_methods"]
    variant, _ = prepare("prisoner_escape_new_cameras", "global", "diffusion_rl_map_old_costmap", seeds, plugins)
    original, _ = prepare("prisoner_escape", "global", "diffusion_rl_map", seeds, plugins)
    np.testing.assert_array_equal(variant.state.waypoints, original.state.waypoints)
