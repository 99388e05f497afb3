"""The two vehicle models (METHOD §1 Eq. 5, §4): ``paper`` (one commanded wheel rate, one slip
against the rover's speed) and ``per_wheel`` (per-wheel slip, electronic differential), tested
from the physics: Eq. 5 identities, straight-line equivalence, mirror symmetry, the kinematic
(no-slip) motion of a partially steered rover against the bicycle model, and the quasi-static
solver's root on every soil."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.dynamics import integrate_stiff
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, kinematic_velocity, rigid_wheel_rates
from rover_slip_loc.physics.rover_model import RoverModel, check_vehicle, gravity_in_body, rover_speed, slip_ratio, wheel_slips
from rover_slip_loc.physics.steering import front_rear_turn, front_turn, turn

ROVER = load_rover()
R = ROVER.wheel_radius
RATE = ROVER.v_nominal / R  # Omega of the nominal speed v_c [rad/s]
MIRROR_WHEELS = [1, 0, 3, 2, 5, 4]
SOILS = ("cloddy", "mixed", "drift", "hard")


# --- Eq. 5 ------------------------------------------------------------------------------------


def test_paper_slip_is_one_slip_against_the_rover_speed():
    """Eq. 5 of the paper: s = 1 - V / (R Omega) driving, R Omega / V - 1 braking, with V the
    centre of mass's speed hypot(u, v), the same on every wheel whatever the yaw rate."""
    model = RoverModel(ROVER, load_soil("drift"))
    delta = np.radians([3.0, 2.5, 0.0, 0.0, -3.0, -2.5])
    for u, v, r, rim in [(0.010, 0.0007, 0.003, 0.0111), (0.012, -0.001, -0.002, 0.0111), (0.011, 0.0, 0.0, 0.0111)]:
        wheels = model.wheel_state(u, v, r, np.full(6, rim / R), delta, np.full(6, 190.0))
        speed = math.hypot(u, v)
        expected = 1.0 - speed / rim if rim >= speed else rim / speed - 1.0
        np.testing.assert_allclose(wheels.slip, expected, rtol=1e-8)  # SPEED_EPS regularises at 4e-9
        assert np.all(wheels.slip == wheels.slip[0])  # one slip for all six
        # The yaw rate moves each wheel centre but not the slip.
        other = model.wheel_state(u, v, -3.0 * r, np.full(6, rim / R), delta, np.full(6, 190.0))
        np.testing.assert_array_equal(other.slip, wheels.slip)
        assert not np.allclose(other.sideslip, wheels.sideslip) or r == 0.0  # the sideslip stays per wheel


def test_paper_slip_uses_the_mean_commanded_rate_and_is_driving_when_sliding_back():
    """Measured (noisy) rates are averaged into the one commanded rate; a rover sliding
    backwards with its wheels turning forwards slips fully (s = 1), as per wheel it would."""
    rates = RATE * np.array([1.01, 0.99, 1.02, 0.98, 1.0, 1.0])
    np.testing.assert_allclose(wheel_slips("paper", R * rates, 0.01, 0.0, np.zeros(6)), slip_ratio(R * RATE, 0.01), rtol=1e-12)
    assert rover_speed(-0.01, 0.002) == pytest.approx(-math.hypot(0.01, 0.002))
    np.testing.assert_array_equal(wheel_slips("paper", R * np.full(6, RATE), -0.005, 0.0, np.zeros(6)), 1.0)
    np.testing.assert_array_equal(wheel_slips("per_wheel", R * np.full(6, RATE), -0.005, 0.0, np.full(6, -0.005)), 1.0)


def test_unknown_vehicle_model_and_contradictory_axles_are_refused():
    with pytest.raises(ConfigError, match="vehicle_model = 'paperr': allowed values are paper, per_wheel"):
        RoverModel(ROVER, load_soil("drift"), vehicle_model="paperr")
    with pytest.raises(ConfigError, match="with vehicle_model 'paper' the allowed values are front, front_rear"):
        check_vehicle("paper", "all")
    assert check_vehicle("per_wheel", "all") == "per_wheel"
    with pytest.raises(ConfigError, match="steered_axles = 'front' contradicts steering mode 'front_rear'.*allowed values are front_rear, all"):
        turn(ROVER, "front_rear", 0.05, "front")
    with pytest.raises(ConfigError, match="steered_axles = 'middle': allowed values are front, front_rear, all"):
        turn(ROVER, "front", 0.05, "middle")


# --- the two models agree where they coincide: straight on level ground ---------------------------


