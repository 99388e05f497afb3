"""Drive torques in ``joint_states``' ``effort`` (sensor_msgs/JointState): written by the
simulator's builder, read back by the estimator's contract, and every rejection."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from rover_slip_loc.errors import InputError
from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.inputs import DRIVE_JOINTS, STEER_JOINTS, measurement_from_messages
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement

TORQUES = np.array([2.21, 2.18, -0.4, 2.25, 1.97, 13.5])  # N m, wheels 1L .. 3R


def measurement(torques=TORQUES) -> Measurement:
    return Measurement(stamp=120.0, wheel_rates=np.array([0.071, 0.072, 0.073, 0.074, 0.075, 0.076]),
                       steer=np.array([0.1, 0.12, 0.0, 0.0, -0.1, -0.12]), yaw_rate=-3.0e-4, heading=None,
                       specific_force=np.array([0.3, -0.2, 3.69]), wheel_torques=torques)


def test_torques_ride_in_the_drive_joints_effort_and_come_back_exactly():
    m = measurement()
    js = joint_state_from_measurement(m)
    assert list(js.name) == list(DRIVE_JOINTS + STEER_JOINTS) and len(js.effort) == 12
    assert list(js.effort[:6]) == list(TORQUES)
    assert all(math.isnan(e) for e in js.effort[6:])  # the steering joints' torque is not sensed
    back = measurement_from_messages(js, imu_from_measurement(m))
    np.testing.assert_array_equal(back.wheel_torques, TORQUES)


def test_no_torque_sensor_means_an_empty_effort_and_none_back():
    m = measurement(None)
    js = joint_state_from_measurement(m)
    assert len(js.effort) == 0
    assert measurement_from_messages(js, imu_from_measurement(m)).wheel_torques is None


def test_torques_follow_the_joint_names_in_any_order():
    m = measurement()
    js, imu = joint_state_from_measurement(m), imu_from_measurement(m)
    order = [11, 3, 0, 7, 5, 9, 1, 10, 2, 8, 4, 6]
    for field in ("name", "position", "velocity", "effort"):
        values = list(getattr(js, field))
        setattr(js, field, [values[i] for i in order])
    np.testing.assert_array_equal(measurement_from_messages(js, imu).wheel_torques, TORQUES)


def _set_effort(js, name, value):
    effort = list(js.effort)
    effort[list(js.name).index(name)] = value
    js.effort = effort


BAD_EFFORT = {
    "inf_drive": ("non_finite", "index [5]", lambda js: _set_effort(js, "wheel_3R_drive", -math.inf)),
    "six_values": ("unequal_lengths", "6 effort values for 12 names (must be 0 or 12)", lambda js: setattr(js, "effort", list(TORQUES))),
    "thirteen_values": ("unequal_lengths", "13 effort values", lambda js: setattr(js, "effort", list(js.effort) + [0.0])),
}


@pytest.mark.parametrize("case", sorted(BAD_EFFORT))
def test_bad_effort_is_rejected_naming_the_field_and_what_is_allowed(case):
    reason, text, corrupt = BAD_EFFORT[case]
    m = measurement()
    js = joint_state_from_measurement(m)
    corrupt(js)
    with pytest.raises(InputError, match=re.escape(text)) as info:
        measurement_from_messages(js, imu_from_measurement(m))
    assert info.value.reason == reason
    if reason == "non_finite":
        assert "must be finite, NaN where not provided, or effort empty for no torque sensor" in str(info.value)


def test_a_nan_drive_effort_is_not_provided():
    """ros2_control's joint_state_broadcaster publishes NaN for a joint without an effort
    interface: such a message is read, NaN torques (all NaN: None), and the period that holds it
    has no torques (periods R4)."""
    from rover_slip_loc.estimation.inputs import wheel_sample_from_joint_state

    m = measurement()
    js = joint_state_from_measurement(m)
    _set_effort(js, "wheel_2L_drive", math.nan)
    torques = wheel_sample_from_joint_state(js)[4]
    assert math.isnan(torques[2]) and np.all(np.isfinite(np.delete(torques, 2)))
    for name in ("wheel_1L_drive", "wheel_1R_drive", "wheel_2R_drive", "wheel_3L_drive", "wheel_3R_drive"):
        _set_effort(js, name, math.nan)
    assert wheel_sample_from_joint_state(js)[4] is None


def test_a_steering_joints_effort_is_not_read():
    m = measurement()
    js = joint_state_from_measurement(m)
    _set_effort(js, "wheel_1L_steer", 5.0)
    _set_effort(js, "wheel_3R_steer", math.inf)
    np.testing.assert_array_equal(measurement_from_messages(js, imu_from_measurement(m)).wheel_torques, TORQUES)
