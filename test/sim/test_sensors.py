"""Sensor noise sample statistics match their specification (METHOD §7) within 5%."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover
from rover_sim.runner import Trajectory
from rover_sim.sensors import NOMINAL_WHEEL_RATE, SensorNoise, sample_measurements

ROVER = load_rover()
N = 20000


def _straight(rate: float, slope: float = 0.0) -> Trajectory:
    t = np.arange(N) * 60.0
    z = np.zeros(N)
    speed = rate * ROVER.wheel_radius
    return Trajectory(t=t, x=speed * t, y=z, psi=z, u=z + speed, v=z, r=z, commanded_speed=z + speed,
                      target_speed=z + speed, wheel_rates=np.full((N, 6), rate), steer=np.zeros((N, 6)),
                      slip=np.zeros((N, 6)), sideslip=np.zeros((N, 6)), slope=slope)


def _sample(noise: SensorNoise, rate: float = NOMINAL_WHEEL_RATE, slope: float = 0.0, seed: int = 11):
    return sample_measurements(_straight(rate, slope), noise, seed, ROVER.wheel_radius, ROVER.gravity)


@pytest.mark.parametrize("rate", [NOMINAL_WHEEL_RATE, 0.5 * NOMINAL_WHEEL_RATE])
def test_wheel_rate_noise_grows_with_rate(rate):
    ms = _sample(SensorNoise(), rate)
    rim_error = (np.array([m.wheel_rates for m in ms]) - rate) * ROVER.wheel_radius
    expected = 0.0025 * rate / NOMINAL_WHEEL_RATE
    assert np.std(rim_error) == pytest.approx(expected, rel=0.05)
    assert abs(np.mean(rim_error)) < 0.05 * expected


def test_imu_noise():
    noise = SensorNoise()
    ms = _sample(noise)
    yaw = np.array([m.yaw_rate for m in ms])
    heading = np.array([m.heading for m in ms])
    assert np.std(yaw) == pytest.approx(math.radians(0.013), rel=0.05)
    assert np.std(heading) == pytest.approx(math.radians(0.1), rel=0.05)


def _tilt(ms) -> np.ndarray:
    f = np.array([m.specific_force for m in ms])
    return np.arctan2(np.hypot(f[:, 0], f[:, 1]), f[:, 2]) * np.sign(f[:, 1])  # signed along +Y (psi = 0)


def test_slope_white_noise_and_drift():
    white = _tilt(_sample(dataclasses.replace(SensorNoise(), tilt_drift_deg=0.0), slope=math.radians(5)))
    assert np.std(white - math.radians(5)) == pytest.approx(math.radians(0.1), rel=0.05)
    drift = _tilt(_sample(dataclasses.replace(SensorNoise(), tilt_noise_deg=0.0), slope=math.radians(5))) - math.radians(5)
    assert np.max(np.abs(drift)) == pytest.approx(math.radians(0.1), rel=0.05)
    assert np.max(np.abs(np.diff(drift))) < math.radians(0.01)  # slow


def test_seed_reproducible_and_distinct():
    a, b, c = (_sample(SensorNoise(), seed=s)[:50] for s in (1, 1, 2))
    assert all(np.array_equal(x.wheel_rates, y.wheel_rates) for x, y in zip(a, b))
    assert not all(np.array_equal(x.wheel_rates, y.wheel_rates) for x, y in zip(a, c))
    assert np.allclose(np.array([m.specific_force for m in _sample(SensorNoise.perfect())[:3]])[:, 2], ROVER.gravity)
