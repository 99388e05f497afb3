"""The estimator's message contract, read by attribute: ROS messages, rosbags messages and test
doubles all work, and nothing here imports rclpy or a message package.

Topic contract (all SI, ENU, REP 103):

* ``JointState`` on ``joint_states``: the twelve configured joints (the node's
  ``drive_joints`` and ``steer_joints``, default :data:`DRIVE_JOINTS`, :data:`STEER_JOINTS`),
  in any order, each exactly once; other joints (a mast, a passive bogie: what ros2_control's
  joint_state_broadcaster publishes besides) are not read:

  - drive joints (default ``wheel_1L_drive`` ... ``wheel_3R_drive``): ``position`` = the
    wheel's cumulative (unwrapped) angle [rad], ``velocity`` = its rate [rad/s] (read only for
    a joint without a position: NaN or an empty ``position``, as joint_state_broadcaster
    publishes a joint without that interface);
  - steering joints (default ``wheel_1L_steer`` ... ``wheel_3R_steer``): ``position`` =
    steering angle [rad].

  ``position``, ``velocity`` and ``effort`` are each empty or one entry per name; ``effort`` is empty (no torque
  sensor) or has one entry per name: then the drive joints' entries are the wheels' drive
  torques [N m], positive in the joint's positive rotation (the sign of the velocity when
  driving forwards), and must be finite; the steering joints' entries are ignored (NaN there,
  as ros2_control publishes a joint without that interface, is fine).
* ``Imu`` on ``imu/data``, ``header.frame_id`` the node's ``imu_frame`` (any if that is
  empty; else ``wrong_frame``): ``orientation`` (its ZYX yaw is the heading from +X/east,
  counter-clockwise; must be a unit quaternion), ``angular_velocity.z`` = yaw rate [rad/s],
  ``linear_acceleration`` = specific force [m/s^2] (at rest: +g along body z). An IMU mounted rotated (``imu_rotation_rpy_deg``,
  :func:`imu_rotation`) gives these in its own frame: they are rotated into base_link first
  (the yaw rate is then the z component of the rotated angular velocity, all of whose
  components that rotation mixes in must be finite). A covariance whose first element is -1 (REP 145:
  "not provided"): for the orientation, the message carries no heading (the paper's rover has
  no heading sensor; the yaw rate and specific force are still used); for the yaw rate or the
  specific force, the message is unusable.

Each message is one sample of its topic at its stamp, at any rate, with its own stamps:
:mod:`rover_slip_loc.estimation.periods` integrates them into the estimator's periods. The
simulator's 60 s contract is the case of one message of each topic per period, both stamped at
its end ``t_k``, carrying its means: the velocities are the period's mean rates, the positions
their integral (:func:`contract_wheel_angles`).

Every rejection raises :class:`InputError` (a :class:`MeasurementError`) whose message names
the field and whose ``reason`` is a short key for counting (see :data:`REASONS`).
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

from rover_slip_loc.errors import InputError, MeasurementError
from rover_slip_loc.estimation.estimators import Measurement, estimate_is_finite  # noqa: F401 - estimate_is_finite re-exported for the message builders
from rover_slip_loc.physics.config import WHEEL_NAMES

DRIVE_JOINTS = tuple(f"wheel_{w}_drive" for w in WHEEL_NAMES)


STEER_JOINTS = tuple(f"wheel_{w}_steer" for w in WHEEL_NAMES)


ALL_JOINTS = DRIVE_JOINTS + STEER_JOINTS


QUATERNION_NORM_TOLERANCE = 1e-3
"""An IMU orientation whose norm differs from 1 by more than this is rejected."""


REASONS = (
    "non_finite",
    "unequal_lengths",
    "missing_joint",
    "duplicate_joint",
    "bad_orientation",
    "covariance_not_provided",
    "stamp_mismatch",
    "invalid_measurement",
    "missing_value",
    "wrong_frame",
)
"""The ``reason`` keys of :class:`InputError` raised here (the stream of
:mod:`rover_slip_loc.estimation.measurement_stream` adds its own)."""


def seconds_from_time(stamp: Any) -> float:
    """A ``builtin_interfaces/Time`` as seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def stamp_key(msg: Any) -> tuple[int, int]:
    """``(sec, nanosec)`` of a message's header stamp: exact, for matching stamps."""
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


