"""The reference traverse reaches its target without touching a hazard (METHOD §6 item 4)."""
from __future__ import annotations

import math

import numpy as np

from rover_slip_loc.physics.config import load_rover
from rover_sim.traverse import TraverseConfig, make_hazards, planned_route, run_traverse


def test_reference_traverse_reaches_target_clear_of_hazards():
    """Its duration from the guidance alone: at Vd along the planned route up to the approach
    radius r_a; then v = Vd d / r_a, so d falls exponentially, (r_a / Vd) ln(Vd / v_min) until
    v reaches v_min (at d = r_a v_min / Vd), and the rest at v_min down to the arrival tolerance.
    The speed loop holds the ground speed whatever the slip; the sampled run may differ by the
    60 s control period and the route's length against the path driven: 3 periods allowed
    (the closed form gives 11.485 h, the run 11.467 h)."""
    rover = load_rover()
    run = run_traverse(rover)
    assert run.target_reached
    assert len(run.hazards.radii) > 20
    assert run.hazard_clearance > 0.0  # the rover's side never touches a hazard
    cfg = run.config
    route = planned_route(cfg, rover)
    length = float(np.sum(np.hypot(*np.diff(route, axis=0).T)))
    vd, v_min, radius = cfg.target_speed, cfg.v_min, cfg.approach_radius
    duration = (length - radius) / vd + (radius / vd) * math.log(vd / v_min) + (radius * v_min / vd - cfg.arrival_tolerance) / v_min
    assert abs(run.trajectory.t[-1] - duration) <= 3 * cfg.control_period
    assert abs(run.trajectory.distance - length) < 0.01 * length  # the path driven is the route


def test_hazards_are_fixed_by_their_seed_and_clear_the_route():
    cfg = TraverseConfig.load()
    route = planned_route(cfg, load_rover())
    a, b = make_hazards(cfg, route), make_hazards(cfg, route)
    assert (a.centres == b.centres).all() and a.seed == cfg.hazard_seed
    assert a.clearance(route[:, 0], route[:, 1]) > cfg.hazard_clearance - 0.5  # route sampled at 0.5 m
