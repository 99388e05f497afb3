"""Wheel-odometry/IMU localization: two baselines and the model-based slip correction (METHOD §7).

Every estimator has one interface, ``step(measurement) -> Estimate``, takes one measurement at
a time and never looks ahead, so a ROS node can drive it; a study's many runs are a batch of
them stepped together (``step_batch``, one measurement per run, the node's filter the batch of
one: :class:`PlanarKalmanFilter`). A :class:`Measurement` stamped
``t_k`` describes the sample period ``(t_{k-1}, t_k]`` that it closes: the wheel rates and
steering angles held over it, the yaw rate averaged over it, the specific force at ``t_k`` and,
only where an absolute heading sensor exists, the heading at ``t_k``; optionally (not in the
paper's sensor set) the wheel rate the rover commanded its motors over the period. The first
measurement only initialises (there is no period before it).

All three are the same extended Kalman filter (:class:`PlanarKalmanFilter`) with a different
model of the period's body velocity ``w = (u, v, r)`` (docs/localization.md has the equations):

* :class:`DeadReckoning` — WO kinematic speed, yaw rate = the gyro (robot_localization-style
  wheel twist + gyro); it knows nothing of slip.
* :class:`SteeringOdometry` — WO speed and the yaw rate of the steering geometry, no slip and no
  gyro (what ros2_controllers' steering odometry computes).
* :class:`SlipCorrectedOdometry` — the paper's method: the rover model on the *assumed* soil and
  the slope the accelerometer sees predicts ``(u, v, r)`` for the measured wheel rates and
  steering (quasi-static form of Eqs. 10–11); the gyro measures the same ``r`` and the two are
  fused by their variances. The variances are derived from what the model is uncertain about
  (wheel-rate noise, tilt noise, soil error, tilt drift) through the balance's sensitivities.

The state is ``[X, Y, psi, b_1 .. b_m]``: the pose at ``t_k`` and biases that stay (nearly)
fixed over a traverse — the soil error, the accelerometer's tilt drift, the gyro bias, the
baselines' unmodelled slip — so that the published covariance grows the way such errors do
(linearly in time, not as a random walk); and the commanded rim speed, constant while the
guidance holds its set point (a two-mode IMM, :meth:`PlanarKalmanFilter._step_modes`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from rover_slip_loc.errors import ConfigError, FilterStepError, MeasurementError, StaleMeasurementError
from rover_slip_loc.physics.config import Rover, Soil
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, inverses, kinematic_velocity, rigid_wheel_rates, solve_batch
from rover_slip_loc.physics.rover_model import RoverModel, batch_accelerations, wrap_angle
from rover_slip_loc.physics.terramechanics import ContactOptions


@dataclass(frozen=True)
class Measurement:
    """One sample of the wheel encoders, steering and IMU (SI units)."""

    stamp: float  # t_k [s]
    wheel_rates: np.ndarray  # (6,) [rad/s] mean over (t_{k-1}, t_k], wheels 1L, 1R, 2L, 2R, 3L, 3R
    steer: np.ndarray  # (6,) [rad] steering angles over the period
    yaw_rate: float  # [rad/s] gyro, mean over the period
    heading: float | None  # [rad] absolute heading at t_k from +X (east), CCW; None: no heading sensor
    specific_force: np.ndarray  # (3,) [m/s^2] accelerometer over the period (its mean; the 60 s contract's value at t_k), body frame (at rest: -gravity)
    # (6,) [N m] each drive wheel's torque about its axle over the period (motor-current class
    # sensor), positive driving the wheel forwards (the sign of its rate when driving forwards);
    # None: no torque sensor (the paper's rover).
    wheel_torques: np.ndarray | None = None
    # [rad/s] mean of the six wheel rates the rover commanded over the period (Eq. 13's Omega in the
    # paper model); None: not provided (the paper's sensor set). An input the rover's own locomotion
    # software knows, fused only where FilterNoise.commanded_rate_sigma is configured.
    commanded_wheel_rate: float | None = None

    def validate(self) -> None:
        """Raise MeasurementError naming the first unusable field."""
        arrays = [("wheel_rates", self.wheel_rates, (6,)), ("steer", self.steer, (6,)), ("specific_force", self.specific_force, (3,))]
        if self.wheel_torques is not None:
            arrays.append(("wheel_torques", self.wheel_torques, (6,)))
        for name, value, shape in arrays:
            array = np.asarray(value, dtype=float)
            if array.shape != shape:
                raise MeasurementError(f"{name} has shape {array.shape}; expected {shape}")
            if not np.all(np.isfinite(array)):
                raise MeasurementError(f"{name} holds a non-finite value: {array.tolist()}")
        for name in ("stamp", "yaw_rate"):
            if not math.isfinite(getattr(self, name)):
                raise MeasurementError(f"{name} = {getattr(self, name)!r} is not finite")
        if self.heading is not None and not math.isfinite(self.heading):
            raise MeasurementError(f"heading = {self.heading!r} is not finite (use None when there is no heading)")
        if self.commanded_wheel_rate is not None and not math.isfinite(self.commanded_wheel_rate):
            raise MeasurementError(
                f"commanded_wheel_rate = {self.commanded_wheel_rate!r} is not finite (use None when the command is not known)"
            )
        if not np.asarray(self.specific_force)[2] > 0.0:
            raise MeasurementError(
                f"specific_force z = {np.asarray(self.specific_force)[2]!r}: must be > 0 (the rover stands on the ground)"
            )


@dataclass(frozen=True)
class MeasurementBatch:
    """One measurement of every run of a batch (one stamp for all), validated, its arrays stacked
    over the runs (B, ...) once for the step's equations."""

    measurements: tuple[Measurement, ...]
    stamp: float  # t_k [s], every run's
    wheel_rates: np.ndarray  # (B, 6) [rad/s]
    steer: np.ndarray  # (B, 6) [rad]
    yaw_rate: np.ndarray  # (B,) [rad/s]
    specific_force: np.ndarray  # (B, 3) [m/s^2]
    heading: np.ndarray  # (B,) [rad]; NaN where a run has none
    commanded_wheel_rate: np.ndarray  # (B,) [rad/s]; NaN where a run has none

    @staticmethod
    def of(measurements: Sequence[Measurement]) -> MeasurementBatch:
        """The batch of ``measurements``; MeasurementError naming the first unusable one (and its
        run, in a batch of more than one) or stamps that differ."""
        ms = tuple(measurements)
        try:
            stacked = [np.array([getattr(m, name) for m in ms], dtype=float) for name in ("wheel_rates", "steer", "specific_force")]
            scalars = np.array([(m.stamp, m.yaw_rate) for m in ms], dtype=float)
            good = (all(a.shape == (len(ms), k) for a, k in zip(stacked, (6, 6, 3))) and np.all(np.isfinite(scalars))
                    and all(np.all(np.isfinite(a)) for a in stacked) and np.all(stacked[2][:, 2] > 0.0)
                    and all(m.wheel_torques is None and m.heading is None and m.commanded_wheel_rate is None for m in ms))
        except (TypeError, ValueError):
            good = False
        if not good:  # the slow path names what is wrong (and checks the optional fields)
            for b, m in enumerate(ms):
                try:
                    m.validate()
                except MeasurementError as exc:
                    raise MeasurementError(str(exc) if len(ms) == 1 else f"run {b}: {exc}") from None
            stacked = [np.array([getattr(m, name) for m in ms], dtype=float) for name in ("wheel_rates", "steer", "specific_force")]
        if any(m.stamp != ms[0].stamp for m in ms):
            raise MeasurementError(f"a batch's measurements share one stamp; got {sorted({m.stamp for m in ms})}")
        optional = np.array([(math.nan if m.heading is None else m.heading,
                              math.nan if m.commanded_wheel_rate is None else m.commanded_wheel_rate) for m in ms], dtype=float)
        return MeasurementBatch(ms, float(ms[0].stamp), stacked[0], stacked[1], np.array([m.yaw_rate for m in ms], dtype=float),
                                stacked[2], optional[:, 0], optional[:, 1])

    def take(self, runs: np.ndarray) -> MeasurementBatch:
        """The batch of the runs ``runs`` (indices) only."""
        return MeasurementBatch(tuple(self.measurements[b] for b in runs.tolist()), self.stamp, *(
            getattr(self, name)[runs] for name in ("wheel_rates", "steer", "yaw_rate", "specific_force", "heading", "commanded_wheel_rate")))


@dataclass(frozen=True)
class Estimate:
    """Pose and body-velocity estimate at ``stamp`` with their covariances."""

    stamp: float  # [s]
    x: float  # east [m]
    y: float  # north [m]
    psi: float  # heading [rad], unwrapped
    u: float  # forward speed over the period [m/s]
    v: float  # lateral speed over the period [m/s]
    yaw_rate: float  # r over the period [rad/s]
    covariance: np.ndarray  # (3, 3) of (x, y, psi) [m^2, m^2 rad, rad^2]
    slip: np.ndarray = field(default_factory=lambda: np.zeros(6))  # (6,) estimated wheel slip [-]
    twist_covariance: np.ndarray = field(default_factory=lambda: np.diag([1e6, 1e6, 1e6]))  # (3, 3) of (u, v, r)


