"""Pure conversions between ROS messages and the estimator core (no rclpy).

Topic contract (all SI, ENU, REP 103):

* ``sensor_msgs/JointState`` on ``joint_states``: twelve joints, in any order, each exactly once:

  - drive joints ``wheel_1L_drive`` ... ``wheel_3R_drive``: ``position`` = wheel angle [rad],
    ``velocity`` = the mean rate over the sample period that the stamp closes [rad/s];
  - steering joints ``wheel_1L_steer`` ... ``wheel_3R_steer``: ``position`` = steering angle
    over the period [rad], ``velocity`` = 0.

  ``position`` and ``velocity`` must have one entry per name; ``effort`` is empty or has one
  entry per name (and is ignored).
* ``sensor_msgs/Imu`` on ``imu/data``: ``orientation`` (its ZYX yaw is the heading from +X/east,
  counter-clockwise; must be a unit quaternion), ``angular_velocity.z`` = yaw rate averaged
  over the period [rad/s], ``linear_acceleration`` = specific force in the body frame at the
  stamp [m/s^2] (at rest: +g along body z). A covariance whose first element is -1 (REP 145:
  "not provided") makes the message unusable for that field.

The stamps of the two messages of one sample are equal: sample ``k`` stamped ``t_k`` closes the
period ``(t_{k-1}, t_k]`` (see :mod:`rover_slip_loc.estimators`).

Every rejection raises :class:`InputError` (a :class:`MeasurementError`) whose message names
the field and whose ``reason`` is a short key for counting (see :data:`REASONS`).
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.config import WHEEL_NAMES
from rover_slip_loc.errors import MeasurementError
from rover_slip_loc.estimators import Estimate, Measurement

DRIVE_JOINTS = tuple(f"wheel_{w}_drive" for w in WHEEL_NAMES)
STEER_JOINTS = tuple(f"wheel_{w}_steer" for w in WHEEL_NAMES)
ALL_JOINTS = DRIVE_JOINTS + STEER_JOINTS

UNOBSERVED_VARIANCE = 1e-6
"""Variance [m^2, rad^2] put on the pose's z, roll and pitch (and twist's z, roll, pitch
rates): the planar estimate does not observe them, and a small non-zero value keeps
consumers that invert the covariance (e.g. robot_localization) well-conditioned."""

QUATERNION_NORM_TOLERANCE = 1e-3
"""An IMU orientation whose norm differs from 1 by more than this is rejected."""

REASONS = (
    "non_finite",
    "unequal_lengths",
    "missing_joint",
    "unknown_joint",
    "duplicate_joint",
    "bad_orientation",
    "covariance_not_provided",
    "stamp_mismatch",
    "invalid_measurement",
)
"""The ``reason`` keys of :class:`InputError` raised here (the stream of
:mod:`rover_slip_loc.measurement_stream` adds its own)."""


class InputError(MeasurementError):
    """A message cannot be used; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


# -- time ----------------------------------------------------------------------------------------


def seconds_from_time(stamp: Time) -> float:
    """A ``builtin_interfaces/Time`` as seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def stamp_key(msg: Any) -> tuple[int, int]:
    """``(sec, nanosec)`` of a message's header stamp: exact, for matching stamps."""
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


def time_from_seconds(seconds: float) -> Time:
    """Seconds (finite, >= 0) as a ``builtin_interfaces/Time`` (rounded to the nanosecond)."""
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f"stamp {seconds!r} s: must be finite and >= 0")
    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


# -- angles --------------------------------------------------------------------------------------


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> Quaternion:
    """The ZYX (yaw, then pitch, then roll) rotation as a quaternion."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return Quaternion(
        x=sr * cp * cy - cr * sp * sy,
        y=cr * sp * cy + sr * cp * sy,
        z=cr * cp * sy - sr * sp * cy,
        w=cr * cp * cy + sr * sp * sy,
    )


def yaw_from_quaternion(q: Quaternion) -> float:
    """The ZYX yaw [rad] in (-pi, pi] of a unit quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def tilt_from_specific_force(specific_force: Sequence[float]) -> tuple[float, float]:
    """(roll, pitch) [rad] of the body from the accelerometer's specific force at rest."""
    fx, fy, fz = (float(f) for f in specific_force)
    return math.atan2(fy, fz), math.atan2(-fx, math.hypot(fy, fz))


