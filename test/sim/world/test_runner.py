"""The simulation runner (rover_sim.world.runner.simulate) on the study's scenarios: holds, slip signs,
the kinematic limit on hard ground, and agreement with independent re-integrations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import MH, load_rover, load_soil
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_sim.world.scenarios import load_scenario
from rover_sim.studies.traversability import (
    ackermann_reference,
    final_position_difference,
    kinematic_radius,
    replay_quasi_static,
    replay_stiff,
    run_drive,
    scenario_turn,
)

ROVER = load_rover()
V_MIN = 3.6 * MH


def _slope_run(**overrides):
    return run_drive(load_scenario("slope_20_drift", overrides), ROVER)


def test_records_the_full_time_series():
    run = _slope_run(duration_h=0.1)
    traj = run.trajectory
    n = len(traj.t)
    assert n == 7 and traj.t[-1] == pytest.approx(360.0)
    for name in ("x", "y", "psi", "u", "v", "r", "commanded_speed", "target_speed"):
        assert getattr(traj, name).shape == (n,), name
        assert np.all(np.isfinite(getattr(traj, name))), name
    for name in ("wheel_rates", "steer", "slip", "sideslip"):
        assert getattr(traj, name).shape == (n, 6), name
        assert np.all(np.isfinite(getattr(traj, name))), name
    assert np.allclose(traj.steer, traj.steer[0])  # constant all-wheel Ackermann command
    assert traj.steer[0, 0] > 0.0 > traj.steer[0, 4]  # front and rear steered opposite


def test_progress_is_reported_up_to_one():
    seen: list[float] = []
    run_drive(load_scenario("slope_10_cloddy", {"duration_h": 0.1}), ROVER, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0) and len(seen) == 6


def test_commanded_speed_held_at_v_max_never_above():
    """Up a 21.5 deg drift slope the speed loop needs more than v_max: it is held there."""
    traj = _slope_run(slope_deg=21.5, duration_h=0.2).trajectory
    held = traj.commanded_speed >= ROVER.v_max * (1.0 - 1e-9)
    assert held.sum() >= 3  # the hold engaged (else this test proves nothing)
    assert np.max(traj.commanded_speed) <= ROVER.v_max * (1.0 + 1e-12)
    assert np.all(traj.speed[held] < 40.0 * MH)  # held: Vd out of reach
    assert np.all(traj.wheel_rates > 0.0)


def test_wheels_never_lock_commanded_speed_held_at_v_min():
    """Straight down a 25 deg cloddy slope at Vd = 4 m/h the loop would brake below v_min."""
    run = run_drive(
        load_scenario("slope_20_cloddy", {
            "slope_deg": 25.0, "duration_h": 0.1, "steering.steer_deg": 0.0,
            "initial_pose.heading_deg": -90.0, "speed_control.target_speed_mh": 4.0,
        }),
        ROVER,
    )
    traj = run.trajectory
    assert np.all(traj.commanded_speed >= V_MIN * (1.0 - 1e-12))
    assert np.any(traj.commanded_speed <= V_MIN * (1.0 + 1e-9))  # the hold engaged
    assert np.all(traj.wheel_rates > 0.0)
    assert np.all(traj.speed > 4.0 * MH)  # held at v_min the rover rolls faster than Vd


@pytest.mark.parametrize(("heading_deg", "sign"), [(90.0, 1.0), (-90.0, -1.0)])
def test_slip_positive_uphill_negative_downhill(heading_deg, sign):
    run = run_drive(
        load_scenario("slope_10_cloddy", {"steering.steer_deg": 0.0, "initial_pose.heading_deg": heading_deg, "duration_h": 0.05}),
        ROVER,
    )
    assert np.all(sign * run.trajectory.slip > 0.0)


def test_slip_follows_the_slope_around_a_loop():
    """On a 20 deg slope the slip is driving (> 0) while climbing and braking (< 0) while descending.
    (1.5 h: the paper's rover, middle wheels unsteered, turns slower across the slope than the
    six-wheel-steered one did and starts descending only after the first hour.)"""
    traj = _slope_run(soil="cloddy", duration_h=1.5).trajectory
    climbing = np.sin(traj.psi) > 0.7
    descending = np.sin(traj.psi) < -0.7
    assert climbing.sum() > 5 and descending.sum() > 5
    assert np.all(traj.slip[climbing] > 0.0)
    assert np.all(traj.slip[descending] < 0.0)


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle through the points: centre (xc, yc) and radius."""
    a = np.column_stack([x, y, np.ones_like(x)])
    sol = np.linalg.lstsq(a, x**2 + y**2, rcond=None)[0]
    xc, yc = 0.5 * sol[0], 0.5 * sol[1]
    return xc, yc, math.sqrt(sol[2] + xc**2 + yc**2)