@dataclass(frozen=True)
class FilterNoise:
    """The sensor noise the filters assume (the sensor set's specification, METHOD §7).

    wheel_rim_sigma: sigma of each wheel's rate as rim speed [m/s] at ``nominal_wheel_rate``
        [rad/s], proportional to the rate.
    gyro_sigma: white noise of the period-mean yaw rate [rad/s].
    tilt_sigma: white noise of the tilt the accelerometer sees [rad], per axis.
    tilt_drift_sigma, tilt_drift_time: the tilt's slow drift as a first-order Gauss–Markov
        process per axis: standard deviation [rad] and correlation time [s].
    tilt_drift_model: ``"gauss_markov"`` (the above, per body axis) or ``"oscillator"``: the
        drift as the specification gives it, a slope error oscillating with the period
        ``2 pi tilt_drift_time`` and the amplitude ``A = sqrt(2) tilt_drift_sigma`` in an unknown,
        world-fixed direction — per world axis (X, Y) an undamped oscillator of two states
        (its in-phase and quadrature parts), each of prior sigma ``A / 2`` (a uniformly random
        direction shares the variance ``A^2 / 2`` between the axes), no process noise.
    heading_sigma: absolute heading noise [rad]; ``None`` = no heading is fused, whatever the
        measurements carry (the paper's rover has no heading sensor).
    gyro_bias_sigma: prior sigma of a constant gyro bias [rad/s]; ``None`` = no bias state.
    gyro_bias_walk: its random-walk density [rad/s/sqrt(s)].
    wheel_torque_sigma: white noise of each wheel's drive-torque sample [N m]; ``None`` = no
        torque is fused, whatever the measurements carry (the paper's rover has no torque sensor).
    wheel_torque_scale_sigma: 1-sigma relative scale-factor error of each wheel's torque, a
        constant per wheel (motor constant and gear efficiency) [-]; 0 = none.
    commanded_rate_sigma: relative sigma [-] with which the period's mean wheel rate follows the
        commanded one (``Measurement.commanded_wheel_rate``, the motor loop's tracking error);
        ``None`` = no command is fused, whatever the measurements carry (the paper's set).
    """

    wheel_rim_sigma: float = 0.0025
    nominal_wheel_rate: float = 0.0779
    gyro_sigma: float = math.radians(0.013)
    tilt_sigma: float = math.radians(0.1)
    tilt_drift_sigma: float = math.radians(0.1) / math.sqrt(2.0)
    tilt_drift_time: float = 6.0 * 3600.0 / (2.0 * math.pi)
    heading_sigma: float | None = None
    gyro_bias_sigma: float | None = None
    gyro_bias_walk: float = 0.0
    wheel_torque_sigma: float | None = None
    wheel_torque_scale_sigma: float = 0.0
    commanded_rate_sigma: float | None = None
    tilt_drift_model: str = "oscillator"

    def wheel_rate_sigma(self, rates: np.ndarray, wheel_radius: float) -> np.ndarray:
        """Sigma [rad/s] of each wheel-rate sample (6,), proportional to the rate."""
        return (self.wheel_rim_sigma / wheel_radius) * np.abs(rates) / self.nominal_wheel_rate


@dataclass(frozen=True)
class ModelUncertainty:
    """What the velocity models are unsure of beyond sensor noise (1-sigma, relative).

    soil_error_tolerance: the slip-corrected filter's soil error, per parameter (c, phi, rho),
        a constant over the traverse (METHOD §7: 10 %).
    unmodelled_slip: the baselines' speed-scale error, a constant (slip they do not model), and
        the white sigma of their lateral speed as a fraction of the forward speed (sideslip).
    steering_yaw_scale: steering odometry's yaw-rate scale error in turns (the slipping,
        over-constrained rover turns less than its steering geometry says).
    set_point_change_probability: with a value, the commanded rim speed ``Vbar = Omega R`` (one
        rate for all six wheels, Eq. 13) becomes a state, estimated by an interacting multiple
        model of two modes: *held* — the speed loop (Eq. 12) holds the rover's speed at the
        guidance's set point, so ``Vbar`` is constant (no process noise) — and *changing* — the
        guidance moves the set point and ``Vbar`` walks by ``set_point_rate * dt`` per period.
        This is the prior probability per period of going from held to changing (default 1e-4,
        chosen on development seeds). ``None``: no such state, each period's encoder rates are
        used as measured.
    set_point_settle_probability: the prior probability per period of going from changing to held.
    set_point_rate: the guidance's largest rate of change of the set point [m/s^2], a property of
        the rover's guidance (node parameter ``set_point_rate_mps2``): for a proportional approach,
        :func:`approach_set_point_rate`; default that of the reference traverse's guidance,
        (40 m/h)^2 / 20 m = 6.17e-6 m/s^2 (every other phase holds its set point). The
        localization study sets it from each scenario's guidance.
    """

    soil_error_tolerance: float = 0.1
    unmodelled_slip: float = 0.05
    steering_yaw_scale: float = 0.1
    set_point_change_probability: float | None = 1e-4
    set_point_settle_probability: float = 0.1
    set_point_rate: float = 6.17e-6


PER_RUN_UNCERTAINTY = ("soil_error_tolerance", "set_point_rate")
"""The :class:`ModelUncertainty` fields in which the runs of one batch may differ (a campaign's
routes: each its soil error's tolerance and its guidance's rate); they share the others."""


def approach_set_point_rate(target_speed_mps: float, approach_radius_m: float) -> float:
    """The largest rate of change [m/s^2] of a proportional approach's speed set point: within
    ``approach_radius_m`` of its target the guidance commands ``V = Vd d / r`` (``d`` the distance
    left), so ``|dV/dt| = (Vd / r) |dd/dt| = Vd V / r``, largest at the approach's start: ``Vd^2 / r``."""
    if not (target_speed_mps >= 0.0 and approach_radius_m > 0.0):
        raise ValueError(f"approach_set_point_rate: target speed {target_speed_mps!r} m/s (allowed >= 0) and approach radius "
                         f"{approach_radius_m!r} m (allowed > 0)")
    return target_speed_mps**2 / approach_radius_m


# Initial pose: known (METHOD §7), a tiny variance keeps the covariance positive definite.
INITIAL_POSE_SIGMA = (1e-4, 1e-4, 1e-4)  # [m, m, rad]
# White floor on every velocity model's (u, v, r) [m/s, m/s, rad/s]: about the quasi-static
# balance's own solve tolerance, so that the twist covariance is never singular.
VELOCITY_FLOOR = (1e-9, 1e-9, 1e-9)
# A step's full state covariance may have eigenvalues down to -PSD_TOLERANCE times its largest
# (round-off of the products: the reference traverse's smallest is +6e-14 of the largest); the
# published (x, y, psi) and (u, v, r) blocks must be positive definite.
PSD_TOLERANCE = 1e-12


@dataclass(frozen=True)
class Bias:
    """One bias state: prior sigma and its dynamics over ``dt``: ``b+ = phi b + n``."""

    name: str
    sigma: float  # prior (and stationary, for Gauss-Markov) standard deviation
    time_constant: float = math.inf  # Gauss–Markov correlation time [s]; inf: constant
    walk: float = 0.0  # random-walk density [unit/sqrt(s)]
    frequency: float = 0.0  # > 0: this state and the next are an undamped oscillator at this [rad/s]

    def transition(self, dt: float) -> tuple[float, float]:
        """(phi, process variance) over ``dt`` [s]."""
        if math.isfinite(self.time_constant):
            phi = math.exp(-dt / self.time_constant)
            return phi, self.sigma**2 * (1.0 - phi * phi) + self.walk**2 * dt
        return 1.0, self.walk**2 * dt


@dataclass(frozen=True)
class VelocityPrior:
    """The model's body velocity over one period, for each run of a batch of B: mean (B, 3),
    white covariance (B, 3, 3), sensitivity to the bias states (B, 3, m), and the wheel slip
    (B, 6) it implies; ``refused``: run -> why the model has no velocity for it this period
    (its step is refused, not guessed). :meth:`run` is one run's, arrays without the batch axis."""

    mean: np.ndarray
    noise: np.ndarray
    bias_jacobian: np.ndarray
    slip: np.ndarray
    refused: Mapping[int, str] = field(default_factory=dict)

    def run(self, b: int) -> VelocityPrior:
        """Run ``b``'s prior: mean (3,), noise (3, 3), bias_jacobian (3, m), slip (6,)."""
        return VelocityPrior(self.mean[b], self.noise[b], self.bias_jacobian[b], self.slip[b])

    @staticmethod
    def stack(priors: Sequence[VelocityPrior]) -> VelocityPrior:
        """The batch of single-run priors (each as :meth:`run` gives them)."""
        return VelocityPrior(*(np.stack([getattr(p, name) for p in priors]) for name in ("mean", "noise", "bias_jacobian", "slip")))


