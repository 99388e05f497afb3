"""The reference traverse reaches its target without touching a hazard (METHOD §6 item 4)."""
from __future__ import annotations

from rover_slip_loc.physics.config import load_rover
from rover_sim.traverse import TraverseConfig, make_hazards, planned_route, run_traverse


def test_reference_traverse_reaches_target_clear_of_hazards():
    run = run_traverse(load_rover())
    assert run.target_reached
    assert len(run.hazards.radii) > 20
    assert run.hazard_clearance > 0.0  # the rover's side never touches a hazard
    assert 10 * 3600 < run.trajectory.t[-1] < 14 * 3600


def test_hazards_are_fixed_by_their_seed_and_clear_the_route():
    cfg = TraverseConfig.load()
    route = planned_route(cfg, load_rover())
    a, b = make_hazards(cfg, route), make_hazards(cfg, route)
    assert (a.centres == b.centres).all() and a.seed == cfg.hazard_seed
    assert a.clearance(route[:, 0], route[:, 1]) > cfg.hazard_clearance - 0.5  # route sampled at 0.5 m
