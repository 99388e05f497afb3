"""Wheel-odometry/IMU localization: dead reckoning and the model-based slip correction (METHOD §7).

Both estimators share one interface, ``step(measurement) -> Estimate``, take one measurement at
a time and never look ahead, so a ROS node can drive them. A :class:`Measurement` stamped
``t_k`` describes the sample period ``(t_{k-1}, t_k]`` that it closes: the wheel rates and
steering angles held over it, the yaw rate averaged over it, and the heading and specific force
at ``t_k``. The first measurement only initialises (there is no period before it).

* :class:`DeadReckoning` — kinematic integration of the wheel speeds (no slip, no sideslip:
  :func:`kinematic_velocity`) along the IMU heading.
* :class:`SlipCorrectedOdometry` — the paper's method: the rover model with an *assumed* soil
  and the slope seen by the accelerometer predicts the slipping body velocity for the measured
  wheel rates and steering (quasi-static form of Eqs. 10–11), and that velocity is integrated
  instead of ``Omega R``.

Heading: both use the same 1-D Kalman filter — the averaged yaw rate predicts, the heading
measurement corrects — so that the comparison isolates the slip correction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rover_slip_loc.physics.config import Rover, Soil
from rover_slip_loc.errors import MeasurementError, StaleMeasurementError
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, kinematic_velocity, rigid_wheel_rates
from rover_slip_loc.physics.rover_model import RoverModel, world_velocity, wrap_angle
from rover_slip_loc.physics.terramechanics import ContactOptions


@dataclass(frozen=True)
class Measurement:
    """One sample of the wheel encoders, steering and IMU (SI units)."""

    stamp: float  # t_k [s]
    wheel_rates: np.ndarray  # (6,) [rad/s] mean over (t_{k-1}, t_k], wheels 1L, 1R, 2L, 2R, 3L, 3R
    steer: np.ndarray  # (6,) [rad] steering angles over the period
    yaw_rate: float  # [rad/s] mean over the period
    heading: float  # [rad] at t_k, from +X (east), counter-clockwise
    specific_force: np.ndarray  # (3,) [m/s^2] accelerometer at t_k, body frame (at rest: -gravity)

    def validate(self) -> None:
        """Raise MeasurementError naming the first unusable field."""
        for name, value, shape in (
            ("wheel_rates", self.wheel_rates, (6,)),
            ("steer", self.steer, (6,)),
            ("specific_force", self.specific_force, (3,)),
        ):
            array = np.asarray(value, dtype=float)
            if array.shape != shape:
                raise MeasurementError(f"{name} has shape {array.shape}; expected {shape}")
            if not np.all(np.isfinite(array)):
                raise MeasurementError(f"{name} holds a non-finite value: {array.tolist()}")
        for name in ("stamp", "yaw_rate", "heading"):
            if not math.isfinite(getattr(self, name)):
                raise MeasurementError(f"{name} = {getattr(self, name)!r} is not finite")
        if not np.asarray(self.specific_force)[2] > 0.0:
            raise MeasurementError(
                f"specific_force z = {np.asarray(self.specific_force)[2]!r}: must be > 0 (the rover stands on the ground)"
            )


@dataclass(frozen=True)
class Estimate:
    """Pose and velocity estimate at ``stamp``."""

    stamp: float  # [s]
    x: float  # east [m]
    y: float  # north [m]
    psi: float  # heading [rad], unwrapped
    u: float  # forward speed [m/s]
    v: float  # lateral speed [m/s]
    yaw_rate: float  # [rad/s]
    covariance: np.ndarray  # (3, 3) of (x, y, psi) [m^2, m^2 rad, rad^2]
    slip: np.ndarray = field(default_factory=lambda: np.zeros(6))  # (6,) estimated wheel slip [-]


@dataclass(frozen=True)
class ImuNoise:
    """Standard deviations the heading filter assumes (METHOD §7; heading: our choice)."""

    yaw_rate_sigma: float = math.radians(0.013)  # [rad/s]
    heading_sigma: float = math.radians(0.1)  # [rad]


@dataclass(frozen=True)
class OdometryUncertainty:
    """Growth of the position covariance per metre driven.

    Along track: ``sigma = speed_sigma_fraction`` (wheel-rate noise) plus the relative slip
    uncertainty times the slip; across track it follows the heading variance.
    """

    speed_sigma_fraction: float = 0.1  # per-sample relative speed noise of one wheel / sqrt(6)
    slip_sigma: float = 0.05  # dead reckoning: unmodelled slip, fraction of distance
    slip_relative_sigma: float = 0.15  # slip correction: relative error of the predicted slip
    slip_floor: float = 0.005  # slip correction: a floor on the slip error, fraction of distance


class _PoseIntegrator:
    """What both estimators share: timing, heading filter, covariance, trapezoidal integration."""

    def __init__(
        self,
        rover: Rover,
        initial_pose: tuple[float, float, float],
        *,
        imu: ImuNoise | None = None,
        uncertainty: OdometryUncertainty | None = None,
    ) -> None:
        self.rover = rover
        self.initial_pose = tuple(float(p) for p in initial_pose)
        self.imu = imu or ImuNoise()
        self.uncertainty = uncertainty or OdometryUncertainty()
        self.reset()

    def reset(self) -> None:
        """Back to the known initial pose, before any measurement."""
        x, y, psi = self.initial_pose
        self._last: Measurement | None = None
        self._estimate = Estimate(math.nan, x, y, psi, 0.0, 0.0, 0.0, np.diag([1e-8, 1e-8, self.imu.heading_sigma**2]))
        self._heading_var = self.imu.heading_sigma**2

    @property
    def estimate(self) -> Estimate:
        return self._estimate

    def _body_velocity(self, m: Measurement, previous: Measurement) -> tuple[float, float, np.ndarray]:
        """Body velocity (u, v) [m/s] over the period closed by ``m``, and the wheel slip (6,)."""
        raise NotImplementedError

    def _slip_sigma(self, slip: np.ndarray) -> float:
        raise NotImplementedError

    def step(self, m: Measurement) -> Estimate:
        """Fold in one measurement. A repeated stamp returns the current estimate unchanged; an
        older one raises :class:`StaleMeasurementError`; a bad one :class:`MeasurementError`
        (the state is untouched in every case). A dropped measurement is bridged: the next
        period is simply longer."""
        m.validate()
        if self._last is None:
            # Initialise: the known pose; the heading is the initial one, not the measured one.
            self._last = m
            e = self._estimate
            self._estimate = Estimate(m.stamp, e.x, e.y, e.psi, 0.0, 0.0, m.yaw_rate, e.covariance)
            return self._estimate
        previous = self._last
        dt = m.stamp - previous.stamp
        if dt == 0.0:
            return self._estimate
        if dt < 0.0:
            raise StaleMeasurementError(f"measurement stamped {m.stamp:.3f} s is older than the last one ({previous.stamp:.3f} s)")
        est = self._estimate
        psi0 = est.psi
        # Heading: predict with the mean yaw rate, correct with the heading measurement.
        psi_pred = psi0 + dt * m.yaw_rate
        var_pred = self._heading_var + (dt * self.imu.yaw_rate_sigma) ** 2
        gain = var_pred / (var_pred + self.imu.heading_sigma**2)
        psi1 = psi_pred + gain * wrap_angle(m.heading - psi_pred)
        self._heading_var = (1.0 - gain) * var_pred

        u, v, slip = self._body_velocity(m, previous)
        vx0, vy0 = world_velocity(u, v, psi0)
        vx1, vy1 = world_velocity(u, v, psi1)
        x = est.x + 0.5 * dt * (vx0 + vx1)  # trapezoidal rule over the heading's change
        y = est.y + 0.5 * dt * (vy0 + vy1)

        # Covariance: along-track (speed noise, slip uncertainty) and cross-track (heading).
        step_length = dt * math.hypot(u, v)
        along_sigma = step_length * math.hypot(self.uncertainty.speed_sigma_fraction, self._slip_sigma(slip))
        course = 0.5 * (psi0 + psi1)
        c, s = math.cos(course), math.sin(course)
        jac = np.array([[1.0, 0.0, -s * step_length], [0.0, 1.0, c * step_length], [0.0, 0.0, 0.0]])
        cov = jac @ est.covariance @ jac.T
        cov[:2, :2] += along_sigma**2 * np.outer([c, s], [c, s])
        cov[2, 2] = self._heading_var
        self._last = m
        self._estimate = Estimate(m.stamp, x, y, psi1, u, v, m.yaw_rate, cov, slip)
        return self._estimate


    def hold(self, m: Measurement) -> Estimate:
        """Fold in ``m`` after a gap too long to bridge: the rates of ``m`` describe its own
        sample period only, not the gap, so nothing is integrated. The position is held and
        its variance grown by ``(v_max * gap)^2`` on x and y (the farthest the rover can have
        driven); the heading is predicted without a turn, its variance grown by the yaw-rate
        noise over the gap, then corrected by the measured heading (the filter of
        :meth:`step` with a zero rate). Raises like :meth:`step`; the next period starts at ``m``."""
        m.validate()
        if self._last is None:
            return self.step(m)
        dt = m.stamp - self._last.stamp
        if dt <= 0.0:
            return self.step(m)
        est = self._estimate
        var_pred = self._heading_var + (dt * self.imu.yaw_rate_sigma) ** 2
        gain = var_pred / (var_pred + self.imu.heading_sigma**2)
        psi1 = est.psi + gain * wrap_angle(m.heading - est.psi)
        self._heading_var = (1.0 - gain) * var_pred
        cov = np.array(est.covariance, dtype=float)
        cov[:2, :2] += (self.rover.v_max * dt) ** 2 * np.eye(2)
        cov[2, :2] = cov[:2, 2] = 0.0  # the held position no longer depends on the old heading
        cov[2, 2] = self._heading_var
        self._last = m
        self._estimate = Estimate(m.stamp, est.x, est.y, psi1, 0.0, 0.0, m.yaw_rate, cov, np.zeros(6))
        return self._estimate

class DeadReckoning(_PoseIntegrator):
    """Kinematic integration of WO speed along the IMU heading: no slip (METHOD §7)."""

    def _body_velocity(self, m, previous):
        u, v, _ = kinematic_velocity(self.rover, m.wheel_rates, m.steer)
        return u, v, np.zeros(6)

    def _slip_sigma(self, slip):
        return self.uncertainty.slip_sigma


class SlipCorrectedOdometry(_PoseIntegrator):
    """Model-based slip correction (paper §4, METHOD §7).

    For each period the rover model on ``assumed_soil`` balances the forces for the measured
    wheel rates and steering under the gravity the accelerometer reads (minus the specific
    force, averaged over the period's two ends); the predicted body velocity is integrated
    instead of ``Omega R``. The quasi-static form is used: the velocity transient lasts
    milliseconds, far below the 60 s sample period (METHOD §4).
    """

    def __init__(
        self,
        rover: Rover,
        assumed_soil: Soil,
        initial_pose: tuple[float, float, float],
        *,
        contact_options: ContactOptions | None = None,
        imu: ImuNoise | None = None,
        uncertainty: OdometryUncertainty | None = None,
    ) -> None:
        self.model = RoverModel(rover, assumed_soil, contact_options)
        self.solver = QuasiStaticSolver(self.model)
        super().__init__(rover, initial_pose, imu=imu, uncertainty=uncertainty)

    def reset(self) -> None:
        super().reset()
        self.solver.reset()

    def _body_velocity(self, m, previous):
        # The wheels are driven by an electronic differential, so their true rates belong to one
        # rigid motion; projecting the noisy rates onto it keeps the noise from making the
        # model's wheels fight (which would bias the predicted speed low).
        rates = rigid_wheel_rates(self.rover, m.wheel_rates, m.steer)
        # One balance per period, at the mean of the gravity seen at its two ends (midpoint rule).
        gravity = -0.5 * (np.asarray(previous.specific_force, dtype=float) + np.asarray(m.specific_force, dtype=float))
        state = self.solver.solve(rates, m.steer, gravity)
        return state.u, state.v, state.wheels.slip

    def _slip_sigma(self, slip):
        u = self.uncertainty
        return u.slip_floor + u.slip_relative_sigma * float(np.mean(np.abs(slip)))