class PlanarKalmanFilter:
    """The EKF shared by the estimators (docs/localization.md, "The filter"), for a batch of B
    runs stepped together: states (B, n), covariances (B, n, n). A batch's runs share the
    filter's noise and their measurements' stamps (as a route's noise seeds do, or the periods
    of routes started together); each has its own initial pose and may have its own
    :class:`ModelUncertainty` (differing in :data:`PER_RUN_UNCERTAINTY` only); each run is
    exactly the filter it would be alone. Runs whose traverse has ended leave the batch
    (:meth:`keep_runs`). The node's filter is the batch of one, which
    :meth:`step`, :attr:`state`, :attr:`covariance` and :attr:`estimate` address directly.

    Subclasses give :attr:`biases` and :meth:`velocity_priors`; ``fuses_gyro`` says whether the
    gyro is a measurement of the model's yaw rate (else the model may use it as its yaw rate).
    """

    fuses_gyro = False
    # State indices the measurement updates must leave unestimated (Schmidt–Kalman "consider"
    # states: their uncertainty is carried, their estimate stays at its prior mean).
    consider_states: tuple[int, ...] = ()

    def __init__(
        self,
        rover: Rover,
        initial_pose: tuple[float, float, float] | np.ndarray,
        *,
        noise: FilterNoise | None = None,
        uncertainty: ModelUncertainty | Sequence[ModelUncertainty] | None = None,
        batch: int = 1,
    ) -> None:
        if not (isinstance(batch, int) and batch >= 1):
            raise ConfigError(f"batch = {batch!r}: the number of runs stepped together, an integer >= 1")
        self.rover = rover
        self.batch = batch
        pose = np.asarray(initial_pose, dtype=float)
        if pose.shape not in ((3,), (batch, 3)) or not np.all(np.isfinite(pose)):
            raise ConfigError(f"initial_pose of shape {pose.shape}: allowed is one finite (x, y, psi) for every run, or one per run ({batch}, 3)")
        self.initial_pose = np.array(np.broadcast_to(pose, (batch, 3)))  # (B, 3): each run's
        self.noise = noise or FilterNoise()
        uncertainties = _per_run_uncertainty(uncertainty, batch)
        self.uncertainty = uncertainties[0]  # what the runs share (every field but PER_RUN_UNCERTAINTY)
        self._run_uncertainty = {name: np.array([getattr(u, name) for u in uncertainties], dtype=float) for name in PER_RUN_UNCERTAINTY}
        self.biases: tuple[Bias, ...] = tuple(self._biases())
        self._bias_index = {b.name: 3 + i for i, b in enumerate(self.biases)}
        self.reset()

    # -- what subclasses define ---------------------------------------------------------------

    def _rate_biases(self) -> list[Bias]:
        """The rim-speed state, where configured: constant between set-point changes (those are
        handled in :meth:`_step_modes`)."""
        if self.uncertainty.set_point_change_probability is None:
            return []
        return [Bias("rim_speed", self.rover.v_max)]

    def _biases(self) -> list[Bias]:
        biases = self._rate_biases()
        if self.noise.gyro_bias_sigma is not None:
            biases.append(Bias("gyro_bias", self.noise.gyro_bias_sigma, walk=self.noise.gyro_bias_walk))
        return biases

    def _run_bias_sigmas(self) -> np.ndarray:
        """Each run's prior bias sigmas (B, m): :attr:`biases`' (subclasses set the per-run ones)."""
        return np.tile([b.sigma for b in self.biases], (self.batch, 1))

    def velocity_priors(self, ms: MeasurementBatch, previous: MeasurementBatch, bias: np.ndarray) -> VelocityPrior:
        """Each run's (u, v, r) model of the period ``(previous, ms]`` at its current bias
        estimate ``bias[b]`` (bias (B, m))."""
        raise NotImplementedError

    def velocity_prior(self, m: Measurement, previous: Measurement, bias: np.ndarray) -> VelocityPrior:
        """The period's (u, v, r) model at the bias estimate ``bias`` (m,) of a batch of one:
        :meth:`velocity_priors` of one run; raises FilterStepError where it has none."""
        priors = self.velocity_priors(MeasurementBatch.of([m]), MeasurementBatch.of([previous]), np.asarray(bias, dtype=float)[None, :])
        if priors.refused:
            raise FilterStepError(priors.refused[0])
        return priors.run(0)

    def period_wheel_rates(self, ms: MeasurementBatch | Sequence[Measurement]) -> tuple[np.ndarray, np.ndarray]:
        """Each run's period wheel rates (B, 6) [rad/s] the velocity models use, and the relative
        variance (B,) [-] of their common scale (the only part of their noise the models propagate).

        With a rim-speed state (``uncertainty.set_point_change_probability``): the measured rates
        rescaled so that their mean is the state's rate, and 0 (the rate's error is the state's,
        coupled in by :meth:`rim_speed_column`). Otherwise the encoders' rates, whose mean has
        the relative variance of :func:`_mean_rate_variance`; where a commanded rate is
        configured (``noise.commanded_rate_sigma``) and measured, the rates are rescaled to the
        inverse-variance weighted mean of the encoders' mean and the command (both measure the
        period's mean rate), with the fused variance."""
        ms = _as_batch(ms)
        rates = ms.wheel_rates
        mean = rates.mean(axis=1)
        if "rim_speed" in self._bias_index:  # the state's rate; its error is a state, not white
            rim = self.states[:, self._bias_index["rim_speed"]] / self.rover.wheel_radius
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                scale = rim / mean
            # A mean so small that the ratio overflows (a subnormal) carries no direction: one rate.
            usable = np.isfinite(scale)[:, None]
            return np.where(usable, rates * np.where(usable[:, 0], scale, 0.0)[:, None], rim[:, None]), np.zeros(len(mean))
        encoder_var = _mean_rate_variance(self.noise, rates, self.rover.wheel_radius)
        sigma = self.noise.commanded_rate_sigma
        command = ms.commanded_wheel_rate
        if sigma is None:
            return rates, encoder_var
        fuse = np.isfinite(command) & (mean != 0.0) & (encoder_var != 0.0)
        command_var = max(sigma, 1e-12) ** 2  # relative, like encoder_var
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = command / mean
            fused = (1.0 / encoder_var + ratio / command_var) / (1.0 / encoder_var + 1.0 / command_var)  # in units of mean
            fused_var = 1.0 / (1.0 / encoder_var + 1.0 / command_var)
        return np.where(fuse[:, None], rates * np.where(fuse, fused, 1.0)[:, None], rates), np.where(fuse, fused_var, encoder_var)

    def rim_speed_column(self, jac: np.ndarray, mean: np.ndarray, rows: tuple[int, ...]) -> None:
        """With a rim-speed state, write ``dw/dVbar`` into ``jac`` (B, 3, m): the rows ``rows`` of
        ``mean`` (B, 3) are proportional to the wheel rate (the models are homogeneous of degree
        one in it), so their derivative is ``mean / Vbar`` (0 in a run whose ``Vbar`` is 0)."""
        i = self._bias_index.get("rim_speed")
        if i is None:
            return
        rim = self.states[:, i]
        for k in rows:
            jac[:, k, i - 3] = np.divide(mean[:, k], rim, out=np.zeros(len(rim)), where=rim != 0.0)

    def _rim_speed_variance(self, rim: np.ndarray) -> np.ndarray:
        """Variance [m^2/s^2] of the six encoders' mean as rim speed at the rim speeds ``rim``
        (each wheel's sigma proportional to its rate, METHOD §7), never below a floor."""
        k = self.noise.wheel_rim_sigma / (self.rover.wheel_radius * self.noise.nominal_wheel_rate)
        return np.maximum((k * rim) ** 2 / 6.0, VELOCITY_FLOOR[0] ** 2)

    def _encoder_rim_speed(self, ms: MeasurementBatch) -> np.ndarray:
        """Each run's encoders' mean as rim speed (B,) [m/s] (Eq. 13's one rate)."""
        return self.rover.wheel_radius * ms.wheel_rates.mean(axis=1)

    def _start_rim_speed(self, ms: MeasurementBatch | Sequence[Measurement]) -> None:
        """The rim-speed state from the encoders alone, uncorrelated with the rest."""
        i = self._bias_index["rim_speed"]
        self.states[:, i] = self._encoder_rim_speed(_as_batch(ms))
        self.covariances[:, i, :] = self.covariances[:, :, i] = 0.0
        self.covariances[:, i, i] = self._rim_speed_variance(self.states[:, i])

    def _rim_speed_update(self, ms: MeasurementBatch) -> np.ndarray:
        """Fold the period's encoders' mean rim speed (Eq. 13's one rate, whatever the vehicle
        model) and, where fused, the command into the rim-speed state; return each run's
        log-likelihood (B,) of the encoders' innovation (the IMM's mode likelihood)."""
        i = self._bias_index["rim_speed"]
        h = np.zeros(self.states.shape[1])
        h[i] = 1.0
        innovation = self._encoder_rim_speed(ms) - self.states[:, i]
        var = self._noise_scale * self._rim_speed_variance(self.states[:, i])
        s = self.covariances[:, i, i] + var
        self.states, self.covariances = _scalar_update(self.states, self.covariances, h, innovation, var)
        commanded = np.isfinite(ms.commanded_wheel_rate)
        if self.noise.commanded_rate_sigma is not None and commanded.any():
            command = self.rover.wheel_radius * np.where(commanded, ms.commanded_wheel_rate, 0.0)
            var = np.maximum((self.noise.commanded_rate_sigma * self.states[:, i]) ** 2, VELOCITY_FLOOR[0] ** 2)
            states, covariances = _scalar_update(self.states, self.covariances, h, command - self.states[:, i], var)
            self.states = np.where(commanded[:, None], states, self.states)
            self.covariances = np.where(commanded[:, None, None], covariances, self.covariances)
        return -0.5 * (np.log(2.0 * math.pi * s) + innovation**2 / s)

    def _step_modes(self, ms: MeasurementBatch, previous: MeasurementBatch, dt: float) -> list[Estimate]:
        """One period of the interacting multiple-model filter (IMM, Bar-Shalom et al. 2001,
        §11.6.6) over the rim speed's two modes: *held* (the set point holds, Eq. 12 keeps the
        speed there: ``Vbar`` constant) and *changing* (the guidance moves the set point:
        ``Vbar`` walks by ``set_point_rate * dt`` per period). Mixing by the mode transition
        matrix, each mode's full filter step (the encoders, the velocity prior, the gyro, the
        propagation), the modes weighed by their encoder likelihoods, the output their moment
        match; every run with its own mode probabilities."""
        u = self.uncertainty
        i = self._bias_index["rim_speed"]
        p, q = u.set_point_change_probability, u.set_point_settle_probability
        trans = np.array([[1.0 - p, p], [q, 1.0 - q]])  # trans[a, b] = P(mode b now | mode a before)
        prob = self._mode_prob  # (B, 2)
        c = prob @ trans  # (B, 2): the predicted mode probabilities
        results = []
        for j, walk_var in enumerate((0.0, (self._run_uncertainty["set_point_rate"] * dt) ** 2)):
            w = trans[:, j] * prob / c[:, j:j + 1]  # (B, 2): P(mode a before | mode j now)
            x0 = sum(w[:, k, None] * xk for k, (xk, _) in enumerate(self._modes))
            p0 = sum(w[:, k, None, None] * (pk + _outer(xk - x0, xk - x0)) for k, (xk, pk) in enumerate(self._modes))
            p0[:, i, i] += walk_var
            self.states, self.covariances = x0, p0
            loglik = self._rim_speed_update(ms)
            step = self._advance(ms, dt, self.velocity_priors(ms, previous, self.states[:, 3:]), self.fuses_gyro)
            results.append((np.log(np.maximum(c[:, j], 1e-300)) + loglik, self.states, self.covariances, step))
        logs = np.stack([r[0] for r in results], axis=1)  # (B, 2)
        prob = np.exp(logs - logs.max(axis=1, keepdims=True))
        self._mode_prob = prob / prob.sum(axis=1, keepdims=True)
        self._modes = [(r[1], r[2]) for r in results]
        return self._merge_modes(ms, [r[3] for r in results])

    def _merge_modes(self, ms: MeasurementBatch, steps: list[_Twist]) -> list[Estimate]:
        """Moment match of the modes into the states and covariances, and the published estimates."""
        prob = self._mode_prob
        x = sum(prob[:, j, None] * xj for j, (xj, _) in enumerate(self._modes))
        cov = sum(prob[:, j, None, None] * (pj + _outer(xj - x, xj - x)) for j, (xj, pj) in enumerate(self._modes))
        self.states, self.covariances = x, _symmetric(cov)
        twist = sum(prob[:, j, None] * s.twist for j, s in enumerate(steps))
        twist_cov = sum(prob[:, j, None, None] * (s.covariance + _outer(s.twist - twist, s.twist - twist)) for j, s in enumerate(steps))
        best = np.argmax(prob, axis=1)
        slip = np.where((best == 0)[:, None], steps[0].slip, steps[1].slip)
        return self._publish(ms, _Twist(twist, _symmetric(twist_cov), slip))

    def _publish(self, ms: MeasurementBatch, twist: _Twist) -> list[Estimate]:
        """The runs' estimates at ``ms`` from the states and the period's twist."""
        x, w, pose = self.states.tolist(), twist.twist.tolist(), self.covariances[:, :3, :3].copy()
        self._estimates = [
            Estimate(ms.stamp, x[b][0], x[b][1], x[b][2], w[b][0], w[b][1], w[b][2], pose[b], twist.slip[b], twist.covariance[b])
            for b in range(len(x))
        ]
        return self._estimates

    # -- state --------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the known initial pose and the bias priors, before any measurement."""
        n = 3 + len(self.biases)
        self.states = np.zeros((self.batch, n))
        self.states[:, :3] = self.initial_pose
        variances = np.concatenate([np.tile(np.square(INITIAL_POSE_SIGMA), (self.batch, 1)), np.square(self._run_bias_sigmas())], axis=1)
        self.covariances = variances[:, :, None] * np.eye(n)
        pose_covariance = np.diag(np.square(INITIAL_POSE_SIGMA))
        self._last: MeasurementBatch | None = None
        self._modes: list[tuple[np.ndarray, np.ndarray]] = []  # the rim-speed IMM's (states, covariances) per mode
        self._mode_prob = np.zeros((self.batch, 0))
        self._refused: dict[int, str] = {}  # the runs of the step being taken whose velocity model refused it
        self._estimates = [Estimate(math.nan, x, y, psi, 0.0, 0.0, 0.0, pose_covariance.copy()) for x, y, psi in self.initial_pose.tolist()]

    def keep_runs(self, runs: Sequence[int]) -> None:
        """Go on with the runs ``runs`` only (indices into the batch, in their new order), every
        one exactly as it was: the runs whose traverse has ended leave a batch this way."""
        keep = np.asarray(runs, dtype=np.intp)
        if keep.ndim != 1 or not len(keep) or np.any((keep < 0) | (keep >= self.batch)) or len(set(keep.tolist())) != len(keep):
            raise ConfigError(f"keep_runs({list(runs)!r}): allowed are distinct run indices in [0, {self.batch})")
        self.batch = len(keep)
        self.initial_pose = self.initial_pose[keep]
        self._run_uncertainty = {name: value[keep] for name, value in self._run_uncertainty.items()}
        self.states, self.covariances = self.states[keep], self.covariances[keep]
        self._last = None if self._last is None else self._last.take(keep)
        self._modes = [(x[keep], p[keep]) for x, p in self._modes]
        self._mode_prob = self._mode_prob[keep]
        self._estimates = [self._estimates[b] for b in keep.tolist()]
        self._keep_runs(keep.tolist())

    def _keep_runs(self, keep: list[int]) -> None:
        """What a subclass keeps per run, for :meth:`keep_runs` (nothing here)."""

    def _one(self, what: str) -> int:
        """0, the run of a batch of one; a ConfigError naming ``what`` for a larger batch."""
        if self.batch != 1:
            raise ConfigError(f"{what} is for a batch of one; this filter steps {self.batch} runs "
                              "(use states, covariances, estimates and step_batch)")
        return 0

    @property
    def state(self) -> np.ndarray:
        """The state (n,) of a batch of one (a view: writing it writes the filter's)."""
        return self.states[self._one("state")]

    @state.setter
    def state(self, value: np.ndarray) -> None:
        self.states[self._one("state")] = value

    @property
    def covariance(self) -> np.ndarray:
        """The state covariance (n, n) of a batch of one (a view, as :attr:`state`)."""
        return self.covariances[self._one("covariance")]

    @covariance.setter
    def covariance(self, value: np.ndarray) -> None:
        self.covariances[self._one("covariance")] = value

    @property
    def estimate(self) -> Estimate:
        return self._estimates[self._one("estimate")]

    @property
    def estimates(self) -> list[Estimate]:
        """The runs' last estimates."""
        return list(self._estimates)

    def bias(self, name: str, run: int = 0) -> tuple[float, float]:
        """(estimate, sigma) of a bias state by name, of run ``run``."""
        i = self._bias_index[name]
        return float(self.states[run, i]), float(math.sqrt(self.covariances[run, i, i]))

    def tilt_states(self) -> tuple[list[int], np.ndarray]:
        """The tilt-drift states' indices in the bias vector (2,) and each run's (B, 2, 2) map
        from them to the body's (roll, pitch) errors at its current heading: the identity for
        the body-axis Gauss–Markov model, :func:`_slope_error_to_body` for the world-fixed
        oscillator."""
        if "tilt_roll" in self._bias_index:
            return [self._bias_index["tilt_roll"] - 3, self._bias_index["tilt_pitch"] - 3], np.repeat(np.eye(2)[None], self.batch, axis=0)
        return [self._bias_index["tilt_x"] - 3, self._bias_index["tilt_y"] - 3], _slope_error_to_body(self.states[:, 2])

    # The attributes one step changes (:meth:`_guarded`); subclasses add theirs.
    _step_state: tuple[str, ...] = ("states", "covariances", "_last", "_modes", "_mode_prob", "_estimates")

    def _solvers(self) -> list[Any]:
        """The quasi-static solvers whose warm start a refused step leaves behind (none here)."""
        return []

    _noise_scale = 1.0
    """The factor on the period's white-noise variances in the step being taken: 1 for a period of
    ``T``; ``T / tau`` in :meth:`preview` of a part ``tau`` of a period."""

    def preview(self, m: Measurement, noise_scale: float = 1.0) -> Estimate:
        """The estimate :meth:`step` would give for ``m`` (a batch of one), with the filter left
        exactly as it was (its state, the steps' bookkeeping and its solvers' warm starts), so
        that the next :meth:`step` gives what it gives without the preview, bit for bit.

        For the part ``(t_k, t_k + tau]`` of an open period (``m`` its means so far, stamped
        ``t_k + tau``): ``noise_scale = T / tau`` (>= 1). METHOD §7's sigmas are those of a mean
        over ``T``; the mean of white noise over ``tau`` has ``T / tau`` times that variance, so
        every white variance of the step (the velocity prior's, the gyro's, the encoders' mean)
        is scaled by it; the model's own white terms with them, which errs on the side of caution.
        Raises like :meth:`step`."""
        self._one("preview")
        ms = self._checked([m])
        if not (math.isfinite(noise_scale) and noise_scale >= 1.0):
            raise ConfigError(f"noise_scale = {noise_scale!r}: must be finite and >= 1 (T / tau of a part tau of a period)")
        self._noise_scale = noise_scale
        try:
            return self._guarded(self._step, ms, commit=False)[0]
        finally:
            self._noise_scale = 1.0

    def _guarded(self, advance: Any, ms: MeasurementBatch, *, commit: bool = True) -> list[Estimate]:
        """Run one step ``advance(ms)`` of every run as a transaction: if it raises, or leaves a
        run that :meth:`check` refuses (or whose velocity model refused it), every attribute of
        :attr:`_step_state` is restored for every run (the runs share their stamps: a batch
        steps together; the previous estimates are kept), the solvers forget their warm start,
        and FilterStepError names the refused runs. ``commit=False`` (:meth:`preview`): restored
        in every case, the solvers' warm starts too."""
        saved = {name: _copied(getattr(self, name)) for name in self._step_state}
        warm = [solver.warm_start() for solver in self._solvers()]
        self._refused: dict[int, str] = {}
        try:
            estimates = advance(ms)
            refused = {**self._refused, **self.check(estimates)}
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            self._restore(saved, warm if not commit else None)
            if isinstance(exc, (FilterStepError, MeasurementError)):
                raise
            raise FilterStepError(f"{type(exc).__name__}: {exc}") from exc
        if refused or not commit:
            self._restore(saved, warm if not commit else None)
        if refused:
            raise FilterStepError("; ".join(refused[b] if self.batch == 1 else f"run {b}: {refused[b]}" for b in sorted(refused)))
        return estimates

    def _restore(self, saved: dict[str, Any], warm: list[Any] | None) -> None:
        """The attributes ``saved`` back; the solvers' warm starts ``warm`` back, or forgotten (None)."""
        for name, value in saved.items():
            setattr(self, name, value)
        if warm is None:
            for solver in self._solvers():
                solver.reset()
        else:
            for solver, start in zip(self._solvers(), warm, strict=True):
                solver.restore_warm_start(start)

    def check(self, estimates: Sequence[Estimate]) -> dict[int, str]:
        """Each run whose state or estimate is refused, and why: unless the state and estimate are
        finite, the state covariance symmetric PSD (to :data:`PSD_TOLERANCE`) and the published
        pose and twist covariances symmetric positive definite."""
        x, p = self.states, self.covariances
        finite = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(p), axis=(1, 2))
        symmetric = np.all(p == np.swapaxes(p, 1, 2), axis=(1, 2))
        eig = np.linalg.eigvalsh(np.where(finite[:, None, None], p, 0.0))
        psd = eig[:, 0] >= -PSD_TOLERANCE * np.maximum(eig[:, -1], 0.0)
        published = [np.array([e.covariance for e in estimates]), np.array([e.twist_covariance for e in estimates])]
        numbers = np.array([(e.stamp, e.x, e.y, e.psi, e.u, e.v, e.yaw_rate) for e in estimates])
        slips = np.array([e.slip for e in estimates])
        estimate_finite = (np.all(np.isfinite(numbers), axis=1) & np.all(np.isfinite(slips), axis=1)
                           & np.all([np.all(np.isfinite(block), axis=(1, 2)) for block in published], axis=0))
        definite = [np.all(block == np.swapaxes(block, 1, 2), axis=(1, 2))
                    & (np.linalg.eigvalsh(np.where(estimate_finite[:, None, None], block, np.eye(3)))[:, 0] > 0.0) for block in published]
        refused: dict[int, str] = {}
        for b in np.flatnonzero(~(finite & symmetric & psd & estimate_finite & definite[0] & definite[1])):
            stamp = estimates[b].stamp
            if not finite[b]:
                refused[b] = f"non-finite state or covariance at {stamp:.3f} s"
            elif not symmetric[b]:
                refused[b] = f"asymmetric covariance at {stamp:.3f} s"
            elif not psd[b]:
                refused[b] = (f"covariance not positive semi-definite at {stamp:.3f} s "
                              f"(eigenvalues {eig[b, 0]:.3g} .. {eig[b, -1]:.3g})")
            elif not estimate_finite[b]:
                refused[b] = f"non-finite estimate at {stamp:.3f} s"
            else:
                name = "pose" if not definite[0][b] else "twist"
                refused[b] = f"{name} covariance at {stamp:.3f} s is not symmetric positive definite"
        return {int(b): why for b, why in refused.items()}

    def step(self, m: Measurement) -> Estimate:
        """Fold in one measurement (a batch of one). A repeated stamp returns the current estimate
        unchanged; an older one raises :class:`StaleMeasurementError`; a bad one
        :class:`MeasurementError` (the state is untouched in every case). A dropped measurement
        is bridged: the next period is simply longer. A step whose outcome :meth:`check` refuses
        raises :class:`FilterStepError` and leaves the previous estimate in place."""
        self._one("step")
        return self.step_batch([m])[0]

    def step_batch(self, ms: Sequence[Measurement]) -> list[Estimate]:
        """Fold in one measurement of every run (``ms[b]`` run ``b``'s; one stamp for all), as
        :meth:`step` does for each: bad measurements raise MeasurementError naming the run; a
        step refused for any run is refused for all (the runs share their stamps), the
        FilterStepError naming the runs; in both cases every run is left as it was."""
        return self._guarded(self._step, self._checked(ms))

    def _checked(self, ms: Sequence[Measurement]) -> MeasurementBatch:
        """``ms`` as the batch of one measurement per run (MeasurementError otherwise)."""
        if len(ms) != self.batch:
            raise MeasurementError(f"{len(ms)} measurements for a batch of {self.batch} runs: one per run")
        return MeasurementBatch.of(ms)

    def _step(self, ms: MeasurementBatch) -> list[Estimate]:
        if self._last is None:
            self._last = ms
            if "rim_speed" in self._bias_index:
                self._start_rim_speed(ms)
                p = self.uncertainty.set_point_change_probability
                self._modes = [(self.states.copy(), self.covariances.copy()) for _ in range(2)]
                self._mode_prob = np.repeat([[1.0 - p, p]], self.batch, axis=0)
            self._estimates = [replace(e, stamp=ms.stamp, yaw_rate=float(r)) for e, r in zip(self._estimates, ms.yaw_rate)]
            return self._estimates
        previous = self._last
        dt = ms.stamp - previous.stamp
        if dt == 0.0:
            return self._estimates
        if dt < 0.0:
            raise StaleMeasurementError(f"measurement stamped {ms.stamp:.3f} s is older than the last one ({previous.stamp:.3f} s)")
        if "rim_speed" in self._bias_index:
            return self._step_modes(ms, previous, dt)
        return self._publish(ms, self._advance(ms, dt, self.velocity_priors(ms, previous, self.states[:, 3:]), self.fuses_gyro))

    def hold(self, m: Measurement) -> Estimate:
        """Fold in ``m`` (a batch of one) after a gap too long to bridge: the rates of ``m``
        describe its own sample period only, not the gap, so no model velocity is integrated.
        The pose is held with a velocity of zero mean and the largest the rover can have,
        ``v_max`` on u and v, and the gyro's noise on r, as white noise over the gap (position
        variance grows by about ``(v_max gap)^2``); the biases evolve as usual; a heading, where
        fused, corrects it. Raises like :meth:`step`; the next period starts at ``m``."""
        self._one("hold")
        ms = self._checked([m])
        if self._last is None or m.stamp <= self._last.stamp:
            return self.step(m)
        return self._guarded(self._hold, ms)[0]

    def _hold(self, ms: MeasurementBatch) -> list[Estimate]:
        dt = ms.stamp - self._last.stamp
        v_max, n_b = self.rover.v_max, len(self.biases)
        held = VelocityPrior(np.zeros((self.batch, 3)), np.repeat(np.diag([v_max**2, v_max**2, self.noise.gyro_sigma**2])[None], self.batch, axis=0),
                             np.zeros((self.batch, 3, n_b)), np.zeros((self.batch, 6)))
        estimates = self._publish(ms, self._advance(ms, dt, held, False))
        if "rim_speed" in self._bias_index:
            # After the gap the set point may be anything: the rim speed starts afresh from this
            # period's encoders (as at the first measurement) and both modes from the merged estimate.
            self._start_rim_speed(ms)
            self._modes = [(self.states.copy(), self.covariances.copy()) for _ in range(2)]
        return estimates

    def _advance(self, ms: MeasurementBatch, dt: float, prior: VelocityPrior, fuse_gyro: bool) -> _Twist:
        """Steps 1-4 of the filter (docs/localization.md) over ``dt`` with the velocity ``prior``,
        every run at once; returns the period's twist (the published estimates: :meth:`_publish`)."""
        self._refused.update(prior.refused)
        x, cov0 = self.states, self.covariances
        batch, n = x.shape
        # 1. Augment the state with the period's velocity w = mean + B (b - b_hat) + white.
        g = np.zeros((batch, 3, n))
        g[:, :, 3:] = prior.bias_jacobian
        z = np.concatenate([x, prior.mean], axis=1)
        p = np.empty((batch, n + 3, n + 3))
        p[:, :n, :n] = cov0
        gp = g @ cov0
        p[:, n:, :n] = gp
        p[:, :n, n:] = np.swapaxes(gp, 1, 2)
        p[:, n:, n:] = gp @ np.swapaxes(g, 1, 2) + self._noise_scale * prior.noise + np.diag(np.square(VELOCITY_FLOOR))
        # 2. The gyro measures the period's yaw rate: z_g = r + b_g + noise.
        if fuse_gyro:
            h = np.zeros(n + 3)
            h[n + 2] = 1.0
            if "gyro_bias" in self._bias_index:
                h[self._bias_index["gyro_bias"]] = 1.0
            z, p = _scalar_update(z, p, h, ms.yaw_rate - z @ h, self._noise_scale * self.noise.gyro_sigma**2, self.consider_states)
        # 3. Propagate the pose over the period (Eq. 11, trapezoidal rule) and the biases.
        u, v, r = z[:, n], z[:, n + 1], z[:, n + 2]
        psi0 = z[:, 2]
        psi1 = psi0 + r * dt
        c0, s0, c1, s1 = np.cos(psi0), np.sin(psi0), np.cos(psi1), np.sin(psi1)
        new = z[:, :n].copy()
        new[:, 0] += 0.5 * dt * (u * (c0 + c1) - v * (s0 + s1))
        new[:, 1] += 0.5 * dt * (u * (s0 + s1) + v * (c0 + c1))
        new[:, 2] = psi1
        f = np.zeros((batch, n, n + 3))
        f[:, :n, :n] = np.eye(n)
        f[:, 0, 2] = -0.5 * dt * (u * (s0 + s1) + v * (c0 + c1))
        f[:, 1, 2] = 0.5 * dt * (u * (c0 + c1) - v * (s0 + s1))
        f[:, 0, n:] = 0.5 * dt * np.stack([c0 + c1, -(s0 + s1), dt * (-u * s1 - v * c1)], axis=1)
        f[:, 1, n:] = 0.5 * dt * np.stack([s0 + s1, c0 + c1, dt * (u * c1 - v * s1)], axis=1)
        f[:, 2, n + 2] = dt
        q = np.zeros(n)
        for i, b in enumerate(self.biases):
            phi, var = b.transition(dt)
            f[:, 3 + i, 3 + i] = phi
            new[:, 3 + i] *= phi
            q[3 + i] = var
        for i, b in enumerate(self.biases):
            if b.frequency > 0.0:  # an oscillator's two states rotate by frequency * dt
                a, c, s = 3 + i, math.cos(b.frequency * dt), math.sin(b.frequency * dt)
                f[:, a:a + 2, a:a + 2] = [[c, s], [-s, c]]
                new[:, a], new[:, a + 1] = c * z[:, a] + s * z[:, a + 1], -s * z[:, a] + c * z[:, a + 1]
        cov = f @ p @ np.swapaxes(f, 1, 2) + np.diag(q)
        # 4. An absolute heading, only where one is configured and measured.
        headed = np.isfinite(ms.heading)
        if self.noise.heading_sigma is not None and headed.any():
            h = np.zeros(n)
            h[2] = 1.0
            turn = np.where(headed, ms.heading, new[:, 2]) - new[:, 2]
            innovation = np.arctan2(np.sin(turn), np.cos(turn))  # wrapped to (-pi, pi], as wrap_angle
            updated, updated_cov = _scalar_update(new, cov, h, innovation, self.noise.heading_sigma**2, self.consider_states)
            new, cov = np.where(headed[:, None], updated, new), np.where(headed[:, None, None], updated_cov, cov)
        self.states, self.covariances = new, _symmetric(cov)
        self._last = ms
        return _Twist(z[:, n:], _symmetric(p[:, n:, n:]), prior.slip)


