"""The reference traverse reaches its target without touching a hazard (METHOD §6 item 4)."""
from __future__ import annotations

import math

import numpy as np

from rover_slip_loc.physics.config import load_rover
from rover_sim.world.traverse import TraverseConfig, make_hazards, planned_route, run_traverse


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


def test_reference_traverse_steers_front_and_rear_with_the_paper_model():
    """METHOD §6.4: front_rear steering in every phase (middle wheels at 0, rear opposite to
    front), the paper's one wheel rate; per_wheel truth drives the same guidance with the
    differential."""
    import numpy as np
    import pytest

    from rover_slip_loc.errors import ConfigError

    cfg = TraverseConfig.load()
    assert (cfg.vehicle_model, cfg.steering_mode, cfg.steered_axles) == ("paper", "front_rear", "front_rear")
    rover = load_rover()
    run = run_traverse(rover, cfg)
    steer, rates = run.trajectory.steer, run.trajectory.wheel_rates
    turning = np.abs(steer[:, 0]) > 1e-3
    assert turning.sum() > 10
    np.testing.assert_array_equal(steer[:, 2:4], 0.0)
    assert np.all(np.sign(steer[turning, 4]) == -np.sign(steer[turning, 0]))
    np.testing.assert_array_equal(rates, rates[:, :1] * np.ones((1, 6)))  # one commanded rate
    per_wheel = run_traverse(rover, cfg, vehicle_model="per_wheel")
    assert per_wheel.target_reached and per_wheel.config.vehicle_model == "per_wheel"
    assert np.any(per_wheel.trajectory.wheel_rates[:, 0] != per_wheel.trajectory.wheel_rates[:, 1])
    with pytest.raises(ConfigError, match="vehicle_model = 'rigid': allowed values are paper, per_wheel"):
        run_traverse(rover, cfg, vehicle_model="rigid")