@pytest.mark.parametrize("soil", SOILS)
def test_the_models_agree_exactly_straight_on_level_ground(soil):
    """Straight (no steering, no yaw, no sideslip) each wheel centre moves at u, so the per-wheel
    slip equals the paper's against hypot(u, 0) = u: the forces are bitwise equal, and so are the
    balanced states and the stiff trajectories to the solvers' tolerances."""
    paper, per_wheel = (RoverModel(ROVER, load_soil(soil), vehicle_model=m) for m in ("paper", "per_wheel"))
    gravity = gravity_in_body(0.0, 0.3, ROVER.gravity)
    straight = front_turn(ROVER, 0.0)
    for u in (0.5 * ROVER.v_nominal, ROVER.v_nominal, 1.5 * ROVER.v_nominal):
        a, wa = paper.accelerations(u, 0.0, 0.0, paper.rate_ratios(straight) * RATE, np.zeros(6), gravity)
        b, wb = per_wheel.accelerations(u, 0.0, 0.0, per_wheel.rate_ratios(straight) * RATE, np.zeros(6), gravity)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(wa.slip, wb.slip)
    balanced = [QuasiStaticSolver(m).solve(m.rate_ratios(straight) * RATE, np.zeros(6), gravity) for m in (paper, per_wheel)]
    assert balanced[0].converged and balanced[1].converged
    assert balanced[0].u == pytest.approx(balanced[1].u, rel=1e-9)
    np.testing.assert_allclose(balanced[0].wheels.slip, balanced[1].wheels.slip, rtol=1e-7, atol=1e-12)
    state0 = [0.0, 0.0, 0.3, ROVER.v_nominal, 0.0, 0.0, RATE]
    runs = [integrate_stiff(m, 0.0, state0, np.linspace(0.0, 300.0, 4), straight) for m in (paper, per_wheel)]
    np.testing.assert_allclose(runs[0].y, runs[1].y, rtol=1e-9, atol=1e-12)


# --- mirror symmetry --------------------------------------------------------------------------------