def test_hard_flat_ground_loop_converges_to_the_kinematic_circle():
    """Six-wheel Ackermann with the electronic differential (per_wheel, all axles) on soil
    `hard`: nothing slips, the CoM runs on the Ackermann circle, whose radius is
    hypot(R_turn, x_cm - x_rear) and whose centre is on the rear-axle line (bicycle model)."""
    scenario = load_scenario("loop_cloddy", {"soil": "hard", "duration_h": 1.5, "vehicle_model": "per_wheel",
                                             "steering.steered_axles": "all"})
    run = run_drive(scenario, ROVER)
    traj = run.trajectory
    r_turn = kinematic_radius(scenario, ROVER)
    assert r_turn == pytest.approx(ROVER.wheelbase / math.tan(math.radians(2.0)))
    x_rear = ROVER.axle_x[2]
    xc, yc, radius = _fit_circle(traj.x, traj.y)
    assert radius == pytest.approx(math.hypot(r_turn, 0.0 - x_rear), abs=5e-3)
    # Start at the origin heading north: the centre is R_turn to the west, level with the rear axle.
    assert xc == pytest.approx(-r_turn, abs=5e-3)
    assert yc == pytest.approx(x_rear, abs=5e-3)
    assert np.max(np.abs(np.hypot(traj.x - xc, traj.y - yc) - radius)) < 1e-3
    no_slip = ackermann_reference(scenario, ROVER, traj.t)
    assert np.max(np.hypot(traj.x - no_slip[:, 0], traj.y - no_slip[:, 1])) < 5e-3
    assert np.max(np.abs(traj.psi - no_slip[:, 2])) < 1e-4
    # Whereas the bicycle model itself differs only by the reference-point geometry (~0.6 m).
    offset = np.hypot(traj.x - run.kinematic[:, 0], traj.y - run.kinematic[:, 1])
    assert 0.05 < np.max(offset) < 2.0 * abs(x_rear) + 0.01


def _steady_cornering(soil: str, delta: np.ndarray, rim_speed: float) -> tuple[float, float, float]:
    """The steady turn of the paper model on level ground, computed independently of
    RoverModel and the quasi-static solver: the unknowns are the common slip s, the body
    slip angle beta (of the CoM velocity) and the path curvature rho = r / V; the CoM moves
    at V = R Omega (1 - s) (Eq. 5, driving); each wheel's sideslip follows from its centre's
    velocity per unit V, (cos beta - rho y, sin beta + rho x), rotated by its steering; its
    forces come from the single-wheel contact model; and the body-frame balance of the steady
    turn is sum X = -m V^2 rho sin beta, sum Y = m V^2 rho cos beta, sum N = 0 (Eqs. 10–11
    with constant u, v, r). Returns (s, beta, rho)."""
    from scipy.optimize import fsolve

    from rover_slip_loc.physics.terramechanics import ContactModel

    contact = ContactModel(load_soil(soil), ROVER.wheel_radius, ROVER.wheel_width, ROVER.tyre_pressure, ROVER.gravity)
    x, y, c, sn = ROVER.wheel_x, ROVER.wheel_y, np.cos(delta), np.sin(delta)
    load = np.full(6, ROVER.static_wheel_load())

    def balance(p):
        slip, beta, rho = p
        vx, vy = math.cos(beta) - rho * y, math.sin(beta) + rho * x
        alpha = np.arctan2(-sn * vx + c * vy, c * vx + sn * vy)
        f = contact.solve(load, np.full(6, slip), alpha)
        big_x = np.sum(f.fx * c - f.fy * sn)
        big_y = np.sum(f.fx * sn + f.fy * c)
        yaw = np.sum(f.fx * (-y * c + x * sn) + f.fy * (y * sn + x * c) + f.mz)
        speed2 = (rim_speed * (1.0 - slip)) ** 2
        scale = ROVER.mass * ROVER.gravity  # the equations in units of the weight
        return [(big_x + ROVER.mass * speed2 * rho * math.sin(beta)) / scale,
                (big_y - ROVER.mass * speed2 * rho * math.cos(beta)) / scale, yaw / scale]

    solution, _, status, message = fsolve(balance, [0.0, 0.0, math.tan(abs(delta[0])) / ROVER.wheelbase], xtol=1e-13, full_output=True)
    assert status == 1, message
    return tuple(solution)


