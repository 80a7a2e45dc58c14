"""The hazard costmap (``models.hazard``), the one ranking rule (``models.planners``) and a placed episode's use."""

from __future__ import annotations

import numpy as np
import pytest

from models.costmap_planner import LENGTH_WEIGHT, blocked_pixels
from models.diffusion.geometry import PathGeometry
from models.hazard import (
    TIME_PRICE,
    Hazard,
    HazardConfig,
    RawCounts,
    VisitCounts,
    build,
    load_hazard,
    pooled_rate,
    save_hazard,
)
from models.path_scoring import path_costs
from models.planners import (
    ClassicalProposer,
    Measure,
    PlannerError,
    PlanQuery,
    Proposal,
    choose,
    planner_names,
)
from sim.domains import get_domain
from sim.world import get_world

from .tiny_world import write_world


def test_the_pooled_rate_recovers_a_known_rate_where_visited_and_the_map_rate_where_not() -> None:
    """Synthetic counts from a known rate map: where pixels are visited often the estimate is the truth (Bernoulli
    noise aside), where never visited it is the map-wide rate, and a pixel visited a little lies in between."""
    rng = np.random.default_rng(0)
    truth = np.full((20, 30), 0.05)
    truth[5:10, 10:20] = 0.6
    visits = np.zeros_like(truth)
    visits[:, :25] = 4000  # the last five columns never visited
    visits[0, 0] = 3
    detected = rng.binomial(visits.astype(np.int64), truth).astype(np.float64)
    counts = VisitCounts(visits, detected)
    rate, pooled = pooled_rate(counts, blur=0.0, prior_steps=1.0)
    r0 = detected.sum() / visits.sum()
    many = visits >= 4000
    assert np.abs(rate[many] - truth[many]).max() < 0.03
    np.testing.assert_allclose(rate[:, 25:], r0)
    assert rate[0, 0] == pytest.approx((detected[0, 0] + r0) / 4.0)
    np.testing.assert_array_equal(pooled, visits)  # no blur: the visits behind each pixel are its own


def test_a_paths_expected_detections_is_its_rate_times_its_steps() -> None:
    hazard = Hazard(np.full((24, 24), 0.2), np.ones((24, 24)), 10.0, steps_per_cell=0.1)
    path = np.linspace([5.0, 5.0], [205.0, 155.0], 10)[None]
    expected, length = hazard.expected_detections(path)
    assert length[0] == pytest.approx(250.0, rel=0.02)  # the dense points are truncated to cells: a staircase
    assert expected[0] == pytest.approx(0.2 * 0.1 * length[0])
    objective, _ = hazard.objective(path)
    assert objective[0] == pytest.approx(expected[0] + TIME_PRICE * 0.1 * length[0])


def test_the_classical_route_goes_round_a_hot_band_and_the_cheaper_proposal_wins() -> None:
    """On a hazard with a hot band across the straight way, the classical planner's route goes round it, and its
    objective (the measure the ranking uses) is lower than the straight line's: ``choose`` then ranks the route
    first, and ranks by nothing but that objective."""
    cfg = get_domain("prisoner_escape")
    geometry = PathGeometry.for_domain(cfg, get_world(cfg))
    rate = np.full((243, 243), 0.01)
    rate[100:140, 40:200] = 0.9  # a band across the middle, open at both ends
    hazard = Hazard(rate, np.ones_like(rate), 10.0, 0.08)
    start, hideout = np.array([1200.0, 2300.0]), np.array([1200.0, 400.0])
    surface = hazard.measure.surface(rate, blocked_pixels(geometry, rate.shape, 10.0), 10.0)
    routed = ClassicalProposer(geometry, 10, surface).propose(
        [PlanQuery(start=start, hideouts=hideout[None], num_samples=0, seed=0)])[0]
    line = np.linspace(start, hideout, 10)[None]
    straight = Proposal(planner="diffusion", paths=line, hideout_index=np.zeros(1, int),
                        valid=geometry.clearance(line) > 0, clearance=geometry.clearance(line))
    picked = choose([straight, routed], hazard.objective)
    assert routed.valid[0] and picked.answered_by == "classical"
    assert hazard.objective(routed.paths)[0][0] < hazard.objective(line)[0][0] / 3
    assert picked.order == list(np.argsort(picked.objective))  # both valid: the objective alone decides