@pytest.mark.parametrize(("vehicle_model", "mode", "axles"), [
    ("paper", "front", "front"), ("paper", "front_rear", "front_rear"),
    ("per_wheel", "front", "front"), ("per_wheel", "front_rear", "all"),
])
def test_mirrored_steering_gives_a_mirrored_balance(vehicle_model, mode, axles):
    """Reflecting y -> -y maps a left turn on the left-tilted slope onto a right turn on the
    right-tilted one: u and the slips stay, v, r and the sideslips flip, wheel by wheel."""
    model = RoverModel(ROVER, load_soil("mixed"), vehicle_model=vehicle_model)
    left, right = turn(ROVER, mode, math.radians(4.0), axles), turn(ROVER, mode, math.radians(-4.0), axles)
    gravity = gravity_in_body(math.radians(12.0), math.radians(35.0), ROVER.gravity)
    a = QuasiStaticSolver(model).solve(model.rate_ratios(left) * RATE, left.wheel_angles(ROVER), gravity)
    b = QuasiStaticSolver(model).solve(model.rate_ratios(right) * RATE, right.wheel_angles(ROVER), gravity * [1.0, -1.0, 1.0])
    assert a.converged and b.converged and abs(a.r) > 1e-4
    np.testing.assert_allclose([b.u, b.v, b.r], [a.u, -a.v, -a.r], rtol=1e-7, atol=1e-13)
    np.testing.assert_allclose(b.wheels.slip, a.wheels.slip[MIRROR_WHEELS], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(b.wheels.sideslip, -a.wheels.sideslip[MIRROR_WHEELS], rtol=1e-6, atol=1e-12)


# --- the kinematic (no-slip) motion of a partially steered rover -----------------------------------


@pytest.mark.parametrize("pair_angles", ["ackermann", "equal"])
@pytest.mark.parametrize("steer_deg", [2.0, -4.0, 10.0])
def test_kinematic_velocity_is_the_bicycle_model_of_the_steered_pair(steer_deg, pair_angles):
    """Front steering (middle and rear at 0): the kinematic motion is the bicycle model of
    wheelbase L about the rear axle, r / u = tan(delta) / L, the rear axle's centre moving
    straight; front and rear steered (middle at 0): r / u = tan(delta) / (L / 2), the midpoint
    moving straight. In the paper model its speed is R Omega (Eq. 5 at zero slip). The middle
    wheels' no-sideslip condition, which no motion can meet too, must not pull it to a crawl."""
    delta_b = math.radians(steer_deg)
    rates = np.full(6, RATE)
    front = front_turn(ROVER, delta_b, pair_angles=pair_angles).wheel_angles(ROVER)
    u, v, r = kinematic_velocity(ROVER, rates, front)
    # Equal angles meet no single centre: the least-sideslip compromise, up to 2.4 % off at 10 deg.
    tol = 1e-12 if pair_angles == "ackermann" else 3e-2
    assert r / u == pytest.approx(math.tan(delta_b) / ROVER.wheelbase, rel=tol)
    assert v + r * ROVER.axle_x[2] == pytest.approx(0.0, abs=1e-15 + tol * abs(v))
    assert math.hypot(u, v) == pytest.approx(R * RATE, rel=1e-12)
    both = front_rear_turn(ROVER, delta_b, pair_angles=pair_angles).wheel_angles(ROVER)
    u, v, r = kinematic_velocity(ROVER, rates, both)
    assert r / u == pytest.approx(math.tan(delta_b) / (0.5 * ROVER.wheelbase), rel=tol)
    assert v + r * 0.5 * (ROVER.axle_x[0] + ROVER.axle_x[2]) == pytest.approx(0.0, abs=1e-15 + tol * abs(v))
    assert math.hypot(u, v) == pytest.approx(R * RATE, rel=1e-12)


def test_kinematic_velocity_per_wheel_fits_the_rim_speeds():
    """per_wheel: the size of the kinematic motion is the least-squares fit of the six rim
    speeds; with the differential's rates for the same turn it is exact (every rim speed met
    by a steered or on-axle wheel), and the rigid rates it implies are those rates."""
    steer = front_rear_turn(ROVER, math.radians(4.0))
    ratios = steer.wheel_rate_ratios(ROVER)
    u, v, r = kinematic_velocity(ROVER, ratios * RATE, steer.wheel_angles(ROVER), "per_wheel")
    assert math.hypot(u, v) == pytest.approx(R * RATE, rel=1e-3)
    assert r == pytest.approx(steer.yaw_rate(math.hypot(u, v)), rel=1e-12)
    rigid = rigid_wheel_rates(ROVER, ratios * RATE, steer.wheel_angles(ROVER), "per_wheel")
    np.testing.assert_allclose(rigid[[0, 1, 4, 5]], (ratios * RATE)[[0, 1, 4, 5]], rtol=1e-3)
    # The paper model drives every wheel at one rate: its rigid rates are their mean.
    noisy = RATE * np.array([1.01, 0.99, 1.02, 0.98, 1.0, 1.0])
    np.testing.assert_allclose(rigid_wheel_rates(ROVER, noisy, steer.wheel_angles(ROVER)), np.mean(noisy), rtol=1e-15)


# --- the quasi-static solver finds the physical root everywhere -------------------------------------

GRAVITY_CASES = {"level": (0.0, 0.0), "uphill": (15.0, 90.0), "downhill": (15.0, -90.0),
                 "tilted left": (15.0, 0.0), "tilted right": (15.0, 180.0)}


@pytest.mark.parametrize("soil", SOILS)
@pytest.mark.parametrize("vehicle_model", ["paper", "per_wheel"])
def test_first_guess_leads_newton_to_the_forward_stable_root(soil, vehicle_model):
    """Every soil (the test-only hard one too), front and front-rear steering, both turn
    directions, up, down and across the slope: a fresh solver converges to a balance with the
    rover moving forwards near the commanded speed, turning the way it steers (unless across
    the slope, where gravity's yaw moment can win on the weak soils), and the balance is an attractor of
    Eqs. 10–11 (every eigenvalue of their Jacobian in u, v, r negative: what the stiff
    dynamics settle to, not a spurious root)."""
    model = RoverModel(ROVER, load_soil(soil), vehicle_model=vehicle_model)
    for mode, sign, (slope_deg, heading_deg) in itertools.product(("front", "front_rear"), (1.0, -1.0), GRAVITY_CASES.values()):
        steer = turn(ROVER, mode, sign * math.radians(4.0))
        omega, delta = model.rate_ratios(steer) * RATE, steer.wheel_angles(ROVER)
        gravity = gravity_in_body(math.radians(slope_deg), math.radians(heading_deg), ROVER.gravity)
        state = QuasiStaticSolver(model).solve(omega, delta, gravity)
        case = (mode, sign, slope_deg, heading_deg)
        assert state.converged, case
        assert 0.5 * ROVER.v_nominal < state.u < 1.5 * ROVER.v_nominal, case
        if heading_deg % 180.0 == 90.0 or slope_deg == 0.0:  # across a slope gravity may turn it the other way
            assert np.sign(state.r) == sign, case  # it turns the way it steers
        x = np.array([state.u, state.v, state.r])
        jac = np.empty((3, 3))
        for k in range(3):
            h = np.zeros(3)
            h[k] = 1e-7 * (ROVER.v_nominal if k < 2 else 1e-2)
            jac[:, k] = (model.accelerations(*(x + h), omega, delta, gravity)[0] - model.accelerations(*(x - h), omega, delta, gravity)[0]) / (2 * h[k])
        assert np.all(np.linalg.eigvals(jac).real < 0.0), case


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("heading_deg", [90.0, -90.0])
def test_balance_on_hard_ground_is_where_the_stiff_dynamics_settle(sign, heading_deg):
    """On the test-only hard soil (the over-constrained paper rover's worst case), the stiff
    dynamics started at the commanded speed settle on the quasi-static balance."""
    model = RoverModel(ROVER, load_soil("hard"))
    steer = front_rear_turn(ROVER, sign * math.radians(4.0))
    slope, psi = math.radians(10.0), math.radians(heading_deg)
    stiff = integrate_stiff(model, slope, [0.0, 0.0, psi, ROVER.v_nominal, 0.0, 0.0, RATE], np.array([0.0, 2.0]), steer)
    assert stiff.success
    balance = QuasiStaticSolver(model).solve(np.full(6, RATE), steer.wheel_angles(ROVER), gravity_in_body(slope, stiff.y[2, -1], ROVER.gravity))
    np.testing.assert_allclose(stiff.y[3:6, -1], [balance.u, balance.v, balance.r], rtol=1e-5, atol=1e-12)
