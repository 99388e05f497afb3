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

The accelerometer sees gravity through a tilt error: a slow drift (:func:`tilt_drift`) plus
white noise on each body axis, the pitch error's (about body y) from the main stream and the roll
error's (about body x) from its own stream ``default_rng([seed, ROLL_ERROR_STREAM])``, so that no
draw of the main stream moves. On a plane (the reference traverse, the campaign's routes) the
drift is the slope's: the accelerometer sees the plane's slope vector (the slope rising towards
+Y) plus an error oscillating along a world-fixed direction drawn uniformly from that stream
(:func:`slope_error`; METHOD §7's "slope known only to within a slow drift", which is isotropic
where the ground is level: a route in any direction sees the same law). On a terrain (a
trajectory that records ``gravity_body``, e.g. a world of :mod:`rover_sim.world.worlds`) the
recorded body-frame gravity is rotated by a body-fixed drift on each axis (the pitch's phase
from the main stream, the roll's from the roll stream).

Sensor rate (METHOD §7, last bullet): :func:`sample_sensor_streams` (incrementally
:class:`SensorStreamSampler`) draws the ``joint_states`` and ``imu/data`` streams as a real rover
stack publishes them, each at its own rate with its own stamps, the per-sample noise chosen so
that the 60 s means keep the sigmas above (the derivation is in ``config/sensor_sets.yaml``),
and the truth between the 60 s rows taken from the dynamic model (:func:`model_state_at`,
:func:`wheel_angles_at`). There the tilt's slow drift rotates gravity as above, but its per-sample
white noise (``sigma sqrt(f T)``, 11 deg at 200 Hz) is added to first order in the angle, as an
accelerometer's noise adds, so that a period mean keeps gravity's length. Each period's mean of
the white noises is the draw the 60 s epochs of the same seed carry for it (:func:`epoch_noise`,
:class:`_PinnedWhite`): a seed at sensor rate and at 60 s is a paired comparison. A rate of 0 is
the 60 s contract: :func:`sample_measurements`' epochs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_slip_loc.estimation.estimators import FilterNoise, Measurement
from rover_slip_loc.physics.config import load_yaml, number
from rover_slip_loc.resources import config_path
from rover_sim.world.runner import Trajectory

NOMINAL_WHEEL_RATE = FilterNoise.nominal_wheel_rate  # rad/s: the rate at which the rate noise reaches its quoted sigma
DEFAULT_SENSOR_SET = "paper"
HEADING_FIX_TOLERANCE_S = 1e-6  # a sample is a heading fix when its stamp is a multiple of the period to this
ROLL_ERROR_STREAM = 13  # the accelerometer's roll error (and a plane's drift direction) come from default_rng([seed, ROLL_ERROR_STREAM])


@dataclass(frozen=True)
class SensorNoise:
    """One sensor set (METHOD §7); 0 everywhere gives perfect sensors.

    wheel_rim_sigma_mps: sigma of each wheel's rate, as rim speed, at ``NOMINAL_WHEEL_RATE``;
        it grows in proportion to the rate (0.25 cm/s at 0.0779 rad/s).
    yaw_rate_sigma_degps: white noise of the averaged yaw rate (the gyro).
    tilt_drift_deg, tilt_drift_period_h: the accelerometer's slope error drifts as a sinusoid
        of this amplitude and period, with a random phase (on a plane along a random world-fixed
        direction, on a terrain on each body axis).
    tilt_noise_deg: white noise of the tilt the accelerometer sees, per body axis.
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


def tilt_drift(t: np.ndarray, noise: SensorNoise, phase: float) -> np.ndarray:
    """The accelerometer's slow slope error [rad] at times ``t`` [s]: a sinusoid of
    ``tilt_drift_deg`` and ``tilt_drift_period_h`` with phase ``phase`` [rad]."""
    return math.radians(noise.tilt_drift_deg) * np.sin(2.0 * math.pi * t / (noise.tilt_drift_period_h * 3600.0) + phase)


def slope_error(t: np.ndarray, noise: SensorNoise, phase: float, azimuth: float) -> np.ndarray:
    """A plane's slope error (n, 2) [rad] at times ``t`` [s]: the components rising towards world
    +X and +Y of :func:`tilt_drift` along the world-fixed direction ``azimuth`` [rad, from +X, CCW]."""
    return tilt_drift(t, noise, phase)[:, None] * np.array([math.cos(azimuth), math.sin(azimuth)])


def seen_slope_vector(slope: float, t: np.ndarray, noise: SensorNoise, phase: float, azimuth: float) -> np.ndarray:
    """The slope vector (n, 2) [rad] the accelerometer sees at times ``t`` on a plane of ``slope``
    rising towards +Y: ``(0, slope)`` plus :func:`slope_error` (the input of :func:`gravity_on_plane`)."""
    return np.array([0.0, slope]) + slope_error(t, noise, phase, azimuth)


def gyro_bias(t: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """The gyro bias at each sample [rad/s]: the constant plus a random walk from 0 at t[0]."""
    degph = math.radians(1.0) / 3600.0
    walk = noise.gyro_bias_walk_degph_rth * degph / math.sqrt(3600.0)  # [rad/s / sqrt(s)]
    steps = walk * np.sqrt(np.diff(t, prepend=t[0])) * rng.standard_normal(len(t))
    return noise.gyro_bias_degph * degph + np.cumsum(steps)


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


@dataclass(frozen=True)
class EpochNoise:
    """The noise of :func:`sample_measurements` for one seed and trajectory (n rows): row k is
    the error of the epoch at ``t_k``, i.e. of the period ``(t_{k-1}, t_k]``'s means.

    rate_error: (n, 6) [rad/s] the wheel rates' (METHOD §7: sigma proportional to the rate).
    yaw_error: (n,) [rad/s] the gyro's white noise (the bias apart).
    tilt_phase: [rad] the slope error's drift phase (:func:`tilt_drift`; on a terrain the pitch's);
    tilt_white: (n,) [rad] the white pitch error (about body y).
    heading_error: (n,) [rad] (used at the heading fixes only).
    gyro_bias: (n,) [rad/s], or None without a bias.
    commanded_factor: (n,) ``1 + e`` of the commanded rate, or None without one.
    torque_scale: (6,) ``1 + e_i``, torque_error: (n, 6) [N m]; None without a torque sensor.
    roll_white: (n,) [rad] the white roll error (about body x), from the roll stream.
    roll_phase: [rad] on a terrain the roll drift's phase; drift_azimuth: [rad, from +X, CCW] on a
        plane the world direction towards which the slope error's drift rises (both from the
        roll stream, drawn on either kind of trajectory).
    """

    rate_error: np.ndarray
    yaw_error: np.ndarray
    tilt_phase: float
    tilt_white: np.ndarray
    heading_error: np.ndarray
    gyro_bias: np.ndarray | None
    commanded_factor: np.ndarray | None
    torque_scale: np.ndarray | None
    torque_error: np.ndarray | None
    roll_phase: float
    roll_white: np.ndarray
    drift_azimuth: float


def epoch_noise(trajectory: Trajectory, noise: SensorNoise, seed: int, wheel_radius: float) -> EpochNoise:
    """The draws of :func:`sample_measurements` (its one source of randomness).

    They come in a fixed order from ``default_rng(seed)`` (wheel rates, yaw rate, tilt phase and
    white tilt, heading, gyro bias, commanded rate, the torque scale factors and noise), so adding
    a heading, a gyro bias, a command or torques leaves the other sensors' noise of a seed
    unchanged; the roll error and a plane's drift direction draw from
    ``default_rng([seed, ROLL_ERROR_STREAM])``."""
    rng = np.random.default_rng(seed)
    t = trajectory.t
    n = len(t)
    held = _held_rows(n)
    rates = trajectory.wheel_rates[held]
    # The wheel-rate noise law of METHOD §7 (sigma proportional to the rate), as the filters assume it.
    rate_sigma = FilterNoise(wheel_rim_sigma=noise.wheel_rim_sigma_mps).wheel_rate_sigma(rates, wheel_radius)
    rate_error = rate_sigma * rng.standard_normal(rates.shape)
    yaw_error = math.radians(noise.yaw_rate_sigma_degps) * rng.standard_normal(n)
    tilt_phase = float(rng.uniform(0.0, 2.0 * math.pi))
    tilt_white = math.radians(noise.tilt_noise_deg) * rng.standard_normal(n)
    heading_error = math.radians(noise.heading_sigma_deg or 0.0) * rng.standard_normal(n)
    bias = gyro_bias(t, noise, rng) if noise.has_gyro_bias else None
    commanded = 1.0 + noise.commanded_rate_sigma_rel * rng.standard_normal(n) if noise.commanded_rate_sigma_rel is not None else None
    torque_scale = torque_error = None
    if noise.has_wheel_torques:
        if trajectory.wheel_torques is None:
            raise ValueError("the sensor set has wheel torques but the trajectory has none (Trajectory.wheel_torques is None)")
        torque_scale = 1.0 + noise.wheel_torque_scale_error * rng.standard_normal(6)
        torque_error = noise.wheel_torque_sigma_nm * rng.standard_normal((n, 6))
    roll_rng = np.random.default_rng([seed, ROLL_ERROR_STREAM])
    roll_phase = float(roll_rng.uniform(0.0, 2.0 * math.pi))
    roll_white = math.radians(noise.tilt_noise_deg) * roll_rng.standard_normal(n)
    drift_azimuth = float(roll_rng.uniform(0.0, 2.0 * math.pi))  # after the roll's draws: a terrain's stay as they were
    return EpochNoise(rate_error, yaw_error, tilt_phase, tilt_white, heading_error, bias, commanded, torque_scale, torque_error,
                      roll_phase, roll_white, drift_azimuth)


def _held_rows(n: int) -> np.ndarray:
    """The trajectory row whose inputs are held over each epoch's period: the rates and steering
    held over ``(t_{k-1}, t_k]`` are row k-1's; epoch 0 gets row 0's."""
    return np.concatenate([[0], np.arange(n - 1)])


def sample_measurements(trajectory: Trajectory, noise: SensorNoise, seed: int, wheel_radius: float, gravity: float) -> list[Measurement]:
    """Noisy measurements at every control instant of ``trajectory`` (the 60 s cadence), the
    noise :func:`epoch_noise`'s. The simulated motors follow their command exactly (the truth's
    rates are the commanded ones), so the command's tracking error is drawn onto the command. The
    tilt error's law is the module doc's."""
    t = trajectory.t
    n = len(t)
    e = epoch_noise(trajectory, noise, seed, wheel_radius)
    held = _held_rows(n)
    rates = trajectory.wheel_rates[held] + e.rate_error
    commanded = np.mean(trajectory.wheel_rates[held], axis=1)
    steer = trajectory.steer[held]
    mean_yaw_rate = np.concatenate([[trajectory.r[0]], np.diff(trajectory.psi) / np.diff(t)])
    yaw_rate = mean_yaw_rate + e.yaw_error
    if e.gyro_bias is not None:
        yaw_rate = yaw_rate + e.gyro_bias
    if e.commanded_factor is not None:
        commanded = commanded * e.commanded_factor
    torques = None if e.torque_error is None else trajectory.wheel_torques[held] * e.torque_scale + e.torque_error
    roll_err, pitch_err = e.roll_white, e.tilt_white
    if trajectory.gravity_body is None:  # the drift tilts the plane (world-fixed), the white noise the body
        slope_vector = seen_slope_vector(trajectory.slope, t, noise, e.tilt_phase, e.drift_azimuth)
        g = gravity_on_plane(slope_vector, trajectory.psi, gravity)
    else:  # the drift and the white noise both tilt the body
        g = trajectory.gravity_body
        roll_err, pitch_err = roll_err + tilt_drift(t, noise, e.roll_phase), pitch_err + tilt_drift(t, noise, e.tilt_phase)
    specific_force = [-tilted(g[k], float(roll_err[k]), float(pitch_err[k])) for k in range(n)]
    return [
        Measurement(
            stamp=float(t[k]),
            wheel_rates=rates[k],
            steer=steer[k],
            yaw_rate=float(yaw_rate[k]),
            heading=float(trajectory.psi[k] + e.heading_error[k]) if is_heading_fix(float(t[k]), noise) else None,
            specific_force=specific_force[k],
            wheel_torques=None if torques is None else torques[k],
            commanded_wheel_rate=None if noise.commanded_rate_sigma_rel is None else float(commanded[k]),
        )
        for k in range(n)
    ]


# -- sensor-rate streams (METHOD §7, last bullet; issue 19) ------------------------------------------

MAX_RATE_HZ = 1000.0  # highest sensor rate [Hz] of the sensor-rate streams
JITTER_CLIP = 0.45  # a stamp's jitter is clipped to +-JITTER_CLIP / f: the stamps of a stream stay strictly increasing
STREAM_IDS = {  # each random quantity of the sensor-rate streams draws from default_rng([seed, id]) (recorded in meta)
    "joint_states_stamps": 101, "imu_stamps": 102, "wheel_velocity": 104, "wheel_torque": 105,
    "gyro": 106, "tilt": 107, "roll": 108, "heading": 109, "gyro_bias": 110, "joint_states_loss": 111, "imu_loss": 112,
}


class WheelSample(NamedTuple):
    """One ``joint_states`` sample: ``stamp`` [s]; drive wheel ``angles`` (6,) [rad], cumulative
    (unwrapped); drive ``velocities`` (6,) [rad/s], the instantaneous rate; ``steer`` (6,) [rad];
    ``torques`` (6,) [N m] or None. Wheels 1L, 1R, 2L, 2R, 3L, 3R."""

    stamp: float
    angles: np.ndarray
    velocities: np.ndarray
    steer: np.ndarray
    torques: np.ndarray | None


class ImuSample(NamedTuple):
    """One ``imu/data`` sample: ``stamp`` [s], ``yaw_rate`` [rad/s], ``specific_force`` (3,)
    [m/s^2] in the body frame, ``heading`` [rad] at a fix, else None."""

    stamp: float
    yaw_rate: float
    specific_force: np.ndarray
    heading: float | None


@dataclass(frozen=True)
class WheelSamples:
    """A time-ordered ``joint_states`` stream as arrays (n samples); iterate for :class:`WheelSample` s."""

    stamp: np.ndarray  # (n,) [s], strictly increasing
    angle: np.ndarray  # (n, 6) [rad]
    velocity: np.ndarray  # (n, 6) [rad/s]
    steer: np.ndarray  # (n, 6) [rad]
    torque: np.ndarray | None  # (n, 6) [N m], or None without a torque sensor

    def __len__(self) -> int:
        return len(self.stamp)

    def __iter__(self):
        for i in range(len(self.stamp)):
            yield self[i]

    def __getitem__(self, i: int) -> WheelSample:
        return WheelSample(float(self.stamp[i]), self.angle[i], self.velocity[i], self.steer[i],
                           None if self.torque is None else self.torque[i])

    @classmethod
    def concatenate(cls, parts: list[WheelSamples]) -> WheelSamples:
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        return cls(cat("stamp"), cat("angle"), cat("velocity"), cat("steer"), None if parts[0].torque is None else cat("torque"))


@dataclass(frozen=True)
class ImuSamples:
    """A time-ordered ``imu/data`` stream as arrays (n samples); iterate for :class:`ImuSample` s."""

    stamp: np.ndarray  # (n,) [s], strictly increasing
    yaw_rate: np.ndarray  # (n,) [rad/s]
    specific_force: np.ndarray  # (n, 3) [m/s^2]
    heading: np.ndarray  # (n,) [rad], NaN where the sample carries no heading

    def __len__(self) -> int:
        return len(self.stamp)

    def __iter__(self):
        for i in range(len(self.stamp)):
            yield self[i]

    def __getitem__(self, i: int) -> ImuSample:
        h = float(self.heading[i])
        return ImuSample(float(self.stamp[i]), float(self.yaw_rate[i]), self.specific_force[i], None if math.isnan(h) else h)

    @classmethod
    def concatenate(cls, parts: list[ImuSamples]) -> ImuSamples:
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        return cls(cat("stamp"), cat("yaw_rate"), cat("specific_force"), cat("heading"))


@dataclass(frozen=True)
class SensorStreams:
    """The two streams of :func:`sample_sensor_streams` and what made them (``meta``: the seed and
    each quantity's stream seed, rates, phases, per-sample sigmas, samples dropped)."""

    wheels: WheelSamples
    imu: ImuSamples
    meta: dict


@dataclass(frozen=True)
class ModelState:
    """The simulated world's state at given times (arrays of one shape): pose and body velocities."""

    x: np.ndarray  # [m] east
    y: np.ndarray  # [m] north
    psi: np.ndarray  # [rad] heading, unwrapped
    u: np.ndarray  # [m/s] forward
    v: np.ndarray  # [m/s] left
    r: np.ndarray  # [rad/s] yaw rate


def heun_stages(trajectory: Trajectory) -> dict[str, np.ndarray]:
    """The two stages of each period's Heun step of :func:`rover_sim.world.runner.simulate` (one step per
    period, ``substeps=1``, the runner's default), recovered exactly from the rows: period ``k``
    (rows k, k+1) starts on the balance of row k, ``(u0, v0, r0)`` at ``psi_k``, and its end stage is
    the balance at the Euler-predicted pose (heading ``psi_k + h r0``), ``(u1, v1, r1)``, with
    ``psi_{k+1} = psi_k + h (r0 + r1) / 2`` and ``X_{k+1} = X_k + h (w0 + w1) / 2`` (``w`` the world
    velocity of a stage): so ``r1 = 2 (psi_{k+1} - psi_k) / h - r0`` and ``w1 = 2 (X_{k+1} - X_k) /
    h - w0``, rotated back by the predicted heading. Arrays of n - 1 periods."""
    tr = trajectory
    h = np.diff(tr.t)
    psi0, u0, v0, r0 = tr.psi[:-1], tr.u[:-1], tr.v[:-1], tr.r[:-1]
    c0, s0 = np.cos(psi0), np.sin(psi0)
    w0x, w0y = u0 * c0 - v0 * s0, u0 * s0 + v0 * c0
    r1 = 2.0 * np.diff(tr.psi) / h - r0
    w1x, w1y = 2.0 * np.diff(tr.x) / h - w0x, 2.0 * np.diff(tr.y) / h - w0y
    pe = psi0 + h * r0
    ce, se = np.cos(pe), np.sin(pe)
    return {"h": h, "r0": r0, "r1": r1, "u0": u0, "v0": v0, "u1": w1x * ce + w1y * se, "v1": -w1x * se + w1y * ce,
            "w0x": w0x, "w0y": w0y}


def _period_index(t_nodes: np.ndarray, t: np.ndarray, side: str) -> np.ndarray:
    """Index k of the period holding each ``t``: ``[t_k, t_{k+1})`` (``side="right"``) or
    ``(t_k, t_{k+1}]`` (``"left"``), clipped to the trajectory's periods."""
    return np.clip(np.searchsorted(t_nodes, t, side=side) - 1, 0, len(t_nodes) - 2)


def model_state_at(trajectory: Trajectory, t, *, side: str = "right", stages: dict | None = None) -> ModelState:
    """The state of the simulated world at times ``t`` [s] (in ``[t_0, t_end]``), from the dynamic
    model itself: each period's propagation (:func:`~rover_slip_loc.physics.dynamics.propagate_quasi_static`,
    one Heun step of the held inputs) re-run from the period's start up to ``t``, i.e. with step
    ``tau = t - t_k``: ``psi(tau) = psi_k + tau (r0 + r_e(tau)) / 2``, ``X(tau) = X_k + tau (w0 +
    w_e(tau)) / 2``, where ``(u_e, v_e, r_e)(tau)`` is the balance at the Euler-predicted pose at
    ``tau`` (world velocity ``w_e`` at heading ``psi_k + tau r0``) and the state's velocities.

    The approximation: that balance is taken linear in ``tau`` between the step's own two stages
    (:func:`heun_stages`) instead of being re-solved per sample. Within a period the wheel rates
    and steering are held, so only the gravity in the body frame (the heading, and on a terrain
    the position) moves the balance, and the error is the balance's curvature along the step,
    about ``h^2 / 8`` times its second derivative. Measured against the re-run
    (``propagate_quasi_static`` to ``tau``, the balance re-solved; test/sim/world/test_sensor_rate.py):
    on level uniform ground (the reference traverse) the balance does not move and the two agree
    to the balance solver's tolerance (6e-10 m, 3e-9 rad, 5e-11 rad/s); on a 10 deg slope
    turning at 9.65 m radius (slope_10_drift, up to 0.095 rad of heading per period) to 3e-5 m,
    2e-5 rad and 1.2e-6 rad/s (0.1 % of the yaw rate); on 20 deg of drift soil at high slip
    (slope_20_drift) to 7e-4 m, 6e-4 rad and 4e-5 rad/s; linear interpolation of the rows is
    off by 1e-2 m. The period's mean yaw rate is exact: ``(r0 + r1) / 2 = (psi_{k+1} - psi_k) /
    h``. At ``tau = 0`` it is row k exactly, at ``tau = h`` row k+1 to rounding (continuity).

    ``side``: which period a time on a node belongs to: ``"right"`` (default) its row's (the
    velocities of row k at ``t_k``, as the 60 s ground truth), ``"left"`` the period it closes
    (the end-stage velocities; what a sample describing ``(t_prev, t]`` sees). ``t_end`` is the
    last row exactly."""
    tr = trajectory
    st = stages or heun_stages(tr)
    t = np.asarray(t, dtype=float)
    k = _period_index(tr.t, t, side)
    h = st["h"][k]
    tau = t - tr.t[k]
    a = tau / h
    r0, r1 = st["r0"][k], st["r1"][k]
    ue = st["u0"][k] + a * (st["u1"][k] - st["u0"][k])
    ve = st["v0"][k] + a * (st["v1"][k] - st["v0"][k])
    re = r0 + a * (r1 - r0)
    pe = tr.psi[k] + tau * r0
    ce, se = np.cos(pe), np.sin(pe)
    x = tr.x[k] + 0.5 * tau * (st["w0x"][k] + ue * ce - ve * se)
    y = tr.y[k] + 0.5 * tau * (st["w0y"][k] + ue * se + ve * ce)
    psi = tr.psi[k] + 0.5 * tau * (r0 + re)
    end = t == tr.t[-1]
    if np.any(end):
        last = len(tr.t) - 1
        x, y, psi, ue, ve, re = (np.where(end, getattr(tr, f)[last], val) for f, val in
                                 (("x", x), ("y", y), ("psi", psi), ("u", ue), ("v", ve), ("r", re)))
    return ModelState(x, y, psi, ue, ve, re)


def wheel_angles_at(trajectory: Trajectory, t) -> np.ndarray:
    """The true drive wheel angles (n, 6) [rad] at times ``t``: exactly the integral of the held
    wheel rates from 0 at ``t_0`` (period k's rates, row k, over ``(t_k, t_{k+1}]``)."""
    tr = trajectory
    t = np.asarray(t, dtype=float)
    theta = np.concatenate([np.zeros((1, 6)), np.cumsum(tr.wheel_rates[:-1] * np.diff(tr.t)[:, None], axis=0)])
    k = _period_index(tr.t, t, "left")
    return theta[k] + tr.wheel_rates[k] * (t - tr.t[k])[:, None]


def gravity_on_plane(slope_vector: np.ndarray, psi: np.ndarray, gravity: float) -> np.ndarray:
    """Body-frame gravity (n, 3) [m/s^2] on planes of slope vectors ``slope_vector`` (n, 2) [rad]
    (the slope's components rising towards world +X and +Y: the slope ``|p|`` rising towards the
    azimuth of ``p``) at headings ``psi`` (n,): ``rover_model.gravity_in_body`` with ``uphill_azimuth``,
    ``-g (sin i cos(a - psi), sin i sin(a - psi), cos i)``, for arrays."""
    p = np.asarray(slope_vector, dtype=float)
    slope, azimuth = np.hypot(p[:, 0], p[:, 1]), np.arctan2(p[:, 1], p[:, 0])
    si, off = np.sin(slope), azimuth - psi
    return -gravity * np.stack([si * np.cos(off), si * np.sin(off), np.cos(slope)], axis=-1)


def tilted_many(vectors: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """:func:`tilted` for arrays: ``vectors`` (n, 3), ``roll``, ``pitch`` (n,) [rad]."""
    v = np.asarray(vectors, dtype=float)
    angle = np.hypot(roll, pitch)
    safe = np.where(angle == 0.0, 1.0, angle)
    axis = np.stack([roll / safe, pitch / safe, np.zeros_like(safe)], axis=-1)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    out = v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=1, keepdims=True) * (1.0 - c)
    return np.where((angle == 0.0)[:, None], v, out)


class _Stamps:
    """The stamps of one stream: ``start + i / f + phase + jitter_i`` (i = 0, 1, ...), the phase
    uniform in ``[0, 1/f)`` (or 0), the jitter Gaussian of sigma ``jitter`` clipped to
    ``+-JITTER_CLIP / f``, rounded to the nanosecond, kept within ``[start, end]``; drawn in index
    order, block by block. ``start`` [s]: the trajectory's first row (0 for the simulator's)."""

    def __init__(self, rate: float, jitter: float, rng: np.random.Generator, random_phase: bool, end: float, start: float = 0.0) -> None:
        self.f, self.jitter, self.rng, self.end, self.start = rate, jitter, rng, end, start
        self.phase = float(rng.uniform(0.0, 1.0 / rate)) if random_phase else 0.0
        self.i = 0
        self.buffer = np.empty(0)
        self.done = False

    def _extend(self, until: float) -> None:
        """Draw stamps until the buffer holds one beyond ``until`` (or the stream's end)."""
        while not self.done and (len(self.buffer) == 0 or self.buffer[-1] <= until):
            ahead = (until - self.start - self.i / self.f - self.phase) * self.f
            n = max(64, int(math.ceil(ahead)) + 2) if math.isfinite(ahead) else 64
            idx = np.arange(self.i, self.i + n)
            self.i += n
            bound = JITTER_CLIP / self.f
            jitter = np.clip(self.jitter * self.rng.standard_normal(n), -bound, bound) if self.jitter > 0.0 else 0.0
            s = np.round((self.start + idx / self.f + self.phase + jitter) * 1e9) / 1e9
            if s[-1] > self.end:
                self.done = True
            self.buffer = np.concatenate([self.buffer, s[(s >= self.start) & (s <= self.end)]])

    def take(self, until: float) -> np.ndarray:
        """The stamps up to ``until`` not taken before."""
        until = min(until, self.end)
        self._extend(until)
        m = int(np.searchsorted(self.buffer, until, side="right"))
        out, self.buffer = self.buffer[:m], self.buffer[m:]
        return out

    def peek(self) -> float | None:
        """The next stamp, not taken; None past the stream's end."""
        self._extend(-math.inf)
        return float(self.buffer[0]) if len(self.buffer) else None


class _PinnedWhite:
    """One sensor-rate stream's stamps and white noises, generated one trajectory period
    ``(t_k, t_{k+1}]`` at a time and handed out in stamp order (:meth:`take`).

    Each noise ``name`` of width ``w`` is ``sigma[k] z_i`` per sample (``z`` from its own
    generator, in sample order; ``sigma`` (periods, w) the per-sample sigma of the period the
    sample lies in). Where ``pinned[k]`` (periods, w) is finite, the samples of the period are then
    moved along their weights so that the period's backward zero-order-hold mean (PeriodIntegrator
    R2: sample i weighs ``|(s_{i-1}, s_i] ∩ period| / T``; the stream's first sample is held back to
    its period's start, R10) is ``pinned[k]`` exactly: ``e = w + a (m - F - a·w) / (a·a)`` over the
    period's samples after its first, ``F`` the weighted draws of the two samples whose intervals
    straddle its ends (its first and the next period's first keep their free draws, so each period
    is pinned on its own). That is the law of white samples given their period mean, the mean
    drawn from its own law (the 60 s epoch's draw), to O(1/n) per sample for n samples a period.
    A period with fewer than two samples, or the stream's last (no sample after it), stays free.
    """

    def __init__(self, stamps: _Stamps, nodes: np.ndarray, noises: dict[str, tuple[np.random.Generator, np.ndarray, np.ndarray]]) -> None:
        self.stamps, self.nodes, self.noises = stamps, nodes, noises
        self.k = 0  # the next period to generate
        self.prev = math.nan  # the last generated sample's stamp
        self.carry = {name: None for name in noises}  # the z drawn ahead for the next period's first sample
        self.buffer_s = np.empty(0)
        self.buffer = {name: np.empty((0, sigma.shape[1])) for name, (_, sigma, _) in noises.items()}

    def _period(self, k: int) -> None:
        t0, t1 = float(self.nodes[k]), float(self.nodes[k + 1])
        s = self.stamps.take(t1)
        nxt = self.stamps.peek()
        n = len(s)
        if n == 0:
            return
        T = t1 - t0
        start = t0 if math.isnan(self.prev) else max(self.prev, t0)
        weights = np.diff(s, prepend=start) / T
        tail = 0.0 if nxt is None else (t1 - s[-1]) / T  # the next sample's share of this period
        k_next = None if nxt is None else int(_period_index(self.nodes, np.array([nxt]), "left")[0])
        for name, (rng, sigma, pinned) in self.noises.items():
            w = sigma.shape[1]
            first = self.carry[name]
            z = rng.standard_normal((n, w)) if first is None else np.vstack([first[None, :], rng.standard_normal((n - 1, w))])
            self.carry[name] = None if nxt is None else rng.standard_normal(w)
            values = sigma[k] * z
            target = pinned[k]
            if nxt is not None and n >= 2 and np.all(np.isfinite(target)):
                a = weights[1:]
                free = weights[0] * values[0] + tail * sigma[k_next] * self.carry[name]
                values[1:] += a[:, None] * ((target - free - a @ values[1:]) / (a @ a))
            self.buffer[name] = np.concatenate([self.buffer[name], values])
        self.buffer_s = np.concatenate([self.buffer_s, s])
        self.prev = float(s[-1])

    def take(self, until: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The samples stamped up to ``until`` not taken before: stamps (n,) and each noise (n, w)."""
        periods = len(self.nodes) - 1
        while self.k < periods and self.nodes[self.k] < until and self.stamps.peek() is not None:
            self._period(self.k)
            self.k += 1
        m = int(np.searchsorted(self.buffer_s, until, side="right"))
        s, self.buffer_s = self.buffer_s[:m], self.buffer_s[m:]
        out = {}
        for name in self.buffer:
            out[name], self.buffer[name] = self.buffer[name][:m], self.buffer[name][m:]
        return s, out


class SensorStreamSampler:
    """The sensor-rate streams of :func:`sample_sensor_streams`, drawn incrementally: each
    :meth:`take` returns the samples stamped after the previous call's ``until`` and up to its
    own (the same samples, bit for bit, however the time is cut: every quantity draws from its own
    generator in sample order)."""

    def __init__(self, trajectory: Trajectory, noise: SensorNoise, seed: int, wheel_radius: float, gravity: float, *,
                 joint_rate_hz: float, imu_rate_hz: float, stamp_jitter_s: float = 0.0, encoder_ticks_per_rev: int = 0,
                 loss_probability: float = 0.0, random_phase: bool = True, end: float | None = None,
                 gravity_at=None, epochs: Trajectory | None = None) -> None:
        tr = trajectory
        if len(tr.t) < 2:
            raise ConfigError("sensor-rate streams need a trajectory of at least two rows")
        for name, rate in (("joint_rate_hz", joint_rate_hz), ("imu_rate_hz", imu_rate_hz)):
            if not (math.isfinite(rate) and 0.0 <= rate <= MAX_RATE_HZ):
                raise ConfigError(f"{name} = {rate!r}: allowed is 0 (the 60 s contract) or a rate in (0, {MAX_RATE_HZ:g}] Hz")
        if not (math.isfinite(stamp_jitter_s) and stamp_jitter_s >= 0.0):
            raise ConfigError(f"stamp_jitter_s = {stamp_jitter_s!r}: allowed is a finite value >= 0 [s]")
        if int(encoder_ticks_per_rev) != encoder_ticks_per_rev or encoder_ticks_per_rev < 0:
            raise ConfigError(f"encoder_ticks_per_rev = {encoder_ticks_per_rev!r}: allowed is an integer >= 0 (0 = no quantisation)")
        if not (0.0 <= loss_probability < 1.0):
            raise ConfigError(f"loss_probability = {loss_probability!r}: allowed is [0, 1)")
        self.trajectory, self.noise, self.seed = tr, noise, int(seed)
        self.wheel_radius, self.gravity = float(wheel_radius), float(gravity)
        self.joint_rate, self.imu_rate = float(joint_rate_hz), float(imu_rate_hz)
        self.ticks, self.loss = int(encoder_ticks_per_rev), float(loss_probability)
        self.gravity_at = gravity_at
        self.end = float(tr.t[-1] if end is None else min(end, tr.t[-1]))
        self.period = float(tr.t[1] - tr.t[0])  # T: the estimator's period, the trajectory's control period
        self.stages = heun_stages(tr)
        rng = lambda name: np.random.default_rng([self.seed, STREAM_IDS[name]])  # noqa: E731
        self.rngs = {name: rng(name) for name in STREAM_IDS}
        self.last = -math.inf
        self._wheel_walk: tuple[float, np.ndarray] = (-math.inf, np.zeros(6))  # (stamp, angle error) of the last wheel sample
        self.dropped = {"joint_states": 0, "imu/data": 0}
        deg = math.radians(1.0)
        T = self.period
        self.sigma = {  # per-sample sigmas of the white noises, METHOD §7: sigma sqrt(f T) (config/sensor_sets.yaml)
            "wheel_rate_scale": math.sqrt(self.joint_rate * T),  # x the 60 s rate sigma (proportional to the rate)
            "gyro_radps": noise.yaw_rate_sigma_degps * deg * math.sqrt(self.imu_rate * T),
            "tilt_white_rad": noise.tilt_noise_deg * deg * math.sqrt(self.imu_rate * T),
            "heading_rad": (noise.heading_sigma_deg or 0.0) * deg,
            "wheel_torque_nm": noise.wheel_torque_sigma_nm,  # held over each period (see the yaml)
        }
        contract = (self.joint_rate == 0.0 or self.imu_rate == 0.0)
        self._contract = sample_measurements(tr, noise, seed, wheel_radius, gravity) if contract else None
        if self._contract is not None:
            rates = np.array([m.wheel_rates for m in self._contract])
            self._contract_angles = np.cumsum(rates * np.concatenate([[0.0], np.diff(tr.t)])[:, None], axis=0)
        jitter = float(stamp_jitter_s)
        start = float(tr.t[0])
        stamps = lambda rate, name: _Stamps(rate, jitter, self.rngs[name], random_phase, self.end, start) if rate else None  # noqa: E731
        self._wheel_stamps = stamps(self.joint_rate, "joint_states_stamps")
        self._imu_stamps = stamps(self.imu_rate, "imu_stamps")
        # The period means are pinned to the 60 s epochs' noise of the same seed (sample_measurements
        # of ``epochs``, default this trajectory), period (t_k, t_{k+1}] to the epoch stamped t_{k+1}:
        # the same seed gives the same period-mean noise at any rate (a paired comparison).
        ep_tr = tr if epochs is None else epochs
        ep = epoch_noise(ep_tr, noise, seed, wheel_radius)
        row = {float(t): i for i, t in enumerate(ep_tr.t)}
        pinned_rows = np.array([row.get(float(t), -1) for t in tr.t[1:]])
        paired = pinned_rows >= 0

        def pinned(values: np.ndarray | None) -> np.ndarray:
            out = np.full((len(paired), 1 if values is None or values.ndim == 1 else values.shape[1]), math.nan)
            if values is not None:
                out[paired] = values[pinned_rows[paired]].reshape(int(paired.sum()), -1)
            return out

        periods = len(tr.t) - 1
        rate_sigma = FilterNoise(wheel_rim_sigma=noise.wheel_rim_sigma_mps).wheel_rate_sigma(tr.wheel_rates[:-1], self.wheel_radius)
        constant = lambda sigma: np.full((periods, 1), sigma)  # noqa: E731
        r = self.rngs
        self._wheel_noise = _PinnedWhite(self._wheel_stamps, tr.t, {
            "rate": (r["wheel_velocity"], rate_sigma * self.sigma["wheel_rate_scale"], pinned(ep.rate_error))}) if self._wheel_stamps else None
        imu_noises = {"gyro": (r["gyro"], constant(self.sigma["gyro_radps"]), pinned(ep.yaw_error)),
                      "tilt": (r["tilt"], constant(self.sigma["tilt_white_rad"]), pinned(ep.tilt_white)),
                      "roll": (r["roll"], constant(self.sigma["tilt_white_rad"]), pinned(ep.roll_white))}
        self._imu_noise = _PinnedWhite(self._imu_stamps, tr.t, imu_noises) if self._imu_stamps else None
        self._tilt_phase, self._roll_phase, self._drift_azimuth = ep.tilt_phase, ep.roll_phase, ep.drift_azimuth
        self._torque_scale = ep.torque_scale
        self._torque_pinned = pinned(ep.torque_error) if ep.torque_error is not None else None
        self._torque_error = np.empty((0, 6))  # one per period, drawn as the periods come (where not pinned)
        self._bias = 0.0
        self._bias_t = math.nan
        self._heading_slot = math.floor(start / noise.heading_period_s) - 1  # the first sample is a fix
        self.meta = {
            "seed": self.seed,
            "stream_seeds": {name: [self.seed, i] for name, i in STREAM_IDS.items()},
            "contract_seed": self.seed if contract else None,  # a 60 s stream is sample_measurements(seed)
            "period_means_pinned": int(paired.sum()),  # periods whose means carry the 60 s epochs' noise of the seed
            "joint_rate_hz": self.joint_rate, "imu_rate_hz": self.imu_rate, "period_s": T,
            "phase_s": {"joint_states": self._wheel_stamps.phase if self._wheel_stamps else 0.0,
                        "imu/data": self._imu_stamps.phase if self._imu_stamps else 0.0},
            "stamp_jitter_s": jitter, "encoder_ticks_per_rev": self.ticks, "loss_probability": self.loss,
            "per_sample_sigma": self.sigma, "dropped": self.dropped,
        }

    # -- one stream at a time -----------------------------------------------------------------

    def _keep(self, stream: str, n: int) -> np.ndarray:
        if self.loss == 0.0 or n == 0:
            return np.ones(n, dtype=bool)
        keep = self.rngs["joint_states_loss" if stream == "joint_states" else "imu_loss"].random(n) >= self.loss
        self.dropped[stream] += int(n - keep.sum())
        return keep

    def _contract_rows(self, until: float) -> np.ndarray:
        t = self.trajectory.t
        return np.nonzero((t > self.last) & (t <= min(until, self.end)))[0]

    def _wheels(self, until: float) -> WheelSamples:
        tr, noise = self.trajectory, self.noise
        torque_on = noise.has_wheel_torques
        if self._wheel_stamps is None:  # the 60 s contract: sample_measurements' epochs, the node's angles
            rows = self._contract_rows(until)
            ms = [self._contract[k] for k in rows]
            return WheelSamples(tr.t[rows].astype(float), self._contract_angles[rows].reshape(-1, 6),
                                np.array([m.wheel_rates for m in ms]).reshape(-1, 6), np.array([m.steer for m in ms]).reshape(-1, 6),
                                np.array([m.wheel_torques for m in ms]).reshape(-1, 6) if torque_on else None)
        s, drawn = self._wheel_noise.take(until)
        n = len(s)
        k = _period_index(tr.t, s, "left")
        omega = tr.wheel_rates[k]
        # The encoders read the integral of the noisy rate (each sample's rate held over the interval
        # since the previous one): the angle error is a random walk, so the increments of
        # consecutive periods are independent, as METHOD's white noise of the period means is.
        rate_error = drawn["rate"]
        dt = np.diff(s, prepend=self._wheel_walk[0] if math.isfinite(self._wheel_walk[0]) else (s[0] if n else 0.0))
        walk = self._wheel_walk[1] + np.cumsum(rate_error * dt[:, None], axis=0)
        if n:
            self._wheel_walk = (float(s[-1]), walk[-1])
        angle = wheel_angles_at(tr, s) + walk
        if self.ticks:
            q = 2.0 * math.pi / self.ticks
            angle = np.round(angle / q) * q
        velocity = omega + rate_error
        torque = None
        if torque_on:
            if tr.wheel_torques is None:
                raise ValueError("the sensor set has wheel torques but the trajectory has none (Trajectory.wheel_torques is None)")
            need = int(k.max()) + 1 if n else 0
            if need > len(self._torque_error):
                more = self.rngs["wheel_torque"].standard_normal((need - len(self._torque_error), 6))
                more *= noise.wheel_torque_sigma_nm
                at = self._torque_pinned[len(self._torque_error):need]
                self._torque_error = np.concatenate([self._torque_error, np.where(np.isfinite(at), at, more)])
            torque = tr.wheel_torques[k] * self._torque_scale + self._torque_error[k]
        keep = self._keep("joint_states", n)
        return WheelSamples(s[keep], angle[keep], velocity[keep], tr.steer[k][keep], None if torque is None else torque[keep])

    def _imu(self, until: float) -> ImuSamples:
        tr, noise = self.trajectory, self.noise
        if self._imu_stamps is None:
            rows = self._contract_rows(until)
            ms = [self._contract[k] for k in rows]
            return ImuSamples(tr.t[rows].astype(float), np.array([m.yaw_rate for m in ms], dtype=float),
                              np.array([m.specific_force for m in ms], dtype=float).reshape(-1, 3),
                              np.array([math.nan if m.heading is None else m.heading for m in ms], dtype=float))
        s, drawn = self._imu_noise.take(until)
        n = len(s)
        r = self.rngs
        state = model_state_at(tr, s, side="left", stages=self.stages)
        yaw = state.r + drawn["gyro"][:, 0]
        if noise.has_gyro_bias and n:
            degph = math.radians(1.0) / 3600.0
            walk = noise.gyro_bias_walk_degph_rth * degph / math.sqrt(3600.0)
            prev = s[0] if math.isnan(self._bias_t) else self._bias_t
            steps = walk * np.sqrt(np.diff(s, prepend=prev)) * r["gyro_bias"].standard_normal(n)
            walked = self._bias + np.cumsum(steps)
            self._bias, self._bias_t = float(walked[-1]), float(s[-1])
            yaw = yaw + noise.gyro_bias_degph * degph + walked
        # The slow drift tilts the vector (a rotation, as the contract's); the per-sample white
        # noise, sigma sqrt(f T) (~11 deg at 200 Hz), is added to first order in the angle, as an
        # accelerometer's noise adds: a rotation by it would shorten the period's mean vector by
        # exp(-sigma^2 / 2) (1.8 % of g at 200 Hz), which the estimator would read as less gravity.
        if tr.gravity_body is None:  # the plane's slope error (world-fixed, :func:`slope_error`)
            slope_vector = seen_slope_vector(tr.slope, s, noise, self._tilt_phase, self._drift_azimuth)
            v = gravity_on_plane(slope_vector, state.psi, self.gravity)
        else:
            roll_drift, pitch_drift = tilt_drift(s, noise, self._roll_phase), tilt_drift(s, noise, self._tilt_phase)
            if self.gravity_at is not None:
                g = np.array([self.gravity_at(x, y, p) for x, y, p in zip(state.x, state.y, state.psi)]).reshape(-1, 3)
            else:  # the terrain is not in the trajectory: its rows' body-frame gravity, linear in time
                k = _period_index(tr.t, s, "left")
                a = ((s - tr.t[k]) / self.stages["h"][k])[:, None]
                g = tr.gravity_body[k] + a * (tr.gravity_body[k + 1] - tr.gravity_body[k])
            v = tilted_many(g, roll_drift, pitch_drift)
        # The white noise, first order in (roll, pitch): v + roll e_x x v + pitch e_y x v (tilted's linear part).
        roll_white, pitch_white = drawn["roll"][:, 0], drawn["tilt"][:, 0]
        e_x_cross = np.stack([np.zeros(n), -v[:, 2], v[:, 1]], axis=-1)
        e_y_cross = np.stack([v[:, 2], np.zeros(n), -v[:, 0]], axis=-1)
        force = -(v + roll_white[:, None] * e_x_cross + pitch_white[:, None] * e_y_cross)
        heading = np.full(n, math.nan)
        if noise.heading_sigma_deg is not None and n:
            slot = np.floor(s / noise.heading_period_s).astype(np.int64)  # a fix: the first sample of each heading period
            fix = slot > np.concatenate([[self._heading_slot], slot[:-1]])
            self._heading_slot = int(slot[-1])
            heading[fix] = state.psi[fix] + self.sigma["heading_rad"] * r["heading"].standard_normal(int(fix.sum()))
        keep = self._keep("imu/data", n)
        return ImuSamples(s[keep], yaw[keep], force[keep], heading[keep])

    def take(self, until: float) -> SensorStreams:
        """The samples of both streams stamped in ``(previous until, until]`` (and within ``end``)."""
        wheels, imu = self._wheels(until), self._imu(until)
        self.last = max(self.last, min(until, self.end))
        return SensorStreams(wheels, imu, self.meta)


def sample_sensor_streams(trajectory: Trajectory, noise: SensorNoise, seed: int, wheel_radius: float, gravity: float, *,
                          joint_rate_hz: float, imu_rate_hz: float, stamp_jitter_s: float = 0.0, encoder_ticks_per_rev: int = 0,
                          loss_probability: float = 0.0, random_phase: bool = True, end: float | None = None,
                          gravity_at=None, epochs: Trajectory | None = None) -> SensorStreams:
    """The wheel (``joint_states``) and IMU (``imu/data``) sample streams of ``trajectory`` at the
    rates of a real rover stack (METHOD §7, last bullet), each time-ordered, up to ``end`` (default
    the trajectory's end). A rate of 0 keeps that stream at the 60 s contract: exactly the epochs of
    :func:`sample_measurements` (same seed; wheel angles the integrated sampled rates, as the
    simulator node publishes them), and the options below do not apply to it.

    Stamps (per stream, independent): ``t_0 + i / f + phase + jitter`` (``t_0`` the trajectory's
    first row, 0 for the simulator's), the phase uniform in ``[0, 1/f)``
    (``random_phase=False``: 0, samples on the 60 s nodes), the jitter Gaussian of sigma
    ``stamp_jitter_s`` clipped to +-0.45/f (strictly increasing), rounded to the nanosecond. A stamp
    is the sample's true time: the truth is evaluated there.

    Truth at a sample (:func:`model_state_at`, :func:`wheel_angles_at`): the model's own period
    propagation re-run to the sample time, within a documented linearisation of the balance.

    Wheels at ``joint_rate_hz``: the held rates and steering of the period the sample closes (row
    k over ``(t_k, t_{k+1}]``); ``angles`` the true angle (exactly the integral of the held rates)
    plus the integral of the velocities' noise (a random walk: an angle increment over a period
    divided by T has the 60 s rate sigma ``sigma_rate``, proportional to the rate, independent from
    period to period), quantised to ``encoder_ticks_per_rev`` ticks (0 = none; rounding);
    ``velocities`` the held rate plus white noise of ``sigma_rate sqrt(f T)``; ``torques`` (torque sensor) the period's balanced torques
    times the per-wheel scale factors plus an error held over each period (sigma as the set's).

    IMU at ``imu_rate_hz``: the yaw rate of the model at the sample plus white noise
    ``sigma_gyro sqrt(f T)`` and the gyro bias (constant + random walk, evaluated at the sample);
    the specific force of the gravity in the body frame at the sample's heading (terrain: position)
    through a tilt error (the module doc's law) = the drift sinusoid at the sample + white noise
    ``sigma_tilt sqrt(f T)`` on each body axis;
    a heading (only with a heading sensor) on the first sample of each ``heading_period_s``, sigma
    as the set's. ``loss_probability``: each sample of either stream is dropped with it (seeded).

    ``T`` is the trajectory's control period (60 s). Every quantity draws from its own generator
    ``default_rng([seed, STREAM_IDS[name]])``; ``meta`` records them. The period means of the
    white noises (wheel rate, gyro, white tilt) and the torque errors are pinned to
    :func:`epoch_noise` of ``epochs`` (default ``trajectory``) and ``seed``, period ``(t_k,
    t_{k+1}]`` to the epoch stamped ``t_{k+1}`` where there is one; the tilt drift's phases and
    direction and the torque scale factors are the epochs' too. ``gravity_at(x, y, psi)``:
    on a terrain trajectory, the body-frame gravity at a pose (else the rows' gravity, linear in
    time). Cost: about 0.2 s per hour of 50 Hz wheels + 200 Hz IMU."""
    sampler = SensorStreamSampler(trajectory, noise, seed, wheel_radius, gravity, joint_rate_hz=joint_rate_hz, imu_rate_hz=imu_rate_hz,
                                  stamp_jitter_s=stamp_jitter_s, encoder_ticks_per_rev=encoder_ticks_per_rev,
                                  loss_probability=loss_probability, random_phase=random_phase, end=end, gravity_at=gravity_at,
                                  epochs=epochs)
    return sampler.take(sampler.end)