def test_paper_model_on_hard_ground_turns_on_the_circle_of_the_lateral_force_balance():
    """The paper's rover (front pair steered 2 deg, middle and rear at 0, one wheel rate, no
    differential) on soil `hard` barely slips, yet it does not follow the kinematic circle:
    its middle wheels cannot roll without sideslip, and the turn is where the six wheels'
    lateral forces and moments balance — a circle about 3 % wider. The simulated loop runs on
    the circle of the independent steady-cornering computation above."""
    scenario = load_scenario("loop_cloddy", {"soil": "hard", "duration_h": 1.5})
    assert scenario.vehicle_model == "paper" and scenario.steered_axles == "front"
    run = run_drive(scenario, ROVER)
    traj = run.trajectory
    delta = scenario_turn(scenario, ROVER).wheel_angles(ROVER)
    slip, beta, rho = _steady_cornering("hard", delta, scenario.speed.commanded_speed)
    xc, yc, radius = _fit_circle(traj.x, traj.y)
    assert np.max(np.abs(np.hypot(traj.x - xc, traj.y - yc) - radius)) < 1e-3  # a circle
    assert radius == pytest.approx(1.0 / rho, rel=1e-4)
    np.testing.assert_allclose(traj.slip, slip, rtol=1e-3)
    np.testing.assert_allclose(np.arctan2(traj.v, traj.u), beta, rtol=1e-3)
    assert abs(slip) < 2e-3  # hard ground: it hardly slips ...
    kinematic = math.hypot(kinematic_radius(scenario, ROVER), ROVER.axle_x[2])
    assert radius / kinematic - 1.0 > 0.02  # ... and still turns wider than the kinematic circle


def test_open_loop_replay_reproduces_the_pd_run():
    """The replay (recorded Omega per period, open loop) is the same run: the PD fixed point is
    what the loop commanded. This is what the stiff and fine-step references reuse."""
    run = _slope_run(duration_h=0.1)
    replay = replay_quasi_static(run, ROVER, substeps=1)
    # Equal to the solvers' tolerances (their warm starts follow different histories).
    assert np.allclose(replay.x, run.trajectory.x, rtol=0, atol=1e-6)
    assert np.allclose(replay.y, run.trajectory.y, rtol=0, atol=1e-6)
    assert np.allclose(replay.commanded_speed, run.trajectory.commanded_speed, rtol=1e-12, atol=0)


VEHICLES = {"paper": {}, "per_wheel, six-wheel Ackermann": {"vehicle_model": "per_wheel", "steering.steered_axles": "all"}}


@pytest.mark.parametrize("vehicle", VEHICLES.values(), ids=VEHICLES.keys())
@pytest.mark.parametrize(("scenario", "hours"), [("slope_20_drift", 1.0 / 6.0), ("loop_cloddy", 0.5)])
def test_quasi_static_run_agrees_with_the_stiff_dynamics(vehicle, scenario, hours):
    """The quasi-static runner against the full stiff dynamics (Radau, u, v, r as states,
    starting at u0 = v_c) with the same zero-order-hold wheel rates: ten minutes on a 20 deg
    drift slope (PD speed loop) and half an hour of the flat loop (open loop). After the
    millisecond transient they agree to the quasi-static step's error: Heun's rule over 60 s,
    0.13 % of the distance on the slope with the middle wheels unsteered; with 8 substeps the
    gap to the stiff run shrinks to < 0.01 %, so it is the step, not the reduction."""
    run = run_drive(load_scenario(scenario, {"duration_h": hours, **vehicle}), ROVER)
    stiff = replay_stiff(run, ROVER, rtol=1e-7)
    traj = run.trajectory
    error = final_position_difference(traj.x[-1], traj.y[-1], stiff[-1, 0], stiff[-1, 1], traj.distance)
    assert error < 0.2  # % of the distance travelled
    assert stiff[-1, 2] == pytest.approx(traj.psi[-1], abs=1e-3)
    fine = replay_quasi_static(run, ROVER, substeps=8)
    assert final_position_difference(fine.x[-1], fine.y[-1], stiff[-1, 0], stiff[-1, 1], traj.distance) < 0.01
    # The stiff run's velocities end on the quasi-static balance at its own heading.
    s = run.scenario
    model = RoverModel(ROVER, load_soil(s.soil), vehicle_model=s.vehicle_model)
    steer = scenario_turn(s, ROVER)
    balance = QuasiStaticSolver(model).solve(model.rate_ratios(steer) * stiff[-1, 6], steer.wheel_angles(ROVER),
                                             gravity_in_body(s.slope, stiff[-1, 2], ROVER.gravity))
    np.testing.assert_allclose(stiff[-1, 3:6], [balance.u, balance.v, balance.r], rtol=1e-5, atol=1e-12)