@dataclass(frozen=True)
class _Twist:
    """A period's body velocity of every run: (u, v, r) (B, 3), its covariance (B, 3, 3), slip (B, 6)."""

    twist: np.ndarray
    covariance: np.ndarray
    slip: np.ndarray


def _as_batch(ms: MeasurementBatch | Sequence[Measurement]) -> MeasurementBatch:
    """``ms`` as a :class:`MeasurementBatch` (built, so validated, if it is not one)."""
    return ms if isinstance(ms, MeasurementBatch) else MeasurementBatch.of(ms)


def _per_run_uncertainty(uncertainty: ModelUncertainty | Sequence[ModelUncertainty] | None, batch: int) -> list[ModelUncertainty]:
    """Each of ``batch`` runs' :class:`ModelUncertainty` (one for all, or one per run differing
    in :data:`PER_RUN_UNCERTAINTY` only; ConfigError otherwise)."""
    if uncertainty is None or isinstance(uncertainty, ModelUncertainty):
        return [uncertainty or ModelUncertainty()] * batch
    runs = list(uncertainty)
    if len(runs) != batch:
        raise ConfigError(f"uncertainty: {len(runs)} given for a batch of {batch} runs; allowed: one for all, or one per run")
    for f in fields(ModelUncertainty):
        values = {getattr(u, f.name) for u in runs}
        if f.name not in PER_RUN_UNCERTAINTY and len(values) > 1:
            raise ConfigError(f"uncertainty.{f.name}: the runs of a batch share it, got {sorted(values, key=str)}; "
                              f"allowed to differ per run: {', '.join(PER_RUN_UNCERTAINTY)}")
    return runs


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Each run's outer product (B, n, n) of ``a`` and ``b`` (B, n)."""
    return a[:, :, None] * b[:, None, :]


