"""The IMU's frame and mounting are parameters (issue 19): an IMU in another frame than
``imu_frame`` is counted ``wrong_frame``; an IMU mounted rotated whose readings are the rotated
truth gives the period measurements of one mounted aligned with base_link, a wrong rotation
does not; the identity reads the messages as before, bit for bit."""
from __future__ import annotations

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from rover_slip_loc.errors import InputError
from rover_slip_loc.estimation.inputs import imu_inputs_from_imu, imu_rotation
from rover_slip_loc.estimation.measurement_stream import STREAM_PARAMETERS, MeasurementStream
from rover_slip_loc.estimation.parameters import validate
from rover_slip_loc.ros.conversions import imu_from_measurement, quaternion_from_euler

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_measurement_stream import as_rows, feed, measurements, pairs  # noqa: E402 - the stream tests' drive
from test_measurement_stream import new_stream as _new_stream  # noqa: E402


def new_stream(**options) -> MeasurementStream:
    """The stream tests' stream, fusing the orientation (else the heading is not read at all)."""
    return _new_stream(filter_parameters={"fuse_imu_orientation": True}, **options)

ROCKING = (0.011, -0.007)  # [rad/s] the chassis' roll and pitch rates (the rocker-bogie on rough ground)
IMU_FRAME = "imu_link"