# -- messages -> core ----------------------------------------------------------------------------


def _finite(where: str, values: Sequence[float]) -> None:
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        bad = [i for i, v in enumerate(array) if not math.isfinite(v)]
        raise InputError(f"{where} holds non-finite values at index {bad}: {array.tolist()}", "non_finite")


def wheel_inputs_from_joint_state(msg: JointState) -> tuple[float, np.ndarray, np.ndarray]:
    """``(stamp [s], wheel_rates (6,), steer (6,))`` in :data:`WHEEL_NAMES` order.

    Raises :class:`InputError` for unequal array lengths, duplicate, unknown or missing joint
    names, and non-finite values of the joints used."""
    names = list(msg.name)
    n = len(names)
    for field in ("position", "velocity"):
        if len(getattr(msg, field)) != n:
            raise InputError(
                f"joint_states: {len(getattr(msg, field))} {field} values for {n} names", "unequal_lengths"
            )
    if len(msg.effort) not in (0, n):
        raise InputError(f"joint_states: {len(msg.effort)} effort values for {n} names (must be 0 or {n})", "unequal_lengths")
    duplicates = sorted(name for name, k in Counter(names).items() if k > 1)
    if duplicates:
        raise InputError(f"joint_states: joint(s) named more than once: {', '.join(duplicates)}", "duplicate_joint")
    unknown = [name for name in names if name not in ALL_JOINTS]
    if unknown:
        raise InputError(
            f"joint_states: unknown joint(s) {', '.join(repr(u) for u in unknown)}; expected exactly {', '.join(ALL_JOINTS)}",
            "unknown_joint",
        )
    missing = [name for name in ALL_JOINTS if name not in names]
    if missing:
        raise InputError(f"joint_states: missing joint(s) {', '.join(missing)}", "missing_joint")
    index = {name: i for i, name in enumerate(names)}
    rates = np.array([msg.velocity[index[j]] for j in DRIVE_JOINTS], dtype=float)
    steer = np.array([msg.position[index[j]] for j in STEER_JOINTS], dtype=float)
    stamp = seconds_from_time(msg.header.stamp)
    _finite("joint_states drive velocity (" + ", ".join(DRIVE_JOINTS) + ")", rates)
    _finite("joint_states steer position (" + ", ".join(STEER_JOINTS) + ")", steer)
    return stamp, rates, steer


def imu_inputs_from_imu(msg: Imu) -> tuple[float, float, float, np.ndarray]:
    """``(stamp [s], yaw_rate [rad/s], heading [rad], specific_force (3,))`` of an IMU message.

    Raises :class:`InputError` for non-finite values, a non-unit orientation and fields whose
    covariance says "not provided"."""
    q = msg.orientation
    for field, cov in (
        ("orientation", msg.orientation_covariance),
        ("angular_velocity", msg.angular_velocity_covariance),
        ("linear_acceleration", msg.linear_acceleration_covariance),
    ):
        if len(cov) and cov[0] == -1.0:
            raise InputError(f"imu/data: {field}_covariance[0] = -1: the {field} is not provided", "covariance_not_provided")
    quat = (q.x, q.y, q.z, q.w)
    _finite("imu/data orientation (x, y, z, w)", quat)
    _finite("imu/data angular_velocity.z", [msg.angular_velocity.z])
    a = msg.linear_acceleration
    force = np.array([a.x, a.y, a.z], dtype=float)
    _finite("imu/data linear_acceleration", force)
    norm = math.sqrt(sum(c * c for c in quat))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InputError(
            f"imu/data orientation has norm {norm:.6g}; a unit quaternion is required (tolerance {QUATERNION_NORM_TOLERANCE:g})",
            "bad_orientation",
        )
    unit = Quaternion(x=q.x / norm, y=q.y / norm, z=q.z / norm, w=q.w / norm)
    return seconds_from_time(msg.header.stamp), float(msg.angular_velocity.z), yaw_from_quaternion(unit), force


