"""Controllers of METHOD §5 (Eqs. 12–14) and the all-wheel Ackermann commands (METHOD §4)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import MH, load_rover, load_soil
from rover_slip_loc.physics.dynamics import integrate_stiff
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, solve_for_speed
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_slip_loc.physics.steering import front_rear_turn, front_turn
from rover_sim.world.controllers import PathGains, PDSpeedLaw, SpeedGains, line_steer

ROVER = load_rover()
R = ROVER.wheel_radius
V_MIN = 0.001


def _law(target_mh: float = 40.0) -> PDSpeedLaw:
    return PDSpeedLaw(target_mh * MH, V_MIN, ROVER.v_max, R)


RHS_BUDGET = 20_000  # right-hand-side evaluations; a smooth, pure force model needs about 2,000 here


class BudgetedLaw:
    """The PD law, failing the test (instead of running for ever) once the stiff integrator has
    evaluated the right-hand side more than ``RHS_BUDGET`` times: that happens when the force
    model is not a smooth, pure function of the state (e.g. results that depend on a solver's
    warm start), so that the integrator's finite-difference Jacobians and Newton steps fail."""

    def __init__(self, law: PDSpeedLaw) -> None:
        self.law = law
        self.calls = 0

    def __call__(self, t, state, du, dv):
        self.calls += 1
        if self.calls > RHS_BUDGET:
            pytest.fail(f"integrate_stiff needed more than {RHS_BUDGET} evaluations by t = {t:.3g} s: "
                        "is the force model a pure, smooth function of the state?")
        return self.law(t, state, du, dv)


def _state(speed: float, commanded: float) -> np.ndarray:
    return np.array([0.0, 0.0, 0.0, speed, 0.0, 0.0, commanded / R])


def test_pd_law_is_eq_12_between_the_holds():
    law = _law()
    g = SpeedGains()
    state = _state(30.0 * MH, 50.0 * MH)
    expected = -g.kp * (30.0 * MH - 40.0 * MH) - g.kd1 * 1e-4 - g.kd2 * -2e-4
    assert law(0.0, state, 1e-4, -2e-4) == pytest.approx(expected, rel=1e-12)


def test_pd_law_holds_at_v_max_and_v_min():
    law = _law()
    too_slow = 10.0 * MH  # V < Vd: the law wants a faster wheel
    too_fast = 90.0 * MH
    # (Exactly at the bound, Omega R can round one ulp below v_max; the tests sit just past it.)
    at_v_max, at_v_min = ROVER.v_max * (1.0 + 1e-12), V_MIN * (1.0 - 1e-12)
    assert law(0.0, _state(too_slow, at_v_max), 0.0, 0.0) == 0.0
    assert law(0.0, _state(too_slow, 1.01 * ROVER.v_max), 0.0, 0.0) == 0.0
    assert law(0.0, _state(too_fast, at_v_max), 0.0, 0.0) < 0.0  # may come down from v_max
    assert law(0.0, _state(too_fast, at_v_min), 0.0, 0.0) == 0.0  # never below v_min: no locking
    assert law(0.0, _state(too_slow, at_v_min), 0.0, 0.0) > 0.0  # may rise from v_min
    assert law(0.0, _state(too_slow, 0.9 * ROVER.v_max), 0.0, 0.0) > 0.0  # below v_max: acts


def test_line_steer_eq_14_signs_and_clip():
    gains = PathGains()
    # Line along +X through the origin; the rover is 1 m to its left, on the line's heading.
    assert line_steer(0.0, 1.0, 0.0, (0.0, 0.0), 0.0, gains, 0.5) == pytest.approx(-gains.kd)
    assert line_steer(0.0, -1.0, 0.0, (0.0, 0.0), 0.0, gains, 0.5) == pytest.approx(gains.kd)
    # On the line but heading 0.1 rad to the right of it: steer left by Kh * 0.1.
    assert line_steer(5.0, 0.0, -0.1, (0.0, 0.0), 0.0, gains, 0.5) == pytest.approx(gains.kh * 0.1)
    assert line_steer(0.0, 100.0, 0.0, (0.0, 0.0), 0.0, gains, 0.2) == -0.2


def _perpendicular_to_centre(turn) -> np.ndarray:
    """Angle between each wheel's rolling direction and the radius to the turn centre, minus 90 deg."""
    delta = turn.wheel_angles(ROVER)
    centre = np.array([turn.centre_x, 1.0 / turn.curvature])
    radius = centre[None, :] - np.column_stack([ROVER.wheel_x, ROVER.wheel_y])
    heading = np.column_stack([np.cos(delta), np.sin(delta)])
    return np.sum(heading * radius, axis=1) / np.linalg.norm(radius, axis=1)


