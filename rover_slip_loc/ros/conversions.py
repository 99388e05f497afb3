"""ROS messages built from the estimator core's values (the inverse direction of
:mod:`rover_slip_loc.estimation.inputs`, which reads them): stamps, quaternions, Odometry, the
wheel-slip JointState, the simulator's JointState / Imu from a measurement, and soil maps as
``nav_msgs/OccupancyGrid`` (both ways)."""
from __future__ import annotations

import array
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.errors import MapError
from rover_slip_loc.estimation.estimators import Estimate, Measurement
from rover_slip_loc.estimation.inputs import ALL_JOINTS, DRIVE_JOINTS, estimate_is_finite, key_from_seconds, tilt_from_specific_force
from rover_slip_loc.maps.soil_map import ClassTable, SoilMap

UNOBSERVED_VARIANCE = 1e6
"""Variance [m^2, rad^2; (m/s)^2, (rad/s)^2] on the rows the planar estimate does not estimate:
the pose's z, roll and pitch and the twist's z, roll and pitch rates. Large, never zero (REP 105
row order x, y, z, roll, pitch, yaw): a consumer that fuses the message (e.g.
robot_localization) then ignores those rows instead of trusting them; diff_drive_controller's
defaults use the same value."""

_PLANAR_IN_6X6 = np.array([6 * row + col for row in (0, 1, 5) for col in (0, 1, 5)])
"""Flat (row-major) indices of the planar rows and columns (x, y, yaw; u, v, r) in a 6x6 REP 105
covariance."""

_UNOBSERVED_6X6 = np.diag(np.full(6, UNOBSERVED_VARIANCE)).ravel()


def _rep105_covariance(planar: Any) -> np.ndarray:
    """The 36 row-major values of a 6x6 REP 105 covariance: the 3x3 ``planar`` on the (x, y, yaw)
    rows and columns, :data:`UNOBSERVED_VARIANCE` on the rest of the diagonal. A float64
    ndarray: a message's ``float64[36]`` field keeps it as it is (a list it checks element by
    element, ~9 us of the ~100 us an Odometry took to build)."""
    covariance = _UNOBSERVED_6X6.copy()
    covariance[_PLANAR_IN_6X6] = np.asarray(planar, dtype=float).ravel()
    return covariance


def time_from_seconds(seconds: float) -> Time:
    """Seconds (finite, >= 0) as a ``builtin_interfaces/Time`` (rounded to the nanosecond)."""
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f"stamp {seconds!r} s: must be finite and >= 0")
    sec, nanosec = key_from_seconds(seconds)
    return Time(sec=sec, nanosec=nanosec)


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


def odometry_from_estimate(
    estimate: Estimate,
    stamp: Time | None = None,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
    *,
    twist_variances: tuple[float, float, float] | None = None,
) -> Odometry:
    """``nav_msgs/Odometry`` of an estimate: pose in ``frame_id``, twist (u, v, yaw rate) in
    ``child_frame_id``. REP 105 row order (x, y, z, roll, pitch, yaw): the 6x6 pose covariance
    carries the estimate's 3x3 (x, y, yaw) covariance, the twist covariance its 3x3 (u, v, r)
    covariance (or the diagonal ``twist_variances`` if given), and :data:`UNOBSERVED_VARIANCE`
    on z, roll, pitch of both.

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
    msg.pose.covariance = _rep105_covariance(estimate.covariance)
    msg.twist.twist.linear.x = float(estimate.u)
    msg.twist.twist.linear.y = float(estimate.v)
    msg.twist.twist.angular.z = float(estimate.yaw_rate)
    msg.twist.covariance = _rep105_covariance(np.diag(twist_variances) if twist_variances is not None else estimate.twist_covariance)
    return msg


def slip_message(estimate: Estimate, stamp: Time | None = None, drive_joints: Sequence[str] = DRIVE_JOINTS) -> JointState:
    """Per-wheel slip on ``wheel_slip``: a ``sensor_msgs/JointState`` with the drive joint names
    ``drive_joints`` (the node's, wheel order), ``effort`` = estimated longitudinal slip [-] (1 =
    spinning in place), position and velocity empty."""
    msg = JointState()
    msg.header.stamp = stamp if stamp is not None else time_from_seconds(estimate.stamp)
    msg.name = list(drive_joints)
    msg.effort = [float(s) for s in np.asarray(estimate.slip, dtype=float)]
    return msg


def joint_state_from_measurement(
    m: Measurement, wheel_angles: Sequence[float] | None = None, stamp: Time | None = None
) -> JointState:
    """The ``joint_states`` message of a measurement: drive joints (angle ``wheel_angles``
    [rad], e.g. :func:`~rover_slip_loc.estimation.inputs.contract_wheel_angles`; default NaN,
    "not provided", so that the period integration reads the rate from ``velocity``, and rate),
    then steering joints (angle, zero velocity).

    ``effort``: with a torque sensor (``m.wheel_torques`` not None), each drive joint's torque
    [N m], positive in the joint's positive rotation (the sign of its velocity when driving
    forwards), and NaN for the steering joints, whose torque is not sensed (what ros2_control's
    joint_state_broadcaster publishes for a joint without that interface); without one, empty
    (sensor_msgs: an empty array is "not provided")."""
    angles = np.full(6, math.nan) if wheel_angles is None else np.asarray(wheel_angles, dtype=float)
    if angles.shape != (6,):
        raise ValueError(f"wheel_angles has shape {angles.shape}; expected (6,)")
    msg = JointState()
    msg.header.stamp = stamp if stamp is not None else time_from_seconds(m.stamp)
    msg.name = list(ALL_JOINTS)
    msg.position = [float(a) for a in angles] + [float(s) for s in m.steer]
    msg.velocity = [float(r) for r in m.wheel_rates] + [0.0] * 6
    if m.wheel_torques is not None:
        msg.effort = [float(t) for t in m.wheel_torques] + [math.nan] * 6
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
    zeros ("unknown", REP 145). A measurement without a heading (``m.heading is None``, no
    heading sensor) gets ``orientation_covariance[0] = -1`` ("not provided", REP 145) and the
    tilt-only orientation, whatever ``orientation_covariance`` says."""
    msg = Imu()
    msg.header.stamp = stamp if stamp is not None else time_from_seconds(m.stamp)
    msg.header.frame_id = frame_id
    roll, pitch = tilt_from_specific_force(m.specific_force)
    msg.orientation = quaternion_from_euler(roll, pitch, 0.0 if m.heading is None else float(m.heading))
    if m.heading is None:
        orientation_covariance = [-1.0] + [0.0] * 8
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