def _symmetric(p: np.ndarray) -> np.ndarray:
    """``(P + P^T) / 2`` over the last two axes: every covariance the filters hold is exactly symmetric."""
    return 0.5 * (p + np.swapaxes(p, -1, -2))


def estimate_is_finite(estimate: Estimate) -> bool:
    """Whether every number of ``estimate`` is finite (so that it may be published)."""
    scalars = (estimate.stamp, estimate.x, estimate.y, estimate.psi, estimate.u, estimate.v, estimate.yaw_rate)
    return (
        all(math.isfinite(s) for s in scalars)
        and bool(np.all(np.isfinite(estimate.covariance)))
        and bool(np.all(np.isfinite(estimate.twist_covariance)))
        and bool(np.all(np.isfinite(estimate.slip)))
    )


def _copied(value: Any) -> Any:
    """A copy of a filter attribute deep enough to restore it: arrays copied, containers rebuilt;
    frozen values (measurements, estimates, priors, numbers) shared, never mutated."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, (list, tuple)):
        return type(value)(_copied(v) for v in value)
    if isinstance(value, dict):
        return {k: _copied(v) for k, v in value.items()}
    return value


def _scalar_update(x: np.ndarray, p: np.ndarray, h: np.ndarray, innovation, variance,
                   consider: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Kalman update with one scalar measurement ``h x + noise``, of one state ``x`` (N,) with
    covariance ``p`` (N, N) or of each run's (B, N) and (B, N, N) (``innovation``, ``variance``
    scalars or (B,); ``h`` (N,) the same row for all).

    Joseph's form ``P+ = (I - K h) P (I - K h)^T + K R K^T`` is the covariance of the posterior
    error ``(I - K h) e - K n`` for *any* gain: a congruence of a PSD matrix plus a PSD one, so
    it stays symmetric PSD where the short form ``(I - K h) P`` (exact only for the optimal
    gain, a difference of nearly equal terms) loses definiteness to round-off, and it stays
    exact where the ``consider`` states' gain rows are zeroed (Schmidt–Kalman). Returned
    symmetrised, so that every covariance the filters hold is exactly symmetric."""
    variance = np.asarray(variance, dtype=float)
    ph = p @ h
    gain = ph / (ph @ h + variance)[..., None]
    if consider:
        gain[..., list(consider)] = 0.0
    i_kh = np.eye(len(h)) - gain[..., :, None] * h
    p = i_kh @ p @ np.swapaxes(i_kh, -1, -2) + variance[..., None, None] * (gain[..., :, None] * gain[..., None, :])
    return x + gain * np.asarray(innovation, dtype=float)[..., None], _symmetric(p)