def seconds_from_key(key: tuple[int, int]) -> float:
    """A ``(sec, nanosec)`` stamp as seconds, as the node computes it."""
    return float(key[0]) + 1e-9 * float(key[1])


def key_from_seconds(seconds: float) -> tuple[int, int]:
    """Seconds as the ``(sec, nanosec)`` the node stamps its outputs with."""
    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return sec, nanosec


def yaw_from_quaternion(q: Any) -> float:
    """The ZYX yaw [rad] in (-pi, pi] of a unit quaternion (anything with x, y, z, w)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def tilt_from_specific_force(specific_force: Sequence[float]) -> tuple[float, float]:
    """(roll, pitch) [rad] of the body from the accelerometer's specific force at rest."""
    fx, fy, fz = (float(f) for f in specific_force)
    return math.atan2(fy, fz), math.atan2(-fx, math.hypot(fy, fz))


def _finite(where: str, values: Sequence[float]) -> None:
    if all(map(math.isfinite, values)):  # the common case, without a numpy array for a few numbers
        return
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        bad = [i for i, v in enumerate(array) if not math.isfinite(v)]
        raise InputError(f"{where} holds non-finite values at index {bad}: {array.tolist()}", "non_finite")


def wheel_sample_from_joint_state(
    msg: Any, drive_joints: Sequence[str] = DRIVE_JOINTS, steer_joints: Sequence[str] = STEER_JOINTS,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """``(stamp [s], drive positions (6,) [rad], drive velocities (6,) [rad/s], steer (6,) [rad],
    wheel_torques (6,) [N m] or None)`` in :data:`WHEEL_NAMES` order, as ros2_control's
    joint_state_broadcaster publishes them: ``position``, ``velocity`` and ``effort`` each either
    empty (that interface is not provided: NaN for the drive joints) or one entry per name.

    ``drive_joints``, ``steer_joints``: the six names of each, in :data:`WHEEL_NAMES` order (the
    node's parameters). The message may hold them in any order and other joints besides, which
    are not read (nor checked).

    Raises :class:`InputError` for other lengths, a configured joint missing or named more than
    once, a non-finite value of a joint used, steering joints without positions, and a drive
    joint with neither a position nor a velocity (``missing_value``)."""
    names = list(msg.name)
    n = len(names)
    for field in ("position", "velocity", "effort"):
        if len(getattr(msg, field)) not in (0, n):
            raise InputError(f"joint_states: {len(getattr(msg, field))} {field} values for {n} names (must be 0 or {n})",
                             "unequal_lengths")
    configured = (*drive_joints, *steer_joints)
    counted = Counter(names)
    duplicates = [name for name in configured if counted[name] > 1]
    if duplicates:
        raise InputError(f"joint_states: joint(s) named more than once: {', '.join(duplicates)}", "duplicate_joint")
    missing = [name for name in configured if name not in counted]
    if missing:
        raise InputError(f"joint_states: missing joint(s) {', '.join(missing)} (the drive_joints and steer_joints parameters); "
                         f"the message names {', '.join(names) or 'none'}", "missing_joint")
    if not len(msg.position):
        raise InputError("joint_states: no position values: the steering joints' angles are needed", "missing_value")
    index = {name: i for i, name in enumerate(names)}
    drive_names = ", ".join(drive_joints)

    def drive(field: str) -> np.ndarray:
        values = getattr(msg, field)
        return np.array([values[index[j]] for j in drive_joints], dtype=float) if len(values) else np.full(6, np.nan)

    positions, rates = drive("position"), drive("velocity")
    steer = np.array([msg.position[index[j]] for j in steer_joints], dtype=float)
    stamp = seconds_from_time(msg.header.stamp)
    for what, values in (("position", positions), ("velocity", rates)):
        if np.any(np.isinf(values)):  # NaN: that joint does not provide it (ros2_control's habit)
            _finite(f"joint_states drive {what} ({drive_names})", values)
    neither = [j for j, p, r in zip(drive_joints, positions, rates) if math.isnan(p) and math.isnan(r)]
    if neither:
        raise InputError(f"joint_states: drive joint(s) {', '.join(neither)} with neither a position nor a velocity "
                         "(NaN or not provided): their wheel rate is unknown", "missing_value")
    _finite("joint_states steer position (" + ", ".join(steer_joints) + ")", steer)
    torques = None
    if len(msg.effort):
        torques = drive("effort")
        if np.any(np.isinf(torques)):
            _finite(f"joint_states drive effort ({drive_names}; each wheel's torque [N m] must be finite, NaN where "
                    "not provided, or effort empty for no torque sensor)", torques)
        if np.all(np.isnan(torques)):  # no drive joint has an effort interface (another joint has)
            torques = None
    return stamp, positions, rates, steer, torques


def wheel_inputs_from_joint_state(msg: Any) -> tuple[float, np.ndarray, np.ndarray, np.ndarray | None]:
    """``(stamp [s], wheel_rates (6,), steer (6,), wheel_torques (6,) [N m] or None)`` of one
    message of the 60 s contract (:func:`wheel_sample_from_joint_state`; the rates are the drive
    joints' ``velocity``, which this contract requires)."""
    stamp, _, rates, steer, torques = wheel_sample_from_joint_state(msg)
    _finite("joint_states drive velocity (" + ", ".join(DRIVE_JOINTS) + "; the 60 s contract carries the period's mean rates)", rates)
    return stamp, rates, steer, torques


def imu_rotation(rpy_deg: Sequence[float]) -> np.ndarray | None:
    """(3, 3): the rotation ``R`` from an IMU's frame to base_link of its mounting ``rpy_deg`` =
    (roll, pitch, yaw) [deg], ``v_base = R @ v_imu``: ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (fixed
    axes X, then Y, then Z: the ``rpy`` of a URDF joint's origin with parent base_link and the
    IMU frame as child). Multiples of 90 deg are exact, so an axis-aligned mounting mixes no
    axis into another. None for (0, 0, 0): the IMU's axes are base_link's, read as they stand."""
    if all(float(a) == 0.0 for a in rpy_deg):
        return None
    (cr, sr), (cp, sp), (cy, sy) = (_cos_sin_deg(float(a)) for a in rpy_deg)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _cos_sin_deg(angle: float) -> tuple[float, float]:
    """``(cos, sin)`` of ``angle`` [deg]; exact at multiples of 90 deg (no 6e-17 for 0)."""
    quarters = angle / 90.0
    if quarters == round(quarters):
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[round(quarters) % 4]
    return math.cos(math.radians(angle)), math.sin(math.radians(angle))


def _matrix_from_quaternion(q: Any) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (x, y, z, w attributes)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


def _body_yaw_rate(w: Any, rotation: np.ndarray | None) -> float:
    """The yaw rate [rad/s] about base_link's z of a gyro reading ``w`` (x, y, z attributes,
    IMU frame): ``(R @ w)_z``, from the components ``R`` mixes in only (which must be finite;
    without a rotation, ``w.z``)."""
    if rotation is None:
        _finite("imu/data angular_velocity.z", [w.z])
        return float(w.z)
    used = [(axis, c, float(getattr(w, axis))) for axis, c in zip("xyz", rotation[2]) if c != 0.0]
    _finite("imu/data angular_velocity (" + ", ".join(a for a, _, _ in used) + ": imu_rotation_rpy_deg turns them into the yaw rate)",
            [v for _, _, v in used])
    return float(sum(c * v for _, c, v in used))


def _body_heading(q: Any, rotation: np.ndarray | None) -> float:
    """The ZYX yaw [rad] of base_link whose IMU, mounted with ``rotation`` (IMU -> base_link),
    has the unit orientation ``q``: base_link's orientation is ``R(q) @ rotation.T``
    (``q`` composed with the mounting's inverse)."""
    if rotation is None:
        return yaw_from_quaternion(q)
    m = _matrix_from_quaternion(q) @ rotation.T
    return math.atan2(m[1, 0], m[0, 0])


def imu_inputs_from_imu(msg: Any, frame: str = "", rotation: np.ndarray | None = None, *,
                        orientation: bool = True) -> tuple[float, float, float | None, np.ndarray]:
    """``(stamp [s], yaw_rate [rad/s], heading [rad] or None, specific_force (3,))`` of an IMU
    message, in base_link.

    ``frame``: the ``header.frame_id`` required (``""``: any); ``rotation``: the IMU's mounting,
    IMU frame -> base_link (:func:`imu_rotation`; None: aligned): the yaw rate is the z component
    of the rotated angular velocity, the specific force the rotated linear acceleration, the
    heading base_link's (:func:`_body_heading`).

    ``orientation_covariance[0] = -1`` (REP 145: orientation not provided, what an IMU without
    an absolute heading sends), or ``orientation`` False (the estimators fuse no heading), gives
    ``heading = None`` and the orientation is not read (an IMU may then publish any quaternion,
    a zero one too).
    Raises :class:`InputError` for another frame (``wrong_frame``), non-finite values, a
    non-unit orientation, and a yaw rate or specific force whose covariance says "not provided"
    (the estimators need both)."""
    if frame and msg.header.frame_id != frame:
        raise InputError(f"imu/data in frame {msg.header.frame_id!r}, but imu_frame is {frame!r}: set imu_frame to the IMU's "
                         "frame (and imu_rotation_rpy_deg to its mounting), or to '' to accept any frame", "wrong_frame")
    for field, cov in (
        ("angular_velocity", msg.angular_velocity_covariance),
        ("linear_acceleration", msg.linear_acceleration_covariance),
    ):
        if len(cov) and cov[0] == -1.0:
            raise InputError(f"imu/data: {field}_covariance[0] = -1: the {field} is not provided", "covariance_not_provided")
    yaw_rate = _body_yaw_rate(msg.angular_velocity, rotation)
    a = msg.linear_acceleration
    force = np.array([a.x, a.y, a.z], dtype=float)
    _finite("imu/data linear_acceleration", force)
    if rotation is not None:
        force = rotation @ force
    stamp = seconds_from_time(msg.header.stamp)
    cov = msg.orientation_covariance
    if not orientation or (len(cov) and cov[0] == -1.0):
        return stamp, yaw_rate, None, force
    q = msg.orientation
    quat = (q.x, q.y, q.z, q.w)
    _finite("imu/data orientation (x, y, z, w)", quat)
    norm = math.sqrt(sum(c * c for c in quat))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InputError(
            f"imu/data orientation has norm {norm:.6g}; a unit quaternion is required (tolerance {QUATERNION_NORM_TOLERANCE:g})",
            "bad_orientation",
        )
    unit = SimpleNamespace(x=q.x / norm, y=q.y / norm, z=q.z / norm, w=q.w / norm)
    return stamp, yaw_rate, _body_heading(unit, rotation), force


def contract_wheel_angles(measurements: Sequence[Measurement]) -> np.ndarray:
    """(n, 6) [rad]: the drive wheels' angles at the measurements' stamps, the integral of
    their period rates from 0 at the first: what the encoders of the 60 s contract read (each
    period's angle increment over its length is its mean rate, periods R3)."""
    rates = np.array([m.wheel_rates for m in measurements], dtype=float).reshape(-1, 6)
    dt = np.diff([m.stamp for m in measurements], prepend=measurements[0].stamp if measurements else 0.0)
    return np.cumsum(rates * dt[:, None], axis=0)


def measurement_from_messages(joint_state: Any, imu: Any) -> Measurement:
    """The :class:`Measurement` of one sample from its wheel and IMU messages (equal stamps).

    Raises :class:`InputError` (a :class:`MeasurementError`) naming what is wrong."""
    wheel = wheel_inputs_from_joint_state(joint_state)
    inertial = imu_inputs_from_imu(imu)
    if stamp_key(joint_state) != stamp_key(imu):
        raise InputError(f"joint_states stamped {wheel[0]:.9f} s but imu/data {inertial[0]:.9f} s: a sample needs equal stamps", "stamp_mismatch")
    return measurement_from_inputs(wheel, inertial)


def measurement_from_inputs(
    wheel: tuple[float, np.ndarray, np.ndarray, np.ndarray | None], inertial: tuple[float, float, float, np.ndarray]
) -> Measurement:
    """The :class:`Measurement` of the checked inputs of one sample, as
    :func:`wheel_inputs_from_joint_state` and :func:`imu_inputs_from_imu` return them (the
    caller has matched their stamps; the wheel stamp is used).

    Raises :class:`InputError` (``invalid_measurement``) if the measurement is not valid."""
    (stamp, rates, steer, torques), (_, yaw_rate, heading, force) = wheel, inertial
    m = Measurement(stamp=stamp, wheel_rates=rates, steer=steer, yaw_rate=yaw_rate, heading=heading, specific_force=force,
                    wheel_torques=torques)
    try:
        m.validate()
    except MeasurementError as exc:
        raise InputError(str(exc), "invalid_measurement") from exc
    return m
