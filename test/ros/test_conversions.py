"""Conversions between ROS messages and the estimator core: round trips and every rejection."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from rover_slip_loc.errors import MeasurementError
from rover_slip_loc.estimation.estimators import Estimate, Measurement
from rover_slip_loc.estimation.inputs import ALL_JOINTS, DRIVE_JOINTS, STEER_JOINTS, measurement_from_messages, seconds_from_time, yaw_from_quaternion
from rover_slip_loc.errors import InputError
from rover_slip_loc.ros.conversions import UNOBSERVED_VARIANCE, imu_from_measurement, joint_state_from_measurement, odometry_from_estimate, quaternion_from_euler, slip_message, time_from_seconds


def measurement(stamp: float = 120.0, heading: float = 2.5) -> Measurement:
    return Measurement(
        stamp=stamp,
        wheel_rates=np.array([0.071, 0.072, 0.073, 0.074, 0.075, 0.076]),
        steer=np.array([0.1, 0.12, 0.0, 0.0, -0.1, -0.12]),
        yaw_rate=-3.0e-4,
        heading=heading,
        specific_force=np.array([0.3, -0.2, 3.69]),
    )


def messages(m: Measurement | None = None):
    m = m or measurement()
    return joint_state_from_measurement(m, wheel_angles=np.arange(6.0)), imu_from_measurement(m)


def test_measurement_round_trip():
    m = measurement()
    back = measurement_from_messages(*messages(m))
    assert back.stamp == m.stamp
    np.testing.assert_allclose(back.wheel_rates, m.wheel_rates, rtol=0, atol=0)
    np.testing.assert_allclose(back.steer, m.steer, rtol=0, atol=0)
    np.testing.assert_allclose(back.specific_force, m.specific_force, rtol=0, atol=0)
    assert back.yaw_rate == m.yaw_rate
    assert back.heading == pytest.approx(m.heading, abs=1e-12)


def test_joint_order_does_not_matter_and_heading_wraps():
    m = measurement(heading=2 * math.pi + 0.4)
    js, imu = messages(m)
    order = list(reversed(range(12)))
    js.name = [js.name[i] for i in order]
    js.position = [js.position[i] for i in order]
    js.velocity = [js.velocity[i] for i in order]
    back = measurement_from_messages(js, imu)
    np.testing.assert_array_equal(back.wheel_rates, m.wheel_rates)
    np.testing.assert_array_equal(back.steer, m.steer)
    assert back.heading == pytest.approx(0.4, abs=1e-12)


def test_joint_state_layout():
    js, _ = messages()
    assert list(js.name) == list(DRIVE_JOINTS + STEER_JOINTS)
    assert list(js.position[:6]) == list(np.arange(6.0))
    assert list(js.velocity[6:]) == [0.0] * 6
    assert DRIVE_JOINTS[0] == "wheel_1L_drive" and STEER_JOINTS[-1] == "wheel_3R_steer"


@pytest.mark.parametrize("yaw", [-3.0, -0.5, 0.0, 1.0, 3.1])
def test_yaw_from_quaternion_with_tilt(yaw):
    assert yaw_from_quaternion(quaternion_from_euler(0.05, -0.1, yaw)) == pytest.approx(yaw, abs=1e-12)


def test_time_round_trip_and_rejects_negative():
    for t in (0.0, 60.0, 41340.0, 12.5):
        assert seconds_from_time(time_from_seconds(t)) == t
    with pytest.raises(ValueError):
        time_from_seconds(-1.0)
    with pytest.raises(ValueError):
        time_from_seconds(math.nan)


def _set_velocity(js, name, value):
    v = list(js.velocity)
    v[list(js.name).index(name)] = value
    js.velocity = v


BAD_CASES = {
    "nan_rate": ("non_finite", "drive velocity", lambda js, imu: _set_velocity(js, "wheel_2R_drive", math.nan)),
    "inf_steer": ("non_finite", "steer position", lambda js, imu: setattr(js, "position", list(js.position[:11]) + [math.inf])),
    "nan_yaw_rate": ("non_finite", "angular_velocity.z", lambda js, imu: setattr(imu.angular_velocity, "z", math.nan)),
    "inf_accel": ("non_finite", "linear_acceleration", lambda js, imu: setattr(imu.linear_acceleration, "x", -math.inf)),
    "nan_orientation": ("non_finite", "orientation", lambda js, imu: setattr(imu.orientation, "w", math.nan)),
    "short_velocity": ("unequal_lengths", "11 velocity values for 12 names", lambda js, imu: setattr(js, "velocity", list(js.velocity[:11]))),
    "long_position": ("unequal_lengths", "13 position values", lambda js, imu: setattr(js, "position", list(js.position) + [0.0])),
    "bad_effort": ("unequal_lengths", "effort", lambda js, imu: setattr(js, "effort", [0.0, 1.0])),
    "missing_joint": (
        "missing_joint", "wheel_3R_steer",
        lambda js, imu: (setattr(js, "name", list(js.name[:11])), setattr(js, "position", list(js.position[:11])), setattr(js, "velocity", list(js.velocity[:11]))),
    ),
    # another joint in a configured one's place: that one is missing (the other is not read)
    "renamed_joint": ("missing_joint", "missing joint(s) wheel_3R_drive", lambda js, imu: setattr(js, "name", list(js.name[:5]) + ["wheel_4L_drive"] + list(js.name[6:]))),
    "duplicate_joint": ("duplicate_joint", "wheel_1L_drive", lambda js, imu: setattr(js, "name", ["wheel_1L_drive"] + list(js.name[1:5]) + ["wheel_1L_drive"] + list(js.name[6:]))),
    "non_unit_quaternion": ("bad_orientation", "norm", lambda js, imu: setattr(imu.orientation, "w", 3.0)),
    "yaw_rate_not_provided": ("covariance_not_provided", "angular_velocity_covariance", lambda js, imu: setattr(imu, "angular_velocity_covariance", [-1.0] + [0.0] * 8)),
    "stamp_mismatch": ("stamp_mismatch", "equal stamps", lambda js, imu: setattr(imu.header.stamp, "sec", 180)),
    "upside_down": ("invalid_measurement", "specific_force z", lambda js, imu: setattr(imu.linear_acceleration, "z", -3.7)),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_raises_measurement_error(case):
    reason, text, corrupt = BAD_CASES[case]
    js, imu = messages()
    corrupt(js, imu)
    with pytest.raises(InputError, match=re.escape(text)) as info:
        measurement_from_messages(js, imu)
    assert isinstance(info.value, MeasurementError)  # what the estimator's callers catch
    assert info.value.reason == reason


def test_orientation_not_provided_means_no_heading():
    """REP 145: orientation_covariance[0] = -1 is an IMU without absolute heading (the paper's):
    the measurement is used, without a heading, and the orientation is not even read."""
    js, imu = messages()
    imu.orientation_covariance = [-1.0] + [0.0] * 8
    imu.orientation.w = math.nan  # never read
    m = measurement_from_messages(js, imu)
    assert m.heading is None and m.yaw_rate == imu.angular_velocity.z
    back = imu_from_measurement(m)
    assert back.orientation_covariance[0] == -1.0


def estimate() -> Estimate:
    cov = np.array([[4.0, 0.5, 0.01], [0.5, 3.0, 0.02], [0.01, 0.02, 1e-4]])
    twist = np.array([[1e-6, 1e-8, 0.0], [1e-8, 4e-7, 1e-10], [0.0, 1e-10, 1e-9]])
    return Estimate(600.0, 10.0, -5.0, 7.0, 0.04, -0.001, 2e-4, cov, np.linspace(0.1, 0.6, 6), twist)


def test_odometry_from_estimate():
    e = estimate()
    msg = odometry_from_estimate(e, frame_id="map", child_frame_id="rover")
    assert (msg.header.frame_id, msg.child_frame_id) == ("map", "rover")
    assert seconds_from_time(msg.header.stamp) == 600.0
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z) == (10.0, -5.0, 0.0)
    assert yaw_from_quaternion(msg.pose.pose.orientation) == pytest.approx(7.0 - 2 * math.pi, abs=1e-12)
    pose = np.array(msg.pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(pose[np.ix_([0, 1, 5], [0, 1, 5])], e.covariance)
    np.testing.assert_array_equal(np.diag(pose)[2:5], [UNOBSERVED_VARIANCE] * 3)
    np.testing.assert_array_equal(pose, pose.T)
    assert (msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z) == (0.04, -0.001, 2e-4)
    twist = np.array(msg.twist.covariance).reshape(6, 6)
    np.testing.assert_array_equal(twist[np.ix_([0, 1, 5], [0, 1, 5])], e.twist_covariance)  # the filter's own (u, v, r)
    np.testing.assert_array_equal(np.diag(twist)[2:5], [UNOBSERVED_VARIANCE] * 3)
    assert UNOBSERVED_VARIANCE >= 1e3  # unestimated rows: large, never zero (REP 105 order)
    custom = odometry_from_estimate(e, twist_variances=(1.0, 2.0, 3.0))
    assert np.diag(np.array(custom.twist.covariance).reshape(6, 6))[[0, 1, 5]].tolist() == [1.0, 2.0, 3.0]


def test_odometry_refuses_non_finite():
    e = estimate()
    bad = Estimate(e.stamp, math.nan, e.y, e.psi, e.u, e.v, e.yaw_rate, e.covariance, e.slip)
    with pytest.raises(ValueError, match="non-finite"):
        odometry_from_estimate(bad)


def test_slip_message():
    msg = slip_message(estimate())
    assert list(msg.name) == list(DRIVE_JOINTS)
    np.testing.assert_allclose(msg.effort, np.linspace(0.1, 0.6, 6))
    assert len(msg.position) == 0 and len(msg.velocity) == 0
    assert len(ALL_JOINTS) == 12