def _mean_rate_variance(noise: FilterNoise, rates: np.ndarray, wheel_radius: float) -> np.ndarray:
    """Relative variance (B,) of the mean of each run's six measured wheel rates (B, 6)
    (independent noise); 0 where they are all 0."""
    total = np.sum(np.abs(rates), axis=-1)
    sigma2 = np.sum(noise.wheel_rate_sigma(rates, wheel_radius) ** 2, axis=-1)
    return np.divide(sigma2, total**2, out=np.zeros_like(total), where=total > 0.0)


class DeadReckoning(PlanarKalmanFilter):
    """WO kinematic speed along the integrated gyro yaw rate: no slip (METHOD §7).

    ``(u, v) = (1 + b_speed) * kinematic_velocity``, ``r = z_gyro - b_gyro``; ``b_speed`` is
    the slip it does not model, never observed (its covariance is conservative by design)."""

    def _biases(self):
        return [Bias("speed_scale", self.uncertainty.unmodelled_slip), *super()._biases()]

    def velocity_priors(self, ms, previous, bias):
        rates, rel_var = self.period_wheel_rates(ms)
        kin = kinematic_velocity(self.rover, rates, ms.steer)
        scale = 1.0 + bias[:, 0]
        mean = np.stack([kin[:, 0] * scale, kin[:, 1] * scale, ms.yaw_rate], axis=1)
        jac = np.zeros((len(bias), 3, bias.shape[1]))
        jac[:, :2, 0] = kin[:, :2]
        self.rim_speed_column(jac, mean, (0, 1))
        if "gyro_bias" in self._bias_index:
            mean[:, 2] -= bias[:, self._bias_index["gyro_bias"] - 3]
            jac[:, 2, self._bias_index["gyro_bias"] - 3] = -1.0
        noise = np.zeros((len(bias), 3, 3))
        noise[:, :2, :2] = rel_var[:, None, None] * _outer(mean[:, :2], mean[:, :2])
        noise[:, 1, 1] += (self.uncertainty.unmodelled_slip * kin[:, 0]) ** 2  # the sideslip it does not model
        noise[:, 2, 2] = self.noise.gyro_sigma**2
        return VelocityPrior(mean, noise, jac, np.zeros((len(bias), 6)))