@pytest.mark.parametrize("make_turn", [front_turn, front_rear_turn])
def test_all_wheel_ackermann_rolls_about_one_centre(make_turn):
    turn = make_turn(ROVER, math.radians(4.0), "all")
    assert np.max(np.abs(_perpendicular_to_centre(turn))) < 1e-12
    # Steering only the mode's own axles (the paper's): those wheels still point about the
    # centre, the middle wheels stay at 0 (and so cannot).
    paper = make_turn(ROVER, math.radians(4.0))
    steered = paper.steered()
    np.testing.assert_array_equal(steered[2:4], False)
    assert np.max(np.abs(_perpendicular_to_centre(paper)[steered])) < 1e-12
    np.testing.assert_array_equal(paper.wheel_angles(ROVER)[2:4], 0.0)
    delta = turn.wheel_angles(ROVER)
    assert delta[0] > delta[1] > 0.0  # left turn: the inner (left) front wheel steers more
    if make_turn is front_turn:
        assert np.allclose(delta[4:], 0.0)  # rear wheels on the turn centre's line
    else:
        assert delta[4] < 0.0 and delta[5] < 0.0  # rear wheels opposite
    ratios = turn.wheel_rate_ratios(ROVER)
    assert ratios[0] < ratios[1]  # inner wheels turn slower (electronic differential)


@pytest.mark.parametrize(("vehicle_model", "axles"), [("paper", "front_rear"), ("per_wheel", "all")])
def test_stiff_pd_speed_settles_at_vd_and_the_quasi_static_fixed_point(vehicle_model, axles):
    """Eqs. 12–13 with the full stiff dynamics, 120 s on a 20 deg drift slope: V settles at Vd
    and Omega at the fixed point that solve_for_speed finds for the same heading and the speed
    the loop holds then (V lags Vd by dOmega/dt / Kp while the heading, and so the slip, changes)."""
    model = RoverModel(ROVER, load_soil("drift"), vehicle_model=vehicle_model)
    turn = front_rear_turn(ROVER, math.radians(4.0), axles)
    slope = math.radians(20.0)
    law = BudgetedLaw(_law(40.0))
    state0 = [0.0, 0.0, math.pi / 2, 40.0 * MH, 0.0, 0.0, 40.0 * MH / R]
    t = np.linspace(0.0, 120.0, 61)
    solution = integrate_stiff(model, slope, state0, t, turn, law)
    assert solution.success
    speed = np.hypot(solution.y[3], solution.y[4])
    assert np.max(np.abs(speed[t >= 10.0] / (40.0 * MH) - 1.0)) < 1e-3
    psi_end = solution.y[2, -1]
    solver = QuasiStaticSolver(model)
    omega, fixed = solve_for_speed(
        solver, speed[-1], model.rate_ratios(turn), turn.wheel_angles(ROVER),
        gravity_in_body(slope, psi_end, ROVER.gravity), (V_MIN / R, ROVER.v_max / R),
    )
    assert solution.y[6, -1] == pytest.approx(omega, rel=1e-3)
    assert solution.y[3, -1] == pytest.approx(fixed.u, rel=1e-3)
    assert solution.y[5, -1] == pytest.approx(fixed.r, rel=1e-3)
    # The commanded speed started at 40 m/h and had to rise well above it: the loop acted.
    assert solution.y[6, -1] * R > 60.0 * MH


def test_stiff_pd_speed_holds_at_v_max():
    """Straight up a 21 deg drift slope Vd is out of reach: Vbar rises to v_max and stays there."""
    model = RoverModel(ROVER, load_soil("drift"))
    straight = front_turn(ROVER, 0.0)
    law = BudgetedLaw(_law(40.0))
    state0 = [0.0, 0.0, math.pi / 2, 40.0 * MH, 0.0, 0.0, 40.0 * MH / R]
    t = np.linspace(0.0, 30.0, 31)
    solution = integrate_stiff(model, math.radians(21.0), state0, t, straight, law)
    commanded = solution.y[6] * R
    assert solution.success
    assert np.max(commanded) <= ROVER.v_max * (1.0 + 1e-6)  # at most the integrator's step overshoot
    assert commanded[-1] == pytest.approx(ROVER.v_max, rel=1e-6)
    assert np.hypot(solution.y[3, -1], solution.y[4, -1]) < 40.0 * MH