def test_planner_names_are_a_registry_with_the_old_name_kept() -> None:
    assert planner_names("auto", inside=True) == ("diffusion", "classical")
    assert planner_names("auto", inside=False) == ("classical",)
    assert planner_names("fallback", inside=True) == ("classical",)
    assert planner_names("diffusion", inside=False) == ("diffusion",)
    with pytest.raises(PlannerError) as err:
        planner_names("astar", inside=True)
    assert err.value.field == "planner" and err.value.code == "unknown_planner"


def test_a_risk_grid_is_read_as_the_paper_reads_it_and_searched_with_a_price_per_cell() -> None:
    """The risk measure ranks by the paper's cost (``path_costs``: Diffusion-RL-Map's pick), and its search prices
    length at LENGTH_WEIGHT per cell against the grid's integral, as the classical planner always has."""
    grid = np.zeros((10, 10))
    grid[:, 5:] = 0.5
    path = np.array([[[5.0, 50.0], [95.0, 50.0]]])  # half on 0, half on 0.5
    objective, length = Measure.risk().objective(path, grid, 10.0)
    assert length[0] == pytest.approx(90.0)
    assert objective[0] == pytest.approx(path_costs(path, grid, 10.0)[0][0])
    assert objective[0] == pytest.approx(100 * 0.5 * 45.0, rel=0.03)  # 100 dense points, half of them on 0.5
    surface = Measure.risk().surface(grid, np.zeros(grid.shape, bool), 10.0)
    assert surface.price / surface.per_cell.max() == pytest.approx(LENGTH_WEIGHT / 0.5)


def test_a_hazard_builds_from_rollouts_of_a_tiny_world_and_round_trips(tmp_path) -> None:
    """The whole build on a world of the user's own, with a scripted follower on shortest paths: every step is
    counted once, obstacles read 1, the pooling is chosen from the table, and the file loads back as it was."""
    world = write_world(tmp_path)
    cfg = HazardConfig(domain=str(world), episodes=24, rounds=("waypoint_follower",), held_out=12, batch=12,
                       blur=(0.0, 1.0), prior_steps=(1.0, 10.0), validation_paths=0)
    hazard, metrics = build(cfg)
    dom = get_domain(str(world))
    assert metrics["episodes"] == 24 and metrics["steps"] > 24
    assert hazard.rate.shape == (30, 40) and np.isfinite(hazard.rate).all()
    assert (hazard.rate >= 0).all() and (hazard.rate <= 1).all()
    assert hazard.rate[15, 15] == 1.0  # inside the wall (x 150-170): an obstacle pixel
    assert len(metrics["pooling"]["table"]) == 4
    assert metrics["steps_per_cell"] == pytest.approx(1.0 / dom.evader_speed, rel=0.35)  # the follower's pace
    out = tmp_path / "tiny_hazard.safetensors"
    manifest = save_hazard(out, hazard, {"domain": dom.name, "metrics": metrics})
    back, read = load_hazard(str(world), out)
    assert back.counts is not None
    np.testing.assert_array_equal(back.counts.rate()[0], hazard.rate)  # the counts give the grid back, exactly
    np.testing.assert_array_equal(back.rate, hazard.rate)
    np.testing.assert_array_equal(back.visits, hazard.visits)
    assert back.steps_per_cell == hazard.steps_per_cell and read["sha256"] == manifest["sha256"]


def test_reports_of_a_changed_world_are_not_outvoted_by_a_large_old_build() -> None:
    """``RawCounts.rate(..., trust=T)``: beside added steps, the old counts weigh at most T pooled steps a pixel.
    A pixel the old build saw 5,000 times unseen, now reported seen in 40 of 40 steps: with the old counts at full
    weight the rate barely moves; capped at 30 steps, the new evidence dominates. Where nothing was reported the
    old counts weigh in full, and with nothing added the rate is exactly the old one, whatever the trust."""
    visits = np.full((5, 5), 5000.0)
    counts = RawCounts(visits, np.zeros_like(visits), blur=0.0, prior_steps=1.0, obstacles=np.zeros((5, 5), bool))
    added_v, added_d = np.zeros((5, 5)), np.zeros((5, 5))
    added_v[2, 2] = added_d[2, 2] = 40.0
    full, _ = counts.rate(added_v, added_d)
    capped, pooled = counts.rate(added_v, added_d, trust=30.0)
    assert full[2, 2] < 0.01 and capped[2, 2] > 0.5
    assert pooled[2, 2] == pytest.approx(70.0) and pooled[0, 0] == 5000.0
    assert capped[0, 0] == pytest.approx(full[0, 0])  # unreported: as before (up to the map-wide rate's move)
    np.testing.assert_array_equal(counts.rate(trust=30.0)[0], counts.rate()[0])