class SteeringOdometry(PlanarKalmanFilter):
    """WO speed with the yaw rate of the steering geometry, no slip and no gyro (the steering
    odometry of ros2_controllers): ``w = (1 + b_speed) kinematic_velocity``, the yaw rate further
    scaled by ``(1 + b_yaw)``."""

    def _biases(self):
        u = self.uncertainty
        return [Bias("speed_scale", u.unmodelled_slip), Bias("yaw_scale", u.steering_yaw_scale), *self._rate_biases()]

    def velocity_priors(self, ms, previous, bias):
        rates, rel_var = self.period_wheel_rates(ms)
        kin = kinematic_velocity(self.rover, rates, ms.steer)
        scale, yaw_scale = 1.0 + bias[:, 0], 1.0 + bias[:, 1]
        mean = kin * scale[:, None]
        mean[:, 2] *= yaw_scale
        jac = np.zeros((len(bias), 3, bias.shape[1]))
        jac[:, :, 0] = kin * np.stack([np.ones_like(yaw_scale), np.ones_like(yaw_scale), yaw_scale], axis=1)
        jac[:, 2, 1] = kin[:, 2] * scale
        self.rim_speed_column(jac, mean, (0, 1, 2))
        noise = rel_var[:, None, None] * _outer(mean, mean)
        noise[:, 1, 1] += (self.uncertainty.unmodelled_slip * kin[:, 0]) ** 2  # the sideslip it does not model
        return VelocityPrior(mean, noise, jac, np.zeros((len(bias), 6)))


SOIL_PARAMETERS = ("c", "phi", "rho")  # the soil error's components (METHOD §7 mis-models these)
FD_REL = 1e-4  # relative finite-difference step of the soil sensitivities
FD_VELOCITY = 1e-8  # [m/s, rad/s] finite-difference step of the balance Jacobian
FD_GRAVITY = 1e-4  # [m/s^2] finite-difference step in the vertical gravity (the wheel loads)
# The force evaluations of a velocity prior, per run, as rows of one batch: the balance nudged in
# u, v, r, the gravity nudged in z, and the balance on each nudged soil (the balance itself is
# the solver's last evaluation).
_NUDGED_W, _NUDGED_GZ, _NUDGED_SOIL = (0, 1, 2), 3, (4, 5, 6)
_PRIOR_POINTS = 7


