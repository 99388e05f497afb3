"""Sensor models of METHOD §7: wheel encoders, steering and an IMU sampled every 60 s.

A :class:`SensorNoise` is one *sensor set* (``config/sensor_sets.yaml``, :func:`load_sensor_set`).
The default everywhere is ``paper``: wheel rates, steering angles, the gyro's yaw rate
(0.013°/s) and the accelerometer, and **no heading measurement** — the heading is known at the
start and afterwards only as the integral of yaw rates. Options, off in ``paper``: an absolute
heading (sun sensor / star tracker class: a sigma and one fix every ``heading_period_s``), a
gyro bias (a constant plus a random walk), each drive wheel's torque (motor-current class:
white noise and a per-wheel scale-factor error; on in ``paper_torque``) and the wheel rate the
rover commanded its motors (an input its own locomotion software knows; the paper's estimator
does not use it).

Every random draw comes from one ``numpy.random.Generator`` seeded by the caller; the seed is
recorded with the results. Sample k (at ``t_k``) closes the period ``(t_{k-1}, t_k]``: the
wheel rates and steering held over it, the yaw rate averaged over it (the heading change over
the period divided by its length, plus the gyro's noise and bias), the specific force at
``t_k``, only at a heading fix, the heading at ``t_k`` (else ``None``), only where the set
has one, the commanded mean wheel rate of the period (else ``None``), and, with a torque
sensor, the wheels' drive torques of the balanced state at the period's start under the inputs
held over it (the trajectory row the rates come from; constant over the period on level
uniform ground), times each wheel's scale factor, plus white noise.

The accelerometer sees gravity through a tilt error. On a plane (the reference traverse) it is
one slope error, the drift-plus-noise law of :func:`tilt_error`. On a terrain (a trajectory that
records ``gravity_body``, e.g. a world of :mod:`rover_sim.worlds`) the recorded body-frame
gravity is rotated by a pitch error (about body y: the same draws as the plane's slope error)
and a roll error (about body x: the same law, independent draws from its own stream
``default_rng([seed, ROLL_ERROR_STREAM])``, so that no draw of the main stream moves).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_slip_loc.estimation.estimators import FilterNoise, Measurement
from rover_slip_loc.physics.config import load_yaml, number
from rover_slip_loc.physics.rover_model import gravity_in_body
from rover_slip_loc.resources import config_path
from rover_sim.runner import Trajectory

NOMINAL_WHEEL_RATE = FilterNoise.nominal_wheel_rate  # rad/s: the rate at which the rate noise reaches its quoted sigma
DEFAULT_SENSOR_SET = "paper"
HEADING_FIX_TOLERANCE_S = 1e-6  # a sample is a heading fix when its stamp is a multiple of the period to this
ROLL_ERROR_STREAM = 13  # the accelerometer's roll error on a terrain comes from default_rng([seed, ROLL_ERROR_STREAM])


@dataclass(frozen=True)
class SensorNoise:
    """One sensor set (METHOD §7); 0 everywhere gives perfect sensors.

    wheel_rim_sigma_mps: sigma of each wheel's rate, as rim speed, at ``NOMINAL_WHEEL_RATE``;
        it grows in proportion to the rate (0.25 cm/s at 0.0779 rad/s).
    yaw_rate_sigma_degps: white noise of the averaged yaw rate (the gyro).
    tilt_drift_deg, tilt_drift_period_h: the accelerometer's slope error drifts as a sinusoid
        of this amplitude and period, with a random phase.
    tilt_noise_deg: white noise on the slope the accelerometer sees.
    heading_sigma_deg: absolute heading noise; ``None`` = no heading sensor (``paper``).
    heading_period_s: one heading fix every this many seconds (stamps that are multiples of it).
    gyro_bias_degph: constant gyro bias [deg/h]; 0 = none.
    gyro_bias_walk_degph_rth: random walk of the gyro bias [deg/h per sqrt(h)]; 0 = none.
    wheel_torque_sigma_nm: white noise of each drive wheel's torque sample [N m]; ``None`` = no
        torque sensor (``paper``). Justified in ``config/sensor_sets.yaml`` and docs/localization.md.
    wheel_torque_scale_error: 1-sigma relative scale-factor error of each wheel's torque, one
        constant per wheel drawn per seed (motor torque constant, gear efficiency); 0 = none.
    commanded_rate_sigma_rel: the commanded mean wheel rate is given, and the period's true mean
        rate differs from it by this relative sigma (the motor loop's tracking error); ``None`` =
        no command in the measurements (``paper``).
    name: the set's name in ``config/sensor_sets.yaml``.
    """

    wheel_rim_sigma_mps: float = 0.0025
    yaw_rate_sigma_degps: float = 0.013
    tilt_drift_deg: float = 0.1
    tilt_drift_period_h: float = 6.0
    tilt_noise_deg: float = 0.1
    heading_sigma_deg: float | None = None
    heading_period_s: float = 600.0
    gyro_bias_degph: float = 0.0
    gyro_bias_walk_degph_rth: float = 0.0
    wheel_torque_sigma_nm: float | None = None
    wheel_torque_scale_error: float = 0.0
    commanded_rate_sigma_rel: float | None = None
    name: str = DEFAULT_SENSOR_SET

    @classmethod
    def perfect(cls) -> SensorNoise:
        return cls(0.0, 0.0, 0.0, 6.0, 0.0, name="perfect")

    @property
    def has_wheel_torques(self) -> bool:
        return self.wheel_torque_sigma_nm is not None

    @property
    def has_gyro_bias(self) -> bool:
        return self.gyro_bias_degph != 0.0 or self.gyro_bias_walk_degph_rth != 0.0

    def filter_noise(self) -> FilterNoise:
        """What a filter assumes about these sensors: their specification (the same numbers).

        The tilt drift, a sinusoid of amplitude A and period T with a random phase, becomes a
        Gauss–Markov process of the same variance ``A^2/2`` and correlation time ``T/(2 pi)``.
        The gyro bias state, where the set has a bias, starts with the constant's magnitude as
        its sigma (a datasheet's bias stability) and walks with the set's random walk."""
        deg, degph = math.radians(1.0), math.radians(1.0) / 3600.0
        return FilterNoise(
            wheel_rim_sigma=self.wheel_rim_sigma_mps,
            gyro_sigma=max(self.yaw_rate_sigma_degps * deg, 1e-9),
            tilt_sigma=self.tilt_noise_deg * deg,
            tilt_drift_sigma=max(self.tilt_drift_deg * deg / math.sqrt(2.0), 1e-9),
            tilt_drift_time=self.tilt_drift_period_h * 3600.0 / (2.0 * math.pi),
            heading_sigma=None if self.heading_sigma_deg is None else max(self.heading_sigma_deg * deg, 1e-9),
            gyro_bias_sigma=max(abs(self.gyro_bias_degph), 1e-3) * degph if self.has_gyro_bias else None,
            gyro_bias_walk=self.gyro_bias_walk_degph_rth * degph / math.sqrt(3600.0),
            wheel_torque_sigma=None if self.wheel_torque_sigma_nm is None else max(self.wheel_torque_sigma_nm, 1e-9),
            wheel_torque_scale_sigma=self.wheel_torque_scale_error,
            commanded_rate_sigma=None if self.commanded_rate_sigma_rel is None else max(self.commanded_rate_sigma_rel, 1e-9),
        )


def load_sensor_set(name: str = DEFAULT_SENSOR_SET, path=None) -> SensorNoise:
    """The sensor set ``name`` of ``config/sensor_sets.yaml`` (or ``path``), checked."""
    path = path or config_path("sensor_sets.yaml")
    sets = load_yaml(path)
    if name not in sets:
        raise UnknownNameError(f"sensor set {name!r}: allowed values are {', '.join(sets)}")
    d = sets[name]
    if not isinstance(d, dict):
        raise ConfigError(f"sensor_sets.{name} must be a mapping")
    where = f"sensor_sets.{name}"
    known = {f.name for f in fields(SensorNoise)} - {"name"}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}")
    pos = {"low": 0.0}
    heading = d.get("heading_sigma_deg")
    torque = d.get("wheel_torque_sigma_nm")
    command = d.get("commanded_rate_sigma_rel")
    return SensorNoise(
        wheel_rim_sigma_mps=number(d, "wheel_rim_sigma_mps", where, **pos, high=1.0),
        yaw_rate_sigma_degps=number(d, "yaw_rate_sigma_degps", where, **pos, high=10.0),
        tilt_drift_deg=number(d, "tilt_drift_deg", where, **pos, high=10.0),
        tilt_drift_period_h=number(d, "tilt_drift_period_h", where, low=0.0, low_open=True, high=1e3),
        tilt_noise_deg=number(d, "tilt_noise_deg", where, **pos, high=10.0),
        heading_sigma_deg=None if heading is None else number(d, "heading_sigma_deg", where, low=0.0, low_open=True, high=90.0),
        heading_period_s=number(d, "heading_period_s", where, low=0.0, low_open=True, high=1e6) if "heading_period_s" in d else 600.0,
        gyro_bias_degph=number(d, "gyro_bias_degph", where, low=-1e3, high=1e3) if "gyro_bias_degph" in d else 0.0,
        gyro_bias_walk_degph_rth=number(d, "gyro_bias_walk_degph_rth", where, **pos, high=1e3) if "gyro_bias_walk_degph_rth" in d else 0.0,
        wheel_torque_sigma_nm=None if torque is None else number(d, "wheel_torque_sigma_nm", where, **pos, high=100.0),
        wheel_torque_scale_error=number(d, "wheel_torque_scale_error", where, **pos, high=0.5) if "wheel_torque_scale_error" in d else 0.0,
        commanded_rate_sigma_rel=None if command is None else number(d, "commanded_rate_sigma_rel", where, **pos, high=1.0),
        name=name,
    )


def tilt_error(t: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """Slope error seen by the accelerometer [rad]: slow sinusoidal drift plus white noise."""
    phase = rng.uniform(0.0, 2.0 * math.pi)
    drift = math.radians(noise.tilt_drift_deg) * np.sin(2.0 * math.pi * t / (noise.tilt_drift_period_h * 3600.0) + phase)
    return drift + math.radians(noise.tilt_noise_deg) * rng.standard_normal(len(t))


def gyro_bias(t: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """The gyro bias at each sample [rad/s]: the constant plus a random walk from 0 at t[0]."""
    degph = math.radians(1.0) / 3600.0
    walk = noise.gyro_bias_walk_degph_rth * degph / math.sqrt(3600.0)  # [rad/s / sqrt(s)]
    steps = walk * np.sqrt(np.diff(t, prepend=t[0])) * rng.standard_normal(len(t))
    return noise.gyro_bias_degph * degph + np.cumsum(steps)


def wheel_torques(trajectory: Trajectory, held: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """Measured drive torques [N m], shape (n, 6): the true torques of the rows ``held`` (the
    inputs held over each sample's period), times ``1 + e_i`` with ``e_i`` ~ N(0,
    wheel_torque_scale_error) one constant per wheel, plus white noise of
    ``wheel_torque_sigma_nm``. Draws: the six scale errors, then the noise, row by row."""
    if trajectory.wheel_torques is None:
        raise ValueError("the sensor set has wheel torques but the trajectory has none (Trajectory.wheel_torques is None)")
    scale = 1.0 + noise.wheel_torque_scale_error * rng.standard_normal(6)
    true = trajectory.wheel_torques[held]
    return true * scale + noise.wheel_torque_sigma_nm * rng.standard_normal(true.shape)


def is_heading_fix(t: float, noise: SensorNoise) -> bool:
    """Whether the sample at ``t`` carries an absolute heading."""
    if noise.heading_sigma_deg is None:
        return False
    k = round(t / noise.heading_period_s)
    return abs(t - k * noise.heading_period_s) <= HEADING_FIX_TOLERANCE_S


def tilted(vector: np.ndarray, roll: float, pitch: float) -> np.ndarray:
    """``vector`` (3,) rotated by the small-angle rotation vector (roll, pitch, 0) [rad]
    (Rodrigues): to first order ``v + roll e_x x v + pitch e_y x v``, as the estimator's tilt
    bias states model it; the length is kept."""
    angle = math.hypot(roll, pitch)
    if angle == 0.0:
        return np.array(vector, dtype=float)
    axis = np.array([roll, pitch, 0.0]) / angle
    v = np.asarray(vector, dtype=float)
    return v * math.cos(angle) + np.cross(axis, v) * math.sin(angle) + axis * float(axis @ v) * (1.0 - math.cos(angle))


def sample_measurements(trajectory: Trajectory, noise: SensorNoise, seed: int, wheel_radius: float, gravity: float) -> list[Measurement]:
    """Noisy measurements at every control instant of ``trajectory`` (the 60 s cadence).

    The draws come in a fixed order (wheel rates, yaw rate, tilt, heading, gyro bias, commanded
    rate, then the torque scale factors and noise), so adding a heading, a gyro bias, a command or
    torques leaves the other sensors' noise of a seed unchanged. The simulated motors follow their
    command exactly (the truth's rates are the commanded ones), so the command's tracking error is
    drawn onto the command. On a terrain trajectory the roll error comes from its own stream (see
    the module doc)."""
    rng = np.random.default_rng(seed)
    t = trajectory.t
    n = len(t)
    # Rates and steering held over (t_{k-1}, t_k] are the inputs of row k-1; sample 0 gets row 0's.
    held = np.concatenate([[0], np.arange(n - 1)])
    rates = trajectory.wheel_rates[held]
    commanded = np.mean(rates, axis=1)
    # The wheel-rate noise law of METHOD §7 (sigma proportional to the rate), as the filters assume it.
    rate_sigma = FilterNoise(wheel_rim_sigma=noise.wheel_rim_sigma_mps).wheel_rate_sigma(rates, wheel_radius)
    rates = rates + rate_sigma * rng.standard_normal(rates.shape)
    steer = trajectory.steer[held]
    mean_yaw_rate = np.concatenate([[trajectory.r[0]], np.diff(trajectory.psi) / np.diff(t)])
    yaw_rate = mean_yaw_rate + math.radians(noise.yaw_rate_sigma_degps) * rng.standard_normal(n)
    tilt_err = tilt_error(t, noise, rng)
    tilt = trajectory.slope + tilt_err
    heading_noise = math.radians(noise.heading_sigma_deg or 0.0) * rng.standard_normal(n)
    if noise.has_gyro_bias:
        yaw_rate = yaw_rate + gyro_bias(t, noise, rng)
    if noise.commanded_rate_sigma_rel is not None:
        commanded = commanded * (1.0 + noise.commanded_rate_sigma_rel * rng.standard_normal(n))
    torques = wheel_torques(trajectory, held, noise, rng) if noise.has_wheel_torques else None
    if trajectory.gravity_body is None:
        specific_force = [-gravity_in_body(float(tilt[k]), float(trajectory.psi[k]), gravity) for k in range(n)]
    else:
        roll_err = tilt_error(t, noise, np.random.default_rng([seed, ROLL_ERROR_STREAM]))
        specific_force = [-tilted(trajectory.gravity_body[k], float(roll_err[k]), float(tilt_err[k])) for k in range(n)]
    return [
        Measurement(
            stamp=float(t[k]),
            wheel_rates=rates[k],
            steer=steer[k],
            yaw_rate=float(yaw_rate[k]),
            heading=float(trajectory.psi[k] + heading_noise[k]) if is_heading_fix(float(t[k]), noise) else None,
            specific_force=specific_force[k],
            wheel_torques=None if torques is None else torques[k],
            commanded_wheel_rate=None if noise.commanded_rate_sigma_rel is None else float(commanded[k]),
        )
        for k in range(n)
    ]