def rx(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mounting(rpy_deg) -> np.ndarray:
    """The test's own IMU -> base_link rotation (a URDF origin rpy: X, then Y, then Z, fixed axes)."""
    roll, pitch, yaw = rpy_deg
    return rz(yaw) @ ry(pitch) @ rx(roll)


def product(a, b):
    """The Hamilton product a * b of two quaternions (x, y, z, w attributes), as a new one."""
    q = copy.deepcopy(a)
    q.w = a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z
    q.x = a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y
    q.y = a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x
    q.z = a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w
    return q


def truth_imu(m):
    """The IMU message of an IMU aligned with base_link: the measurement's yaw rate, specific
    force and orientation, and the chassis rocking about x and y."""
    msg = imu_from_measurement(m)
    msg.angular_velocity.x, msg.angular_velocity.y = ROCKING
    return msg


def mounted_imu(m, rpy_deg):
    """What an IMU mounted with ``rpy_deg`` (IMU -> base_link) reads of the same motion: the
    rate and specific force in its own axes (R^T v), its own orientation (base_link's composed
    with the mounting), stamped in its frame."""
    truth, rotation = truth_imu(m), mounting(rpy_deg)
    msg = copy.deepcopy(truth)
    msg.header.frame_id = IMU_FRAME
    for field in ("angular_velocity", "linear_acceleration"):
        v = getattr(truth, field)
        x, y, z = rotation.T @ np.array([v.x, v.y, v.z])
        setattr(getattr(msg, field), "x", float(x))
        getattr(msg, field).y, getattr(msg, field).z = float(y), float(z)
    msg.orientation = product(truth.orientation, quaternion_from_euler(*(math.radians(a) for a in rpy_deg)))
    return msg


def period_measurements(stream, messages):
    """The period measurements the stream steps its filters on (in order) and its estimates."""
    seen, step = [], stream.dead_reckoning.step
    stream.dead_reckoning.step = lambda m: (seen.append(m), step(m))[1]
    return seen, as_rows(feed(stream, messages))


def with_imus(ms, imu):
    """The 60 s contract's messages of ``ms`` with the IMU messages ``imu(m)``."""
    return [(topic, imu(m) if topic == "imu" else msg) for (topic, msg), m in zip(pairs(ms), [m for m in ms for _ in "ji"])]


def largest_difference(a, b) -> float:
    if len(a) != len(b):
        return math.inf
    return max(max(abs(p.yaw_rate - q.yaw_rate), abs(p.heading - q.heading), *np.abs(p.specific_force - q.specific_force))
               for p, q in zip(a, b))


def test_the_stream_takes_the_imu_frame_and_mounting_from_the_parameters():
    params, _ = validate({"imu_frame": IMU_FRAME, "imu_rotation_rpy_deg": [180, 0, 90]})
    assert {"imu_frame", "imu_rotation_rpy_deg"} <= set(STREAM_PARAMETERS)
    stream = MeasurementStream.from_parameters(params)
    assert stream.imu_frame == IMU_FRAME
    np.testing.assert_array_equal(stream.imu_rotation, imu_rotation((180.0, 0.0, 90.0)))
    assert MeasurementStream.from_parameters(validate({})[0]).imu_rotation is None


# -- the rotation --------------------------------------------------------------------------------


def test_the_rotation_is_a_urdf_origin_rpy_and_exact_at_right_angles():
    ex, ey, ez = np.eye(3)
    np.testing.assert_array_equal(imu_rotation((0.0, 0.0, 90.0)) @ ex, ey)  # yawed 90: the IMU's x is base_link's y (left)
    np.testing.assert_array_equal(imu_rotation((180.0, 0.0, 0.0)) @ ez, -ez)  # upside down
    np.testing.assert_array_equal(imu_rotation((90.0, 0.0, 90.0)), np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(imu_rotation((12.5, -30.0, 47.0)), mounting((12.5, -30.0, 47.0)), rtol=0, atol=1e-15)
    assert imu_rotation((0.0, -0.0, 0.0)) is None  # aligned: the message is read as it stands


def test_the_identity_reads_the_messages_bit_for_bit_as_before():
    ms = measurements(10)
    reference = as_rows(feed(new_stream(), with_imus(ms, truth_imu)))
    np.testing.assert_array_equal(as_rows(feed(new_stream(imu_rotation_rpy_deg=(0.0, 0.0, 0.0), imu_frame=""),
                                               with_imus(ms, truth_imu))), reference)


# -- mounted rotated: the same period measurements -----------------------------------------------


@pytest.mark.parametrize("rpy_deg", [(0.0, 0.0, 90.0), (180.0, 0.0, 0.0), (180.0, 0.0, -90.0), (12.5, -30.0, 47.0)],
                         ids=["yawed_90", "upside_down", "upside_down_yawed", "oblique"])
def test_a_rotated_imu_gives_the_aligned_imus_period_measurements(rpy_deg):
    ms = measurements(10)
    aligned, aligned_rows = period_measurements(new_stream(), with_imus(ms, truth_imu))
    stream = new_stream(imu_frame=IMU_FRAME, imu_rotation_rpy_deg=rpy_deg)
    rotated, rotated_rows = period_measurements(stream, with_imus(ms, lambda m: mounted_imu(m, rpy_deg)))
    assert sum(stream.rejected.values()) == 0 and len(rotated) == len(aligned) == 10
    assert largest_difference(rotated, aligned) < 1e-12
    # the headings agree to 1e-12; fused at heading_sigma 0.1 deg, such differences reach 1e-8 in the estimates
    np.testing.assert_allclose(rotated_rows, aligned_rows, rtol=0, atol=1e-8)


@pytest.mark.parametrize("mounted, configured", [
    ((0.0, 0.0, 90.0), (0.0, 0.0, -90.0)),  # the yaw's sign: specific force and heading turned by 180 deg
    ((180.0, 0.0, 0.0), (0.0, 180.0, 0.0)),  # pitched over instead of rolled: the same yaw rate, not the same force
    ((30.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # a tilted IMU taken as aligned: its z is not base_link's
])
def test_a_wrong_rotation_does_not(mounted, configured):
    ms = measurements(10)
    aligned, _ = period_measurements(new_stream(), with_imus(ms, truth_imu))
    stream = new_stream(imu_frame=IMU_FRAME, imu_rotation_rpy_deg=configured)
    wrong, _ = period_measurements(stream, with_imus(ms, lambda m: mounted_imu(m, mounted)))
    assert largest_difference(wrong, aligned) > 1e-3


def test_the_heading_is_base_links():
    """Upside down and yawed: the orientation's own yaw is far off; base_link's is the truth."""
    m = measurements(1)[0]
    msg = mounted_imu(m, (180.0, 0.0, 90.0))
    _, yaw_rate, heading, force = imu_inputs_from_imu(msg, IMU_FRAME, imu_rotation((180.0, 0.0, 90.0)))
    assert heading == pytest.approx(m.heading, abs=1e-12) and yaw_rate == pytest.approx(m.yaw_rate, abs=1e-15)
    np.testing.assert_allclose(force, m.specific_force, rtol=0, atol=1e-12)
    _, _, unrotated, _ = imu_inputs_from_imu(msg)
    assert abs(math.remainder(unrotated - m.heading, 2 * math.pi)) > 1.0


@pytest.mark.parametrize("rpy_deg, axis, refused", [
    (None, "x", False), (None, "y", False),
    ((0.0, 0.0, 90.0), "x", False),  # a yaw keeps z: x and y are not mixed in
    ((180.0, 0.0, 0.0), "y", False),  # exact at 180 deg: no 1e-16 of y in the yaw rate
    ((30.0, 0.0, 0.0), "x", False),
    ((30.0, 0.0, 0.0), "y", True),  # rolled: y is part of the yaw rate
])
def test_a_non_finite_gyro_axis_matters_only_if_the_rotation_mixes_it_in(rpy_deg, axis, refused):
    m = measurements(1)[0]
    msg = truth_imu(m) if rpy_deg is None else mounted_imu(m, rpy_deg)
    setattr(msg.angular_velocity, axis, math.nan)
    rotation = None if rpy_deg is None else imu_rotation(rpy_deg)
    if refused:
        with pytest.raises(InputError, match=r"angular_velocity \(y, z: imu_rotation_rpy_deg") as info:
            imu_inputs_from_imu(msg, "", rotation)
        assert info.value.reason == "non_finite"
    else:
        assert imu_inputs_from_imu(msg, "", rotation)[1] == pytest.approx(m.yaw_rate, abs=1e-15)


# -- the frame -----------------------------------------------------------------------------------


def test_an_imu_in_another_frame_is_counted_wrong_frame_with_one_clear_line():
    ms = measurements(10)
    messages = with_imus(ms, truth_imu)
    stray = copy.deepcopy(messages[5][1])  # epoch 2's IMU, from another frame, before the right one
    stray.header.frame_id = IMU_FRAME
    events = []
    stream = new_stream(on_event=events.append)
    got = as_rows(feed(stream, messages[:5] + [("imu", stray)] + messages[5:]))
    assert {r: n for r, n in stream.rejected.items() if n} == {"wrong_frame": 1}
    (event,) = events
    assert "\n" not in event.text and "'imu_link'" in event.text and "imu_frame is 'base_link'" in event.text, event.text
    np.testing.assert_array_equal(got, as_rows(feed(new_stream(), messages)))  # nothing else changed


def test_an_empty_imu_frame_accepts_any_frame():
    ms = measurements(6)
    messages = with_imus(ms, truth_imu)
    for topic, msg in messages:
        msg.header.frame_id = "whatever_frame"
    stream = new_stream(imu_frame="")
    np.testing.assert_array_equal(as_rows(feed(stream, messages)), as_rows(feed(new_stream(), with_imus(ms, truth_imu))))
    assert sum(stream.rejected.values()) == 0