def measurement_from_messages(joint_state: JointState, imu: Imu) -> Measurement:
    """The :class:`Measurement` of one sample from its wheel and IMU messages (equal stamps).

    Raises :class:`InputError` (a :class:`MeasurementError`) naming what is wrong."""
    wheel = wheel_inputs_from_joint_state(joint_state)
    inertial = imu_inputs_from_imu(imu)
    if stamp_key(joint_state) != stamp_key(imu):
        raise InputError(f"joint_states stamped {wheel[0]:.9f} s but imu/data {inertial[0]:.9f} s: a sample needs equal stamps", "stamp_mismatch")
    return measurement_from_inputs(wheel, inertial)


def measurement_from_inputs(
    wheel: tuple[float, np.ndarray, np.ndarray], inertial: tuple[float, float, float, np.ndarray]
) -> Measurement:
    """The :class:`Measurement` of the checked inputs of one sample, as
    :func:`wheel_inputs_from_joint_state` and :func:`imu_inputs_from_imu` return them (the
    caller has matched their stamps; the wheel stamp is used).

    Raises :class:`InputError` (``invalid_measurement``) if the measurement is not valid."""
    (stamp, rates, steer), (_, yaw_rate, heading, force) = wheel, inertial
    m = Measurement(stamp=stamp, wheel_rates=rates, steer=steer, yaw_rate=yaw_rate, heading=heading, specific_force=force)
    try:
        m.validate()
    except MeasurementError as exc:
        raise InputError(str(exc), "invalid_measurement") from exc
    return m


# -- core -> messages ----------------------------------------------------------------------------


def estimate_is_finite(estimate: Estimate) -> bool:
    """Whether every number of ``estimate`` is finite (so that it may be published)."""
    scalars = (estimate.stamp, estimate.x, estimate.y, estimate.psi, estimate.u, estimate.v, estimate.yaw_rate)
    return (
        all(math.isfinite(s) for s in scalars)
        and bool(np.all(np.isfinite(estimate.covariance)))
        and bool(np.all(np.isfinite(estimate.slip)))
    )


def default_twist_variances(estimate: Estimate) -> tuple[float, float, float]:
    """(u, v, yaw rate) variances used when the caller gives none: a sigma of 10 % of the speed
    plus a floor of 1e-4 m/s on u and v, and the IMU yaw-rate sigma of METHOD §7 (0.013 deg/s)."""
    speed = math.hypot(estimate.u, estimate.v)
    var_speed = (0.1 * speed) ** 2 + 1e-4**2
    return var_speed, var_speed, math.radians(0.013) ** 2


def odometry_from_estimate(
    estimate: Estimate,
    stamp: Time | None = None,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
    *,
    twist_variances: tuple[float, float, float] | None = None,
) -> Odometry:
    """``nav_msgs/Odometry`` of an estimate: pose in ``frame_id``, twist (u, v, yaw rate) in
    ``child_frame_id``. The 6x6 pose covariance (x, y, z, roll, pitch, yaw) carries the 3x3
    (x, y, yaw) covariance and :data:`UNOBSERVED_VARIANCE` on z, roll, pitch; the twist
    covariance ``twist_variances`` (default :func:`default_twist_variances`) on u, v, yaw rate.

    Raises ValueError for a non-finite estimate (never publish NaN)."""
    if not estimate_is_finite(estimate):
        raise ValueError(f"estimate at {estimate.stamp!r} s holds non-finite values; not converted")
    msg = Odometry()
    msg.header.stamp = stamp if stamp is not None else time_from_seconds(estimate.stamp)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(estimate.x)
    msg.pose.pose.position.y = float(estimate.y)
    msg.pose.pose.orientation = quaternion_from_euler(0.0, 0.0, float(estimate.psi))
    pose_cov = np.zeros((6, 6))
    idx = [0, 1, 5]
    pose_cov[np.ix_(idx, idx)] = np.asarray(estimate.covariance, dtype=float)
    for i in (2, 3, 4):
        pose_cov[i, i] = UNOBSERVED_VARIANCE
    msg.pose.covariance = [float(c) for c in pose_cov.ravel()]
    msg.twist.twist.linear.x = float(estimate.u)
    msg.twist.twist.linear.y = float(estimate.v)
    msg.twist.twist.angular.z = float(estimate.yaw_rate)
    var_u, var_v, var_r = twist_variances if twist_variances is not None else default_twist_variances(estimate)
    twist_cov = np.diag([var_u, var_v, UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE, var_r])
    msg.twist.covariance = [float(c) for c in twist_cov.ravel()]
    return msg


