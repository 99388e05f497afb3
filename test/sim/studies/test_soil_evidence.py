"""The soil-evidence study's analytic tilt model against the simulator it describes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import _tilt_axes
from rover_slip_loc.physics.config import load_rover
from rover_sim.studies.soil_evidence import slope_error_jacobian, tilt_error_covariance
from rover_sim.world.runner import Trajectory
from rover_sim.world.sensors import SensorNoise, gravity_on_plane, sample_measurements

G = load_rover().gravity


@pytest.mark.parametrize("slope_deg", [0.0, 10.0, 20.0])
@pytest.mark.parametrize("psi", [0.0, 0.7, 2.5, -1.9])
def test_slope_error_jacobian_is_the_derivative_of_the_simulated_gravity(slope_deg, psi):
    """Central differences of ``gravity_on_plane`` in each world component of the slope error."""
    slope, h = math.radians(slope_deg), 1e-6
    numeric = np.empty((3, 2))
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        up = gravity_on_plane(np.array([[0.0, slope]]) + step, np.array([psi]), G)[0]
        down = gravity_on_plane(np.array([[0.0, slope]]) - step, np.array([psi]), G)[0]
        numeric[:, j] = (up - down) / (2.0 * h)
    np.testing.assert_allclose(slope_error_jacobian(slope, psi, G), numeric, rtol=0, atol=1e-8)


def test_tilt_error_covariance_is_the_simulated_accelerometer_s():
    """On a 10 deg plane, straight at one heading: the covariance of each period's mean tilt error
    (body roll, pitch of the two ends' gravity against the truth's), over 400 seeds x 30 periods,
    is the analytic one to 10 % on the diagonal (SE of the drift's share ~7 %) and 0.15 of the
    diagonal off it."""
    slope, psi, n = math.radians(10.0), 0.6, 31
    t = np.arange(n) * 60.0
    z = np.zeros(n)
    tr = Trajectory(t=t, x=0.01 * t, y=z, psi=z + psi, u=z + 0.01, v=z, r=z, commanded_speed=z + 0.01, target_speed=z + 0.01,
                    wheel_rates=np.full((n, 6), 0.04), steer=np.zeros((n, 6)), slip=np.zeros((n, 6)),
                    sideslip=np.zeros((n, 6)), slope=slope)
    rover, sensors = load_rover(), SensorNoise()
    g_true = gravity_on_plane(np.array([[0.0, slope]]), np.array([psi]), rover.gravity)[0]
    axes = _tilt_axes(g_true)
    errors = []
    for seed in range(400):
        ms = sample_measurements(tr, sensors, seed, rover.wheel_radius, rover.gravity)
        force = np.array([m.specific_force for m in ms])
        mean_gravity = -0.5 * (force[1:] + force[:-1])
        errors.append(np.linalg.lstsq(axes, (mean_gravity - g_true).T, rcond=None)[0].T)
    sampled = np.cov(np.concatenate(errors).T)
    analytic = tilt_error_covariance(tr, sensors, rover.gravity)(ms[0], ms[1])
    np.testing.assert_allclose(np.diag(sampled), np.diag(analytic), rtol=0.10)
    assert abs(sampled[0, 1] - analytic[0, 1]) < 0.15 * math.sqrt(analytic[0, 0] * analytic[1, 1])
