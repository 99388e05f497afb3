"""The joint names are parameters (issue 19): a robot's own names, published with extra joints
in any order, as ros2_control's joint_state_broadcaster does, give exactly the estimates of the
default names; a configured joint missing from a message is counted ``missing_joint``."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from rover_slip_loc.errors import InputError
from rover_slip_loc.estimation.inputs import DRIVE_JOINTS, STEER_JOINTS, wheel_sample_from_joint_state
from rover_slip_loc.estimation.measurement_stream import STREAM_PARAMETERS, MeasurementStream, stream_options
from rover_slip_loc.estimation.parameters import validate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_measurement_stream import as_rows, feed, measurements, new_stream, pairs  # noqa: E402 - the stream tests' drive

# A robot's own names, in the wheel order 1L, 1R, 2L, 2R, 3L, 3R.
ROBOT_DRIVE = ("fl_wheel_joint", "fr_wheel_joint", "ml_wheel_joint", "mr_wheel_joint", "rl_wheel_joint", "rr_wheel_joint")
ROBOT_STEER = ("fl_steer_joint", "fr_steer_joint", "ml_steer_joint", "mr_steer_joint", "rl_steer_joint", "rr_steer_joint")
RENAMED = dict(zip(DRIVE_JOINTS + STEER_JOINTS, ROBOT_DRIVE + ROBOT_STEER))
# Joints the broadcaster publishes besides, never read: NaN where an interface is missing, even inf.
EXTRA = {"mast_pan_joint": (0.3, math.nan, math.nan), "left_bogie_joint": (-0.05, math.inf, math.nan),
         "right_bogie_joint": (math.nan, 0.01, 7.0)}


def robot_message(js, rng: np.random.Generator):
    """``js`` as the robot publishes it: renamed, the extra joints added, all in a shuffled order."""
    rows = [(RENAMED[n], p, v) for n, p, v in zip(js.name, js.position, js.velocity)]
    rows += [(n, p, v) for n, (p, v, _) in EXTRA.items()]
    rows = [rows[i] for i in rng.permutation(len(rows))]
    js.name, js.position, js.velocity = (list(column) for column in zip(*rows))
    return js


def with_efforts(js):
    """``js`` with an effort for every joint: the drive joints' torques, NaN or anything else for
    the others (the steering joints and the extra ones are not read)."""
    extra = {n: e for n, (_, _, e) in EXTRA.items()}
    js.effort = [1.5 + i if n in ROBOT_DRIVE else extra.get(n, math.nan) for i, n in enumerate(js.name)]
    return js


def robot_pairs(ms, seed: int = 5):
    rng = np.random.default_rng(seed)
    return [(topic, robot_message(msg, rng) if topic == "js" else msg) for topic, msg in pairs(ms)]


def robot_params() -> dict:
    params, _ = validate({"drive_joints": list(ROBOT_DRIVE), "steer_joints": list(ROBOT_STEER)})
    return params


def test_the_stream_takes_its_joint_names_from_the_parameters():
    options = stream_options(robot_params())
    assert {"drive_joints", "steer_joints"} <= set(STREAM_PARAMETERS)
    assert (options["drive_joints"], options["steer_joints"]) == (ROBOT_DRIVE, ROBOT_STEER)
    assert MeasurementStream.from_parameters(robot_params()).joints == (ROBOT_DRIVE, ROBOT_STEER)


def test_renamed_joints_with_extra_joints_in_any_order_give_the_default_names_estimates():
    ms = measurements(12)
    reference = as_rows(feed(new_stream(), pairs(ms)))
    stream = new_stream(drive_joints=ROBOT_DRIVE, steer_joints=ROBOT_STEER)
    got = as_rows(feed(stream, robot_pairs(ms)))
    assert sum(stream.rejected.values()) == 0 and stream.counts["measurements_used"] == 12
    np.testing.assert_array_equal(got, reference)


def test_one_sample_reads_the_configured_joints_in_wheel_order():
    js = with_efforts(robot_message(pairs(measurements(1))[0][1], np.random.default_rng(1)))
    stamp, positions, rates, steer, torques = wheel_sample_from_joint_state(js, ROBOT_DRIVE, ROBOT_STEER)
    index = {n: i for i, n in enumerate(js.name)}
    for got, field, names in ((positions, "position", ROBOT_DRIVE), (rates, "velocity", ROBOT_DRIVE),
                              (steer, "position", ROBOT_STEER), (torques, "effort", ROBOT_DRIVE)):
        np.testing.assert_array_equal(got, [getattr(js, field)[index[n]] for n in names])


def test_a_missing_configured_joint_is_counted_and_named():
    ms = measurements(8)
    messages = robot_pairs(ms)
    js = messages[6][1]  # epoch 3's joint_states without the rear right steering joint
    keep = [i for i, n in enumerate(js.name) if n != "rr_steer_joint"]
    for field in ("name", "position", "velocity"):
        setattr(js, field, [getattr(js, field)[i] for i in keep])
    events = []
    stream = new_stream(drive_joints=ROBOT_DRIVE, steer_joints=ROBOT_STEER, on_event=events.append)
    feed(stream, messages)
    assert {r: n for r, n in stream.rejected.items() if n} == {"missing_joint": 1, "unpaired": 1}  # and its IMU unpaired
    (missing,) = [e for e in events if e.reason == "missing_joint"]
    assert "\n" not in missing.text and "missing joint(s) rr_steer_joint" in missing.text
    assert "drive_joints and steer_joints parameters" in missing.text and "mast_pan_joint" in missing.text


def test_the_default_names_on_a_renamed_robot_are_missing_joints_not_a_crash():
    stream = new_stream()
    feed(stream, robot_pairs(measurements(3)))
    assert stream.rejected["missing_joint"] == 3 and stream.counts["measurements_used"] == 0


@pytest.mark.parametrize("name, reason", [("fl_wheel_joint", "duplicate_joint"), ("mast_pan_joint", None)])
def test_a_joint_named_twice_is_refused_only_if_it_is_read(name, reason):
    """A configured joint named twice is ambiguous; a joint that is not read is not looked at."""
    js = with_efforts(robot_message(pairs(measurements(1))[0][1], np.random.default_rng(2)))
    i = js.name.index(name)
    for field in ("name", "position", "velocity", "effort"):
        setattr(js, field, list(getattr(js, field)) + [getattr(js, field)[i]])
    if reason is None:
        wheel_sample_from_joint_state(js, ROBOT_DRIVE, ROBOT_STEER)
    else:
        with pytest.raises(InputError, match=name) as info:
            wheel_sample_from_joint_state(js, ROBOT_DRIVE, ROBOT_STEER)
        assert info.value.reason == reason
