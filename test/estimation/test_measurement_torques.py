"""``Measurement.wheel_torques`` (6,) [N m]: optional (None: no torque sensor), validated when present."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.errors import MeasurementError
from rover_slip_loc.estimation.estimators import FilterNoise, Measurement


def _measurement(torques) -> Measurement:
    return Measurement(stamp=60.0, wheel_rates=np.full(6, 0.08), steer=np.zeros(6), yaw_rate=0.0, heading=None,
                       specific_force=np.array([0.0, 0.0, 3.711]), wheel_torques=torques)


def test_torques_are_optional_and_off_by_default():
    _measurement(None).validate()
    _measurement(np.full(6, 2.2)).validate()
    assert Measurement(stamp=0.0, wheel_rates=np.zeros(6), steer=np.zeros(6), yaw_rate=0.0, heading=None,
                       specific_force=np.array([0.0, 0.0, 3.711])).wheel_torques is None
    assert FilterNoise().wheel_torque_sigma is None  # no torque fused unless a sigma is given


@pytest.mark.parametrize("torques, match", [
    (np.full(5, 2.2), r"wheel_torques has shape \(5,\); expected \(6,\)"),
    (np.full((6, 1), 2.2), r"wheel_torques has shape \(6, 1\); expected \(6,\)"),
    (np.array([2.2, math.nan, 2.2, 2.2, 2.2, 2.2]), "wheel_torques holds a non-finite value"),
    (np.array([2.2, 2.2, 2.2, math.inf, 2.2, 2.2]), "wheel_torques holds a non-finite value"),
])
def test_bad_torques_are_named(torques, match):
    with pytest.raises(MeasurementError, match=match):
        _measurement(torques).validate()


@pytest.mark.parametrize("value", [math.inf, math.nan])
def test_the_stream_counts_an_infinite_torque_and_reads_nan_as_not_provided(value):
    """A joint_states message whose drive effort holds inf is the bad-input path: one rejection
    counted as non_finite, with a message naming the field; no reset, nothing non-finite
    published. NaN is ros2_control's "no such interface" for that joint: the message is used and
    its period has no torques (periods R4)."""
    from rover_slip_loc.estimation.inputs import contract_wheel_angles, estimate_is_finite
    from rover_slip_loc.estimation.measurement_stream import MeasurementStream
    from rover_slip_loc.physics.config import load_rover, load_soil
    from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement

    ms = [dataclasses.replace(_measurement(np.full(6, 2.2)), stamp=60.0 * (k + 1)) for k in range(8)]
    stream = MeasurementStream(load_rover(), load_soil("drift"), (0.0, 0.0, 0.0))
    used = []
    for k, (m, angles) in enumerate(zip(ms, contract_wheel_angles(ms))):
        js = joint_state_from_measurement(m, angles)
        if k == 4:
            js.effort = [value] + list(js.effort[1:])
        step = stream.add_joint_state(js)
        if k == 4 and math.isinf(value):
            assert "joint_states drive effort" in stream.last_event and "wheel_1L_drive" in stream.last_event
        for step in (step, stream.add_imu(imu_from_measurement(m))):
            if step.estimates is not None:
                used.append(step.estimates)
    assert stream.counts["resets"] == 0
    assert all(estimate_is_finite(e) for pair in used for e in pair)
    if math.isinf(value):
        # Its IMU partner's period then has no wheel data: skipped (unpaired); the next period spans both.
        assert {reason: n for reason, n in stream.rejected.items() if n} == {"non_finite": 1, "unpaired": 1}
        assert len(used) == len(ms) - 1  # the first initialises; the bad one is lost; the rest are used
    else:
        assert sum(stream.rejected.values()) == 0 and len(used) == len(ms)
