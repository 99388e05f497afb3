"""The quasi-static reduction (METHOD §4): the force balance of Eqs. 10–11 at given wheel rates,
and the wheel rate that holds a target speed (the fixed point of the PD loop, Eqs. 12–13)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.quasi_static import ACCELERATION_TOL, QuasiStaticSolver, kinematic_velocity, solve_batch, solve_for_speed
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_slip_loc.physics.steering import Turn, front_rear_turn, front_turn
from rover_slip_loc.physics.terramechanics_reference import reference_solve

ROVER = load_rover()
RADIUS = ROVER.wheel_radius
NOMINAL_RATE = ROVER.v_nominal / RADIUS  # rad/s at v_c = 40 m/h
MIRROR_WHEELS = [1, 0, 3, 2, 5, 4]
RATE_BOUNDS = (0.1 * ROVER.v_nominal / RADIUS, ROVER.v_max / RADIUS)  # v_min = 0.1 v_c, v_max


def flat() -> np.ndarray:
    return gravity_in_body(0.0, 0.0, ROVER.gravity)


# soil, turn, slope [deg], heading [deg], whether the rover is slower than its kinematic speed
# (driving slip) or faster (braking slip: going down the slope, gravity pushes).
CASES = {
    "drift flat straight": ("drift", Turn(0.0, 0.0), 0.0, 0.0, True),
    "cloddy flat front 2 deg": ("cloddy", front_turn(ROVER, math.radians(2.0)), 0.0, 0.0, True),
    "drift 10 deg uphill front-rear 4 deg": ("drift", front_rear_turn(ROVER, math.radians(4.0)), 10.0, 90.0, True),
    "mixed 20 deg across front-rear -4 deg": ("mixed", front_rear_turn(ROVER, math.radians(-4.0)), 20.0, 0.0, True),
    "drift 20 deg downhill front 5 deg": ("drift", front_turn(ROVER, math.radians(5.0)), 20.0, -120.0, False),
}


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_balance_converges_with_a_tiny_residual(case):
    soil, turn, slope_deg, heading_deg, driving = case
    model = RoverModel(ROVER, load_soil(soil))
    delta = turn.wheel_angles(ROVER)
    omega = turn.wheel_rate_ratios(ROVER) * NOMINAL_RATE
    gravity = gravity_in_body(math.radians(slope_deg), math.radians(heading_deg), ROVER.gravity)
    state = QuasiStaticSolver(model).solve(omega, delta, gravity)
    assert state.converged
    assert state.residual <= ACCELERATION_TOL
    # Independently re-evaluated: the accelerations at the balanced velocities vanish.
    acc, wheels = model.accelerations(state.u, state.v, state.r, omega, delta, gravity)
    assert np.max(np.abs(acc)) <= ACCELERATION_TOL
    np.testing.assert_allclose(wheels.slip, state.wheels.slip, rtol=1e-12)
    # ... and the balance is not the kinematic motion: the wheels slip (or skid, downhill).
    kinematic_speed = math.hypot(*kinematic_velocity(ROVER, omega, delta)[:2])
    speed = math.hypot(state.u, state.v)
    if driving:
        assert 0.0 < speed < kinematic_speed
        assert np.all(state.wheels.slip > 0.0)
    else:
        assert speed > kinematic_speed
        assert np.mean(state.wheels.slip) < 0.0


def test_straight_on_flat_ground_balances_where_each_wheels_pull_vanishes():
    """Six identical wheels, no slope: each one's Fx must be zero on its own, at the slip where
    thrust equals compaction resistance. That slip, found from the adaptive reference by Brent's
    method, must be the quasi-static one, and u = (1 - s) R Omega (Eq. 5, driving)."""
    model = RoverModel(ROVER, load_soil("drift"))
    state = QuasiStaticSolver(model).solve(NOMINAL_RATE, np.zeros(6), flat())
    load = ROVER.static_wheel_load()
    slip_of_zero_pull = brentq(lambda s: reference_solve(model.contact, load, s, 0.0).fx[0], 0.0, 1.0, xtol=1e-14)
    np.testing.assert_allclose(state.wheels.slip, slip_of_zero_pull, rtol=1e-6)
    np.testing.assert_allclose(state.wheels.contact.fx, 0.0, atol=1e-5)  # N; ACCELERATION_TOL x m / 6
    assert state.u == pytest.approx((1.0 - slip_of_zero_pull) * RADIUS * NOMINAL_RATE, rel=1e-6)
    assert state.v == pytest.approx(0.0, abs=1e-15) and state.r == pytest.approx(0.0, abs=1e-15)


def test_mirrored_steering_gives_a_mirrored_balance():
    model = RoverModel(ROVER, load_soil("cloddy"))
    turn, mirrored = front_rear_turn(ROVER, math.radians(4.0)), front_rear_turn(ROVER, math.radians(-4.0))
    omega = turn.wheel_rate_ratios(ROVER) * NOMINAL_RATE
    left = QuasiStaticSolver(model).solve(omega, turn.wheel_angles(ROVER), flat())
    right = QuasiStaticSolver(model).solve(omega[MIRROR_WHEELS], mirrored.wheel_angles(ROVER), flat())
    assert right.u == pytest.approx(left.u, rel=1e-9)
    assert right.v == pytest.approx(-left.v, rel=1e-6)
    assert right.r == pytest.approx(-left.r, rel=1e-9)
    assert left.r > 0.0  # a left turn turns left


def test_warm_started_solver_matches_a_cold_one():
    """The solver keeps its last solution and Jacobian between calls; the answer must not depend on them."""
    model = RoverModel(ROVER, load_soil("drift"))
    turn = front_rear_turn(ROVER, math.radians(4.0))
    delta, ratios = turn.wheel_angles(ROVER), turn.wheel_rate_ratios(ROVER)
    warm = QuasiStaticSolver(model)
    for heading in np.radians([0.0, 40.0, 80.0, 120.0]):
        gravity = gravity_in_body(math.radians(10.0), heading, ROVER.gravity)
        for rate in (NOMINAL_RATE, 1.7 * NOMINAL_RATE):
            warm_state = warm.solve(ratios * rate, delta, gravity)
            cold_state = QuasiStaticSolver(model).solve(ratios * rate, delta, gravity)
            assert warm_state.converged and cold_state.converged
            np.testing.assert_allclose([warm_state.u, warm_state.v, warm_state.r], [cold_state.u, cold_state.v, cold_state.r], rtol=1e-6, atol=1e-12)


# --- solve_for_speed --------------------------------------------------------------------------


@pytest.mark.parametrize(("soil", "slope_deg"), [("drift", 0.0), ("cloddy", 10.0), ("drift", 20.0)])
def test_solve_for_speed_hits_the_target_speed(soil, slope_deg):
    model = RoverModel(ROVER, load_soil(soil))
    turn = front_rear_turn(ROVER, math.radians(4.0))
    gravity = gravity_in_body(math.radians(slope_deg), 0.5 * math.pi, ROVER.gravity)  # uphill
    target = ROVER.v_nominal
    rate, state = solve_for_speed(QuasiStaticSolver(model), target, turn.wheel_rate_ratios(ROVER), turn.wheel_angles(ROVER), gravity, RATE_BOUNDS)
    assert RATE_BOUNDS[0] <= rate <= RATE_BOUNDS[1]
    assert state.converged
    assert math.hypot(state.u, state.v) == pytest.approx(target, abs=1e-9)
    # Slipping, the wheels must turn faster than the kinematic rate for that speed.
    assert rate * RADIUS > target
    np.testing.assert_allclose(state.omega, turn.wheel_rate_ratios(ROVER) * rate, rtol=1e-15)


def test_solve_for_speed_holds_at_v_max_when_the_target_is_out_of_reach():
    """On a 20 deg drift slope uphill the slip is ~0.56: reaching 0.95 v_max would need a rim
    speed of ~2 v_max, so the wheel rate is held at v_max / R (the v_max hold of Eq. 13)."""
    model = RoverModel(ROVER, load_soil("drift"))
    turn = front_rear_turn(ROVER, math.radians(4.0))
    ratios, delta = turn.wheel_rate_ratios(ROVER), turn.wheel_angles(ROVER)
    gravity = gravity_in_body(math.radians(20.0), 0.5 * math.pi, ROVER.gravity)
    target = 0.95 * ROVER.v_max
    rate, state = solve_for_speed(QuasiStaticSolver(model), target, ratios, delta, gravity, RATE_BOUNDS)
    assert rate == RATE_BOUNDS[1]
    assert state.converged
    speed = math.hypot(state.u, state.v)
    assert speed < 0.6 * target
    held = QuasiStaticSolver(model).solve(ratios * RATE_BOUNDS[1], delta, gravity)
    assert speed == pytest.approx(math.hypot(held.u, held.v), rel=1e-6)


def test_solve_for_speed_holds_at_v_min_for_a_target_below_it():
    model = RoverModel(ROVER, load_soil("cloddy"))
    target = 0.01 * ROVER.v_nominal
    rate, state = solve_for_speed(QuasiStaticSolver(model), target, np.ones(6), np.zeros(6), flat(), RATE_BOUNDS)
    assert rate == RATE_BOUNDS[0]
    assert math.hypot(state.u, state.v) > target


def test_a_warm_start_across_a_reversal_reaches_the_cold_start_balance():
    """Two independent starts, one root: right after a forward balance (a warm start in the old
    direction of travel) the balance of reversed wheels must equal the one solved from scratch.
    (The old warm start carried the forward solution over the sign change: u = -1.3e9 m/s.)"""
    model = RoverModel(load_rover(), load_soil("drift"))
    gravity = np.array([0.0, 0.0, -load_rover().gravity])
    steer = np.array([0.05, 0.05, 0.0, 0.0, -0.05, -0.05])
    solver = QuasiStaticSolver(model)
    for rate in (0.078, -0.078, 0.0812, -0.01, 0.0, 0.078):
        warm = solver.solve(np.full(6, rate), steer, gravity)
        cold = QuasiStaticSolver(model).solve(np.full(6, rate), steer, gravity)
        assert warm.converged and cold.converged, rate
        np.testing.assert_allclose([warm.u, warm.v, warm.r], [cold.u, cold.v, cold.r], atol=1e-9)
        assert rate == 0.0 or np.sign(warm.u) == np.sign(rate)


def test_a_batch_of_solvers_takes_each_solvers_own_iterates():
    """solve_batch: every problem runs its own Newton–chord iteration from its own warm start
    (some start cold, some warm, on other soils): each answer and each warm start left behind is
    that of the solver called alone, to rounding."""
    cases = list(CASES.values())
    def problem(case):
        soil, turn, slope, heading, _ = case
        model = RoverModel(ROVER, load_soil(soil))
        omega = NOMINAL_RATE * model.rate_ratios(turn)
        return model, omega, turn.wheel_angles(ROVER), gravity_in_body(math.radians(slope), math.radians(heading), ROVER.gravity)
    problems = [problem(c) for c in cases]
    alone = [QuasiStaticSolver(p[0]) for p in problems]
    batch = [QuasiStaticSolver(p[0]) for p in problems]
    for rate_scale in (1.0, 1.01, 0.97):  # the second and third calls start warm
        expected = [s.solve(p[1] * rate_scale, p[2], p[3]) for s, p in zip(alone, problems)]
        got = solve_batch(batch, np.array([p[1] * rate_scale for p in problems]), np.array([p[2] for p in problems]),
                          np.array([p[3] for p in problems]))
        for e, g in zip(expected, got):
            np.testing.assert_allclose([g.u, g.v, g.r], [e.u, e.v, e.r], rtol=1e-12, atol=1e-15)
            assert g.converged and e.converged
            np.testing.assert_allclose(g.wheels.slip, e.wheels.slip, rtol=1e-12, atol=1e-15)
    for a, b in zip(alone, batch):
        np.testing.assert_allclose(a.warm_start()[1], b.warm_start()[1], rtol=1e-12, atol=1e-15)
