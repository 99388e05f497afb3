"""Stiff integration of the full dynamics (Eqs. 10–11) and the quasi-static propagation
(METHOD §4): steady slip, mirror symmetry, and agreement of the two after the transient.

State of the full dynamics: ``[X, Y, psi, u, v, r, Omega]``. The stiff runs are kept to minutes
of simulated time (about 1 s of CPU per 20 simulated minutes).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.dynamics import full_rhs, integrate_stiff, propagate_quasi_static
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, kinematic_velocity
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_slip_loc.physics.steering import Turn, front_rear_turn, front_turn

ROVER = load_rover()
RADIUS = ROVER.wheel_radius
NOMINAL_RATE = ROVER.v_nominal / RADIUS  # rad/s: rim speed v_c
MIRROR_STATE = np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0, 1.0])  # X, Y, psi, u, v, r, Omega under y -> -y


def start_state(model: RoverModel, turn: Turn, psi0: float = 0.0) -> np.ndarray:
    """At (0, 0, psi0), moving at the kinematic velocity of rim speed v_c (u0 ~ v_c, no slip yet)."""
    kinematic = kinematic_velocity(ROVER, model.rate_ratios(turn) * NOMINAL_RATE, turn.wheel_angles(ROVER), model.vehicle_model)
    return np.array([0.0, 0.0, psi0, *kinematic, NOMINAL_RATE])


def quasi_static_track(model: RoverModel, turn: Turn, slope: float, psi0: float, intervals: int, interval_s: float, substeps: int = 1) -> np.ndarray:
    """Pose (X, Y, psi) after each of ``intervals`` quasi-static intervals, shape (intervals + 1, 3)."""
    solver = QuasiStaticSolver(model)
    omega, delta = model.rate_ratios(turn) * NOMINAL_RATE, turn.wheel_angles(ROVER)
    pose = [(0.0, 0.0, psi0)]
    for _ in range(intervals):
        step = propagate_quasi_static(solver, *pose[-1], interval_s, omega, delta,
                                      lambda psi: gravity_in_body(slope, psi, ROVER.gravity), substeps=substeps)
        assert step.end.converged
        pose.append((step.x, step.y, step.psi))
    return np.array(pose)


def test_straight_driving_on_flat_ground_settles_at_a_constant_positive_slip():
    model = RoverModel(ROVER, load_soil("drift"))
    straight = Turn(0.0, 0.0)
    state0 = np.array([0.0, 0.0, 0.0, ROVER.v_nominal, 0.0, 0.0, NOMINAL_RATE])  # u0 = v_c, constant Omega
    times = np.array([0.0, 1.0, 5.0, 10.0, 20.0, 40.0, 60.0])
    run = integrate_stiff(model, 0.0, state0, times, straight)
    assert run.success
    rates = np.array([full_rhs(model, 0.0, t, y, straight, None) for t, y in zip(run.t, run.y.T)])
    assert rates[0, 3] < -1e-3, "at u0 = R Omega there is no thrust, only compaction resistance: it slows down"
    after = slice(1, None)  # t >= 1 s: the transient (milliseconds) is over
    assert np.all(np.abs(rates[after, 3]) < 1e-9), "du/dt -> 0"
    slip = np.array([model.wheel_state(*y[3:6], np.full(6, y[6]), np.zeros(6), np.full(6, ROVER.static_wheel_load())).slip for y in run.y.T])
    steady = slip[after]
    assert np.all(steady > 0.0)
    assert np.ptp(steady) < 1e-9, "slip constant after the transient"
    np.testing.assert_allclose(run.y[4:6, after], 0.0, atol=1e-15)  # no lateral motion, no yaw
    balance = QuasiStaticSolver(model).solve(NOMINAL_RATE, np.zeros(6), gravity_in_body(0.0, 0.0, ROVER.gravity))
    np.testing.assert_allclose(steady, balance.wheels.slip[0], rtol=1e-6)
    assert run.y[3, -1] == pytest.approx(balance.u, rel=1e-6)
    assert run.y[0, -1] == pytest.approx(balance.u * times[-1], rel=1e-4)  # it moved at the balanced speed


@pytest.mark.parametrize(("vehicle_model", "axles"), [("paper", "front"), ("per_wheel", "front"), ("per_wheel", "all")])
def test_mirrored_steering_gives_a_mirrored_trajectory_stiff(vehicle_model, axles):
    """Flat ground, psi0 = 0: steering by -delta mirrors the trajectory about the X axis."""
    delta_deg = 3.0
    model = RoverModel(ROVER, load_soil("cloddy"), vehicle_model=vehicle_model)
    times = np.linspace(0.0, 600.0, 11)
    left_turn, right_turn = front_turn(ROVER, math.radians(delta_deg), axles), front_turn(ROVER, math.radians(-delta_deg), axles)
    left = integrate_stiff(model, 0.0, start_state(model, left_turn), times, left_turn)
    right = integrate_stiff(model, 0.0, start_state(model, right_turn), times, right_turn)
    assert left.success and right.success
    assert left.y[1, -1] > 0.5 and left.y[2, -1] > 0.1, "a real left turn"
    mirrored = right.y * MIRROR_STATE[:, None]
    np.testing.assert_allclose(mirrored[:2], left.y[:2], rtol=0.0, atol=1e-7)  # m
    np.testing.assert_allclose(mirrored[2], left.y[2], rtol=0.0, atol=1e-9)  # rad
    np.testing.assert_allclose(mirrored[3:6], left.y[3:6], rtol=1e-7, atol=1e-14)


@pytest.mark.parametrize(("vehicle_model", "axles"), [("paper", "front"), ("per_wheel", "front"), ("per_wheel", "all")])
def test_mirrored_steering_gives_a_mirrored_trajectory_quasi_static(vehicle_model, axles):
    model = RoverModel(ROVER, load_soil("cloddy"), vehicle_model=vehicle_model)
    left = quasi_static_track(model, front_turn(ROVER, math.radians(3.0), axles), 0.0, 0.0, 10, 60.0)
    right = quasi_static_track(model, front_turn(ROVER, math.radians(-3.0), axles), 0.0, 0.0, 10, 60.0)
    assert left[-1, 1] > 0.5 and left[-1, 2] > 0.1
    np.testing.assert_allclose(right[:, 0], left[:, 0], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(right[:, 1], -left[:, 1], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(right[:, 2], -left[:, 2], rtol=0.0, atol=1e-11)


@pytest.mark.parametrize(("vehicle_model", "axles"), [("paper", "front_rear"), ("per_wheel", "all")])
def test_stiff_and_quasi_static_integration_agree_after_the_transient(vehicle_model, axles):
    """20 min on a 10 deg drift slope, front and rear steered by 4 deg, constant wheel rates,
    starting uphill. The quasi-static track with 60 s intervals (Heun's rule, second order)
    stays within a few cm of the stiff one over ~13 m; with 4 substeps per interval the gap
    shrinks by the factor ~16 of a second-order method (at least 8 required): the gap is the
    quasi-static time step, not a difference between the models. (With the middle wheels at 0
    the yaw rate varies more with the heading on the slope than with six-wheel Ackermann:
    the 60 s step's gap is 1.8 cm there, below 1 cm with all six steered.)"""
    model = RoverModel(ROVER, load_soil("drift"), vehicle_model=vehicle_model)
    turn = front_rear_turn(ROVER, math.radians(4.0), axles)
    slope, psi0, duration = math.radians(10.0), 0.5 * math.pi, 1200.0
    stiff = integrate_stiff(model, slope, start_state(model, turn, psi0), np.linspace(0.0, duration, 21), turn)
    assert stiff.success
    stiff_end = stiff.y[:, -1]
    travelled = np.sum(np.hypot(np.diff(stiff.y[0]), np.diff(stiff.y[1])))
    assert travelled > 10.0
    coarse = quasi_static_track(model, turn, slope, psi0, 20, 60.0)
    fine = quasi_static_track(model, turn, slope, psi0, 20, 60.0, substeps=4)
    coarse_gap = math.hypot(*(coarse[-1, :2] - stiff_end[:2]))
    fine_gap = math.hypot(*(fine[-1, :2] - stiff_end[:2]))
    assert coarse_gap < 0.03  # m: "a few cm" over ~13 m
    assert fine_gap < coarse_gap / 8.0
    assert abs(coarse[-1, 2] - stiff_end[2]) < 1e-4  # rad
    # Along the way too, not only at the end.
    gaps = np.hypot(coarse[:, 0] - stiff.y[0], coarse[:, 1] - stiff.y[1])
    assert np.max(gaps) < 0.03
    # The stiff run's velocities sit on the quasi-static balance at its own heading.
    balance = QuasiStaticSolver(model).solve(model.rate_ratios(turn) * NOMINAL_RATE, turn.wheel_angles(ROVER),
                                             gravity_in_body(slope, stiff_end[2], ROVER.gravity))
    np.testing.assert_allclose(stiff_end[3:6], [balance.u, balance.v, balance.r], rtol=1e-5)
