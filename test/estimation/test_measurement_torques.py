"""``Measurement.wheel_torques`` (6,) [N m]: optional (None: no torque sensor), validated when present."""
from __future__ import annotations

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