# -- soil maps ------------------------------------------------------------------------------

OCCUPANCY_MAX_CLASS_ID = 100
"""Largest class id a ``nav_msgs/OccupancyGrid`` carries (its data is int8 0..100, -1 unknown;
also what nav2 map_server's raw mode passes through: larger pixel values arrive as -1)."""
OCCUPANCY_UNKNOWN = -1


def occupancy_grid_from_soil_map(soil_map: SoilMap, frame_id: str = "map", stamp: Time | None = None) -> OccupancyGrid:
    """A soil map as ``nav_msgs/OccupancyGrid``: ``info.resolution`` [m], ``width`` = nx,
    ``height`` = ny, ``origin`` the lower-left corner (identity orientation); ``data`` row-major
    from row 0 = the origin's (south) row, each cell its class id (0..100) or -1 where unknown.
    The class table (soils, confidences) does not travel in the message: the receiver has it
    (the node's ``soil_classes_yaml``). Raises MapError for a class id above 100."""
    ids = soil_map.class_ids
    known = ids != soil_map.unknown_id
    if np.any(ids[known] > OCCUPANCY_MAX_CLASS_ID):
        worst = int(ids[known].max())
        raise MapError(f"{soil_map.source}: class id {worst} cannot travel in a nav_msgs/OccupancyGrid (int8 data: "
                       f"-1 unknown, 0..100); allowed: class ids 0..{OCCUPANCY_MAX_CLASS_ID}")
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
        msg.info.map_load_time = stamp
    ny, nx = soil_map.shape
    msg.info.resolution = float(soil_map.resolution)
    msg.info.width, msg.info.height = int(nx), int(ny)
    msg.info.origin.position.x, msg.info.origin.position.y = (float(v) for v in soil_map.origin)
    msg.info.origin.orientation.w = 1.0
    data = np.where(known, ids, OCCUPANCY_UNKNOWN).astype(np.int8)
    msg.data = array.array("b", data.tobytes())
    return msg


def soil_map_from_occupancy_grid(msg: OccupancyGrid, table: ClassTable, source: str = "soil_map message") -> SoilMap:
    """The :class:`SoilMap` of an OccupancyGrid built as :func:`occupancy_grid_from_soil_map`
    describes (or served by map_server in raw mode), with the class table ``table``; -1 cells
    become ``table.unknown_id``. Raises MapError (one line) for a grid whose size, resolution,
    orientation or values are not allowed, or a class id without a soil."""
    info = msg.info
    width, height = int(info.width), int(info.height)
    if width < 1 or height < 1 or len(msg.data) != width * height:
        raise MapError(f"{source}: {width} x {height} cells but {len(msg.data)} data values; "
                       "allowed: width, height >= 1 and width * height values")
    q = info.origin.orientation
    if abs(q.x) > 1e-9 or abs(q.y) > 1e-9 or abs(q.z) > 1e-9:
        raise MapError(f"{source}: origin orientation ({q.x:g}, {q.y:g}, {q.z:g}, {q.w:g}) is rotated; "
                       "allowed: the identity (yaw 0)")
    data = np.frombuffer(bytes(array.array("b", msg.data)), dtype=np.int8).reshape(height, width)
    bad = (data < OCCUPANCY_UNKNOWN) | (data > OCCUPANCY_MAX_CLASS_ID)
    if bad.any():
        raise MapError(f"{source}: cell value {int(data[bad][0])}: allowed is -1 (unknown) or a class id 0..{OCCUPANCY_MAX_CLASS_ID}")
    ids = np.where(data == OCCUPANCY_UNKNOWN, table.unknown_id, data).astype(np.uint8)
    return SoilMap(ids, float(info.resolution), (float(info.origin.position.x), float(info.origin.position.y)),
                   table.classes, table.unknown_id, source=source)