class SlipCorrectedOdometry(PlanarKalmanFilter):
    """Model-based slip correction (paper §4, METHOD §7).

    For each period the rover model on ``assumed_soil`` balances the forces (quasi-static form
    of Eqs. 10–11: ``du/dt = dv/dt = dr/dt = 0``) for the measured wheel rates and steering
    under the gravity the accelerometer reads (minus the specific force, mean of the period's
    two ends, corrected by the tilt-bias estimate). That balance is the velocity prior
    ``w = (u, v, r)``; the gyro's yaw rate is fused with its ``r``. Its sensitivities to the
    wheel-rate scale, the tilt and the soil parameters come from the implicit function theorem,
    ``dw/dp = -A^-1 dF/dp`` with ``A = dF/dw`` at the balance. ``fuse_gyro=False`` leaves the
    gyro out (the yaw rate is the model's alone).

    ``assumed_soil``: one soil (a batch of one), or one per run (a batch of that many: each run
    assumes its own soil, as the noise seeds of a study draw their soil errors); every run's
    balances and sensitivities of a period are one kernel call.
    """

    def __init__(
        self,
        rover: Rover,
        assumed_soil: Soil | Sequence[Soil],
        initial_pose: tuple[float, float, float] | np.ndarray,
        *,
        contact_options: ContactOptions | None = None,
        noise: FilterNoise | None = None,
        uncertainty: ModelUncertainty | Sequence[ModelUncertainty] | None = None,
        fuse_gyro: bool = True,
    ) -> None:
        soils = [assumed_soil] if isinstance(assumed_soil, Soil) else list(assumed_soil)
        if not soils:
            raise ConfigError("assumed_soil: no soil given; allowed: one Soil, or one per run of the batch")
        self.fuses_gyro = bool(fuse_gyro)
        self.models = [RoverModel(rover, soil, contact_options) for soil in soils]
        self.model = self.models[0]
        self.solvers = [QuasiStaticSolver(model) for model in self.models]
        self.solver = self.solvers[0]
        # Per run: its model, then the same model with one soil parameter nudged (the soil-error
        # sensitivities), rows 4 b .. 4 b + 3 of one batch of models.
        self._prior_models = [
            m for soil, model in zip(soils, self.models) for m in (model, *(
                RoverModel(rover, replace(soil, **{k: getattr(soil, k) * (1.0 + FD_REL)}), contact_options) for k in SOIL_PARAMETERS))
        ]
        super().__init__(rover, initial_pose, noise=noise, uncertainty=uncertainty, batch=len(soils))

    def _biases(self):
        n, u = self.noise, self.uncertainty
        soil = [Bias(f"soil_{k}", u.soil_error_tolerance) for k in SOIL_PARAMETERS]
        if n.tilt_drift_model == "oscillator":
            sigma, omega = n.tilt_drift_sigma / math.sqrt(2.0), 1.0 / n.tilt_drift_time  # A / 2, 2 pi / period
            tilt = [Bias(f"tilt_{axis}{part}", sigma, frequency=omega if part == "" else 0.0)
                    for axis in ("x", "y") for part in ("", "_quadrature")]
        elif n.tilt_drift_model == "gauss_markov":
            tilt = [Bias(f"tilt_{axis}", n.tilt_drift_sigma, n.tilt_drift_time) for axis in ("roll", "pitch")]
        else:
            raise ConfigError(f"tilt_drift_model {n.tilt_drift_model!r}: allowed values are gauss_markov, oscillator")
        return [*soil, *tilt, *super()._biases()]

    def _run_bias_sigmas(self) -> np.ndarray:
        sigmas = super()._run_bias_sigmas()
        for k in SOIL_PARAMETERS:  # each run its own tolerance
            sigmas[:, self._bias_index[f"soil_{k}"] - 3] = self._run_uncertainty["soil_error_tolerance"]
        return sigmas

    def _keep_runs(self, keep: list[int]) -> None:
        self.models, self.solvers = [self.models[b] for b in keep], [self.solvers[b] for b in keep]
        self.model, self.solver = self.models[0], self.solvers[0]
        self._prior_models = [self._prior_models[4 * b + j] for b in keep for j in range(4)]

    def reset(self) -> None:
        super().reset()
        for solver in self.solvers:
            solver.reset()

    def _solvers(self):
        return self.solvers

    def model_wheel_rates(self, ms: MeasurementBatch | Sequence[Measurement]) -> np.ndarray:
        """The wheel rates (B, 6) each run's model is driven with: the noisy encoder rates
        projected onto what the vehicle model drives (``paper``: one rate, their mean, Eq. 13),
        so that the noise does not make the model's wheels fight (which would bias the predicted
        speed low); scaled to the commanded rate where one is fused (:meth:`period_wheel_rates`)."""
        return self._model_rates(_as_batch(ms))[0]

    def _model_rates(self, ms: MeasurementBatch) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`model_wheel_rates` and the relative variance (B,) of their scale (:meth:`period_wheel_rates`)."""
        rates, rate_var = self.period_wheel_rates(ms)
        return rigid_wheel_rates(self.rover, rates, ms.steer, self.model.vehicle_model), rate_var

    def velocity_priors(self, ms, previous, bias):
        batch = len(bias)
        rates, rate_var = self._model_rates(ms)
        steer = ms.steer
        # Gravity: the mean of the period's two ends, rotated back by the tilt-bias estimate.
        measured = -0.5 * (previous.specific_force + ms.specific_force)
        tilt_axes = _tilt_axes(measured)  # (B, 3, 2): d gravity / d (roll, pitch) error
        i_tilt, to_body = self.tilt_states()
        body_tilt = np.einsum("bij,bj->bi", to_body, bias[:, i_tilt])
        gravity = measured - np.einsum("bij,bj->bi", tilt_axes, body_tilt)
        states = solve_batch(self.solvers, rates, steer, gravity)
        # No velocity model for a run whose balance did not converge: its step is refused, not guessed.
        refused = {b: f"the force balance (Eqs. 10-11) did not converge at {ms.stamp:.3f} s (residual "
                      f"{s.residual:.3g} m/s^2, mean wheel rate {np.mean(rates[b]):.6g} rad/s)"
                   for b, s in enumerate(states) if not s.converged}
        w0 = np.array([[s.u, s.v, s.r] for s in states])
        # Every run's force evaluations of the sensitivities: one batch (rows _PRIOR_POINTS per run).
        points = np.repeat(w0[:, None, :], _PRIOR_POINTS, axis=1)
        points[:, _NUDGED_W, :] += FD_VELOCITY * np.eye(3)
        grav = np.repeat(gravity[:, None, :], _PRIOR_POINTS, axis=1)
        grav[:, _NUDGED_GZ, 2] += FD_GRAVITY
        which = 4 * np.arange(batch)[:, None] + np.array([0, 0, 0, 0, 1, 2, 3])
        acc = batch_accelerations(self._prior_models, which.ravel(), *points.reshape(-1, 3).T,
                                  np.repeat(rates, _PRIOR_POINTS, axis=0), np.repeat(steer, _PRIOR_POINTS, axis=0),
                                  grav.reshape(-1, 3))[0].reshape(batch, _PRIOR_POINTS, 3)
        f0 = np.array([s.accelerations for s in states])  # bit for bit the model's forces at w0 (one kernel, one model)
        a = np.swapaxes(acc[:, _NUDGED_W] - f0[:, None], 1, 2) / FD_VELOCITY  # (B, 3, 3): dF/dw, column k per w_k
        # dF/dp columns: tilt roll, tilt pitch, soil c, phi, rho. Gravity enters du/dt and dv/dt
        # as g_x and g_y themselves (Eq. 10) and the forces through the loads, W = -m g_z / 6.
        dfdp = np.zeros((batch, 3, 5))
        dfdg_z = (acc[:, _NUDGED_GZ] - f0) / FD_GRAVITY
        for k in range(2):
            dfdp[:, :2, k] = -tilt_axes[:, :2, k]
            dfdp[:, :, k] -= dfdg_z * tilt_axes[:, 2, k, None]
        dfdp[:, :, 2:] = np.swapaxes(acc[:, _NUDGED_SOIL] - f0[:, None], 1, 2) / FD_REL
        a_inverse = inverses(a)  # NaN where A is singular
        sens = np.nan_to_num(-a_inverse @ dfdp, nan=0.0)  # (B, 3, 5): dw/dp by the implicit function theorem; 0 where A is singular
        for solver, inverse, state in zip(self.solvers, a_inverse, states):
            if state.converged:  # the next period's chord: A at this balance
                solver.keep_inverse_jacobian(inverse)
        # The forces depend on slip and sideslip only (ratios of speeds), so the balance is
        # homogeneous of degree one in the wheel rates: dw/d(rate scale) = w.
        rate_sens = w0
        jac = np.zeros((batch, 3, bias.shape[1]))
        i_soil = [self._bias_index[f"soil_{k}"] - 3 for k in SOIL_PARAMETERS]
        jac[:, :, i_soil] = sens[:, :, 2:]
        jac[:, :, i_tilt] = sens[:, :, :2] @ to_body
        mean = w0 + np.einsum("bij,bj->bi", sens[:, :, 2:], bias[:, i_soil])  # first order in the soil-error estimate
        self.rim_speed_column(jac, mean, (0, 1, 2))
        tilt_white = 0.5 * self.noise.tilt_sigma**2  # the mean of two independent samples
        noise = rate_var[:, None, None] * _outer(rate_sens, rate_sens) + tilt_white * sens[:, :, :2] @ np.swapaxes(sens[:, :, :2], 1, 2)
        return VelocityPrior(mean, noise, jac, np.array([s.slip for s in states]), refused)


def _slope_error_to_body(psi: np.ndarray) -> np.ndarray:
    """(..., 2, 2): body (roll, pitch) errors per radian of a slope error rising towards world +X
    and +Y (columns) at headings ``psi`` (...,): the first-order change of :func:`gravity_in_body`
    (a slope ``e`` rising towards +Y adds ``-g e (sin psi, cos psi)`` to the body's ``g_x, g_y``)
    matched against :func:`_tilt_axes`' ``(-g pitch, g roll)``."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([np.stack([s, -c], axis=-1), np.stack([c, s], axis=-1)], axis=-2)


def _tilt_axes(gravity: np.ndarray) -> np.ndarray:
    """(..., 3, 2): the change of body-frame gravity vectors (..., 3) per radian of roll and of
    pitch error (small rotations about body x and y: ``e_x x g``, ``e_y x g``)."""
    gx, gy, gz = gravity[..., 0], gravity[..., 1], gravity[..., 2]
    zero = np.zeros_like(gx)
    return np.stack([np.stack([zero, gz], axis=-1), np.stack([-gz, zero], axis=-1), np.stack([gy, -gx], axis=-1)], axis=-2)


# -- the node's filter parameters ----------------------------------------------------------------

FILTER_PARAMETERS: tuple[tuple[str, object, float | None, float | None, str], ...] = (
    ("fuse_imu_yaw_rate", True, None, None, "slip correction: fuse the IMU's angular_velocity.z with the model's yaw rate (dead reckoning always integrates it)"),
    ("fuse_imu_orientation", False, None, None, "fuse the yaw of the IMU's orientation as an absolute heading (only messages whose orientation_covariance[0] is not -1); off: no heading can influence the estimates"),
    ("heading_sigma_deg", 0.1, 1e-4, 90.0, "sigma of that absolute heading [deg], when fuse_imu_orientation is true"),
    ("gyro_sigma_degps", 0.013, 1e-6, 10.0, "white noise of the gyro's period-mean yaw rate [deg/s] (METHOD §7)"),
    ("wheel_rim_sigma_mps", 0.0025, 0.0, 1.0, "each wheel's rate noise as rim speed [m/s] at 0.0779 rad/s, proportional to the rate (METHOD §7)"),
    ("tilt_noise_deg", 0.1, 0.0, 10.0, "white noise of the tilt the accelerometer sees [deg] per axis (METHOD §7)"),
    ("tilt_drift_deg", 0.1, 1e-6, 10.0, "amplitude of the accelerometer tilt's slow drift [deg]: a slope error oscillating in an unknown world-fixed direction (FilterNoise's oscillator: two states per world axis)"),
    ("tilt_drift_period_h", 6.0, 1e-3, 1e3, "period of that oscillation [h]"),
    ("soil_error_tolerance", 0.1, 1e-6, 0.9, "slip correction: the soil error it tolerates, 1-sigma relative, per parameter c, phi, rho (constant bias states)"),
    ("rim_speed_state", True, None, None, "estimate the commanded rim speed as a state (a two-mode IMM: the set point held or changing); off: each period's encoder rates as measured"),
    ("set_point_change_probability", ModelUncertainty.set_point_change_probability, 0.0, 1.0, "prior probability per period that the guidance starts changing the speed set point (rim_speed_state)"),
    ("set_point_settle_probability", ModelUncertainty.set_point_settle_probability, 1e-6, 1.0, "prior probability per period that a changing set point settles (rim_speed_state)"),
    ("set_point_rate_mps2", ModelUncertainty.set_point_rate, 0.0, 1.0, "the guidance's largest rate of change of the speed set point [m/s^2] (rim_speed_state): a proportional approach's Vd^2 / radius, (40 m/h)^2 / 20 m by default"),
    ("gyro_bias_state", False, None, None, "estimate a gyro bias state (constant prior plus random walk)"),
    ("gyro_bias_sigma_degph", 5.0, 1e-6, 1e4, "prior sigma of the gyro bias [deg/h], when gyro_bias_state is true"),
    ("gyro_bias_walk_degph_rth", 1.0, 0.0, 1e4, "random walk of the gyro bias [deg/h per sqrt(h)], when gyro_bias_state is true"),
)
"""``(name, default, low, high, description)`` of the ``slip_estimator`` parameters that set the
filters' assumed noise and what the IMU contributes (``low``/``high`` None: a bool)."""


def filter_options(params: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments ``noise`` and ``uncertainty`` of the estimators (and ``fuse_gyro`` of
    :class:`SlipCorrectedOdometry`) from :data:`FILTER_PARAMETERS` values (missing ones: defaults)."""
    p = {name: params.get(name, default) for name, default, *_ in FILTER_PARAMETERS}
    deg, degph = math.radians(1.0), math.radians(1.0) / 3600.0
    noise = FilterNoise(
        wheel_rim_sigma=float(p["wheel_rim_sigma_mps"]),
        gyro_sigma=float(p["gyro_sigma_degps"]) * deg,
        tilt_sigma=float(p["tilt_noise_deg"]) * deg,
        tilt_drift_sigma=float(p["tilt_drift_deg"]) * deg / math.sqrt(2.0),
        tilt_drift_time=float(p["tilt_drift_period_h"]) * 3600.0 / (2.0 * math.pi),
        heading_sigma=float(p["heading_sigma_deg"]) * deg if p["fuse_imu_orientation"] else None,
        gyro_bias_sigma=float(p["gyro_bias_sigma_degph"]) * degph if p["gyro_bias_state"] else None,
        gyro_bias_walk=float(p["gyro_bias_walk_degph_rth"]) * degph / math.sqrt(3600.0),
    )
    uncertainty = ModelUncertainty(
        soil_error_tolerance=float(p["soil_error_tolerance"]),
        set_point_change_probability=float(p["set_point_change_probability"]) if p["rim_speed_state"] else None,
        set_point_settle_probability=float(p["set_point_settle_probability"]),
        set_point_rate=float(p["set_point_rate_mps2"]),
    )
    return {"noise": noise, "uncertainty": uncertainty, "fuse_gyro": bool(p["fuse_imu_yaw_rate"])}
