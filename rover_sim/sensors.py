"""Sensor models of METHOD §7: wheel encoders and an IMU sampled every 60 s.

Every random draw comes from one ``numpy.random.Generator`` seeded by the caller; the seed is
recorded with the results. Sample k (at ``t_k``) closes the period ``(t_{k-1}, t_k]``: the
wheel rates and steering held over it, the yaw rate averaged over it (the heading change over
the period divided by its length), the heading and the specific force at ``t_k``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.physics.rover_model import gravity_in_body
from rover_sim.runner import Trajectory

NOMINAL_WHEEL_RATE = 0.0779  # rad/s: the rate at which the rate noise reaches its quoted sigma


@dataclass(frozen=True)
class SensorNoise:
    """Noise levels (METHOD §7); 0 everywhere gives perfect sensors.

    wheel_rim_sigma_mps: sigma of each wheel's rate, as rim speed, at ``NOMINAL_WHEEL_RATE``;
        it grows in proportion to the rate (0.25 cm/s at 0.0779 rad/s).
    yaw_rate_sigma_degps: white noise of the averaged yaw rate.
    heading_sigma_deg: white noise of the heading (our choice: 0.1°, a sun-sensor-class
        heading; METHOD gives no value).
    tilt_drift_deg, tilt_drift_period_h: the accelerometer's slope error drifts as a sinusoid
        of this amplitude and period, with a random phase.
    tilt_noise_deg: white noise on the slope the accelerometer sees.
    """

    wheel_rim_sigma_mps: float = 0.0025
    yaw_rate_sigma_degps: float = 0.013
    heading_sigma_deg: float = 0.1
    tilt_drift_deg: float = 0.1
    tilt_drift_period_h: float = 6.0
    tilt_noise_deg: float = 0.1

    @classmethod
    def perfect(cls) -> SensorNoise:
        return cls(0.0, 0.0, 0.0, 0.0, 6.0, 0.0)


def wheel_rate_sigma(rates: np.ndarray, noise: SensorNoise, wheel_radius: float) -> np.ndarray:
    """Standard deviation [rad/s] of each wheel-rate sample, proportional to the rate."""
    return (noise.wheel_rim_sigma_mps / wheel_radius) * np.abs(rates) / NOMINAL_WHEEL_RATE


def tilt_error(t: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """Slope error seen by the accelerometer [rad]: slow sinusoidal drift plus white noise."""
    phase = rng.uniform(0.0, 2.0 * math.pi)
    drift = math.radians(noise.tilt_drift_deg) * np.sin(2.0 * math.pi * t / (noise.tilt_drift_period_h * 3600.0) + phase)
    return drift + math.radians(noise.tilt_noise_deg) * rng.standard_normal(len(t))


def sample_measurements(trajectory: Trajectory, noise: SensorNoise, seed: int, wheel_radius: float, gravity: float) -> list[Measurement]:
    """Noisy measurements at every control instant of ``trajectory`` (the 60 s cadence)."""
    rng = np.random.default_rng(seed)
    t = trajectory.t
    n = len(t)
    # Rates and steering held over (t_{k-1}, t_k] are the inputs of row k-1; sample 0 gets row 0's.
    held = np.concatenate([[0], np.arange(n - 1)])
    rates = trajectory.wheel_rates[held]
    rates = rates + wheel_rate_sigma(rates, noise, wheel_radius) * rng.standard_normal(rates.shape)
    steer = trajectory.steer[held]
    mean_yaw_rate = np.concatenate([[trajectory.r[0]], np.diff(trajectory.psi) / np.diff(t)])
    yaw_rate = mean_yaw_rate + math.radians(noise.yaw_rate_sigma_degps) * rng.standard_normal(n)
    heading = trajectory.psi + math.radians(noise.heading_sigma_deg) * rng.standard_normal(n)
    tilt = trajectory.slope + tilt_error(t, noise, rng)
    return [
        Measurement(
            stamp=float(t[k]),
            wheel_rates=rates[k],
            steer=steer[k],
            yaw_rate=float(yaw_rate[k]),
            heading=float(heading[k]),
            specific_force=-gravity_in_body(float(tilt[k]), float(trajectory.psi[k]), gravity),
        )
        for k in range(n)
    ]