def slip_message(estimate: Estimate, stamp: Time | None = None) -> JointState:
    """Per-wheel slip on ``wheel_slip``: a ``sensor_msgs/JointState`` with the drive joint names,
    ``effort`` = estimated longitudinal slip [-] (1 = spinning in place), position and velocity
    empty."""
    msg = JointState()
    msg.header.stamp = stamp if stamp is not None else time_from_seconds(estimate.stamp)
    msg.name = list(DRIVE_JOINTS)
    msg.effort = [float(s) for s in np.asarray(estimate.slip, dtype=float)]
    return msg


def joint_state_from_measurement(
    m: Measurement, wheel_angles: Sequence[float] | None = None, stamp: Time | None = None
) -> JointState:
    """The ``joint_states`` message of a measurement: drive joints (angle ``wheel_angles``,
    default 0, and rate), then steering joints (angle, zero velocity)."""
    angles = np.zeros(6) if wheel_angles is None else np.asarray(wheel_angles, dtype=float)
    if angles.shape != (6,):
        raise ValueError(f"wheel_angles has shape {angles.shape}; expected (6,)")
    msg = JointState()
    msg.header.stamp = stamp if stamp is not None else time_from_seconds(m.stamp)
    msg.name = list(ALL_JOINTS)
    msg.position = [float(a) for a in angles] + [float(s) for s in m.steer]
    msg.velocity = [float(r) for r in m.wheel_rates] + [0.0] * 6
    return msg


def imu_from_measurement(
    m: Measurement,
    stamp: Time | None = None,
    frame_id: str = "base_link",
    *,
    orientation_covariance: Sequence[float] | None = None,
    angular_velocity_covariance: Sequence[float] | None = None,
    linear_acceleration_covariance: Sequence[float] | None = None,
) -> Imu:
    """The ``imu/data`` message of a measurement: orientation from the heading (yaw) and the
    tilt the specific force shows (roll, pitch), yaw rate on ``angular_velocity.z`` (x, y = 0),
    specific force on ``linear_acceleration``. Covariances (9 values, row-major) default to
    zeros ("unknown", REP 145)."""
    msg = Imu()
    msg.header.stamp = stamp if stamp is not None else time_from_seconds(m.stamp)
    msg.header.frame_id = frame_id
    roll, pitch = tilt_from_specific_force(m.specific_force)
    msg.orientation = quaternion_from_euler(roll, pitch, float(m.heading))
    msg.angular_velocity.z = float(m.yaw_rate)
    fx, fy, fz = (float(f) for f in m.specific_force)
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = fx, fy, fz
    for field, cov in (
        ("orientation_covariance", orientation_covariance),
        ("angular_velocity_covariance", angular_velocity_covariance),
        ("linear_acceleration_covariance", linear_acceleration_covariance),
    ):
        values = [0.0] * 9 if cov is None else [float(c) for c in cov]
        if len(values) != 9:
            raise ValueError(f"{field} has {len(values)} values; expected 9")
        setattr(msg, field, values)
    return msg
