"""``Trajectory.wheel_torques``: the runner records each wheel's drive torque of the balanced
state at every control instant, and it is the torque the physics asks for."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.rover_model import PAPER, VEHICLE_MODELS, RoverModel, gravity_in_body
from rover_slip_loc.physics.steering import Turn, front_turn
from rover_sim.world.controllers import Command
from rover_sim.world.runner import simulate

ROVER = load_rover()


def _run(model: RoverModel, slope: float, psi0: float, turn: Turn, hours: float = 0.5):
    return simulate(model, slope, (0.0, 0.0, psi0), hours * 3600.0, lambda *_: Command(turn, target_speed=ROVER.v_nominal))


def test_a_straight_climb_needs_the_torque_of_a_wheel_pulling_its_share_of_the_weight():
    """Straight up a 10 deg slope on drift at constant speed (paper model): every wheel carries
    m g cos(i)/6 and pulls m g sin(i)/6. The torque recorded is that of a wheel solved for this
    pull on its own (brentq on the slip of the contact model, no rover dynamics), 6.99 N m."""
    slope = math.radians(10.0)
    model = RoverModel(ROVER, load_soil("drift"))
    trajectory = _run(model, slope, 0.5 * math.pi, Turn(0.0, 0.0))
    n = len(trajectory.t)
    assert trajectory.wheel_torques.shape == (n, 6) and np.all(np.isfinite(trajectory.wheel_torques))
    weight = ROVER.mass * ROVER.gravity
    load, pull = weight * math.cos(slope) / 6.0, weight * math.sin(slope) / 6.0
    contact = model.contact
    slip = brentq(lambda s: contact.solve(load, s, 0.0).fx[0] - pull, 0.0, 0.99, xtol=1e-14)
    expected = contact.solve(load, slip, 0.0).torque[0]
    assert expected == pytest.approx(6.99, abs=0.01)
    np.testing.assert_allclose(trajectory.wheel_torques, expected, rtol=1e-5)


@pytest.mark.parametrize("vehicle_model", VEHICLE_MODELS)
def test_recorded_torques_are_those_of_each_rows_state(vehicle_model):
    """Each row's torques are the contact solution of that row's velocities, wheel rates,
    steering and loads (nothing shifted by a period), in a turn across a slope. In the paper
    model every wheel has the same load and slip, and T does not depend on the sideslip (nor do
    Eqs. 2, 3): one torque for all six. Per wheel, the slips differ and so do the torques."""
    slope = math.radians(8.0)
    model = RoverModel(ROVER, load_soil("cloddy"), vehicle_model=vehicle_model)
    trajectory = _run(model, slope, 0.3, front_turn(ROVER, math.radians(10.0)), hours=0.3)
    torques = trajectory.wheel_torques
    if vehicle_model == PAPER:
        np.testing.assert_array_equal(torques, torques[:, :1] * np.ones(6))
    else:
        assert np.all(np.ptp(torques, axis=1) > 0.05)
    for k in range(len(trajectory.t)):
        gravity = gravity_in_body(slope, trajectory.psi[k], ROVER.gravity)
        wheels = model.wheel_state(trajectory.u[k], trajectory.v[k], trajectory.r[k], trajectory.wheel_rates[k],
                                   trajectory.steer[k], model.wheel_loads(gravity))
        np.testing.assert_allclose(torques[k], wheels.contact.torque, rtol=1e-9, atol=1e-12)
