"""MeasurementStream without middleware: stamps and jumps, loops, plausibility bounds, lost
epochs and held gaps, and a fuzz test of mixed valid and invalid messages.

Every check compares the stream fed with extra bad messages against the same stream fed with
the valid messages only (the offline rerun's path): bad input must change nothing but counts.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.inputs import estimate_is_finite
from rover_slip_loc.estimation.limits import InputLimits
from rover_slip_loc.estimation.measurement_stream import ALL_REASONS, MeasurementStream
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement

PERIOD = 60.0
FUZZ_SEED = 20261215


def measurements(n: int, start: float = PERIOD, seed: int = 7) -> list[Measurement]:
    """Driving on a gentle cross slope with a slow turn, one sample per 60 s (seeded noise)."""
    rng = np.random.default_rng(seed)
    out, heading = [], 0.5
    for k in range(n):
        heading += PERIOD * 2e-4
        out.append(Measurement(
            stamp=start + PERIOD * k,
            wheel_rates=0.08 + 0.002 * rng.standard_normal(6),
            steer=np.array([0.05, 0.05, 0.0, 0.0, -0.05, -0.05]),
            yaw_rate=2e-4 + 1e-6 * rng.standard_normal(),
            heading=heading + 1e-4 * rng.standard_normal(),
            specific_force=np.array([0.2, 0.1, 3.70]),
        ))
    return out


def pairs(ms: list[Measurement]) -> list[tuple[str, object]]:
    out = []
    for m in ms:
        out += [("js", joint_state_from_measurement(m)), ("imu", imu_from_measurement(m))]
    return out


def new_stream(**options) -> MeasurementStream:
    return MeasurementStream(load_rover(), load_soil("drift"), (1.0, 2.0, 0.3), **options)


def feed(stream: MeasurementStream, messages) -> list:
    """Feed ``(topic, msg)`` in order; return the slip-corrected and dead-reckoning estimates."""
    out = []
    for topic, msg in messages:
        step = (stream.add_joint_state if topic == "js" else stream.add_imu)(msg)
        if step.estimates is not None:
            out.append(step.estimates)
    return out


def as_rows(estimates) -> np.ndarray:
    return np.array([[e.stamp, e.x, e.y, e.psi, *e.covariance.ravel()] for pair in estimates for e in pair])


def with_stamp(msg, sec: int, nanosec: int = 0):
    bad = copy.deepcopy(msg)
    bad.header.stamp.sec, bad.header.stamp.nanosec = sec, nanosec
    return bad


@pytest.fixture(scope="module")
def clean():
    ms = measurements(20)  # long enough for a lone message to wait through max_pending (10) measurements
    stream = new_stream()
    return ms, as_rows(feed(stream, pairs(ms)))


# -- one bad stamp -------------------------------------------------------------------------------


@pytest.mark.parametrize("topic", ["js", "imu"])
@pytest.mark.parametrize("kind", ["zero", "past", "far_future", "negative", "bad_nanosec"])
def test_one_bad_stamp_on_one_topic_is_rejected_never_a_reset(clean, topic, kind):
    ms, reference = clean
    messages = pairs(ms)
    template = dict(messages[10 if topic == "js" else 11:12])  # a valid message of that topic, epoch 5
    sec, nanosec, reason = {
        "zero": (0, 0, "out_of_order"),  # an uninitialised header
        "past": (100, 123, "out_of_order"),
        "far_future": (2_000_000_000, 5, "unmatched_joint_states" if topic == "js" else "unmatched_imu"),
        "negative": (-5, 0, "bad_stamp"),
        "bad_nanosec": (400, 1_500_000_000, "bad_stamp"),
    }[kind]
    bad = with_stamp(template[topic], sec, nanosec)
    stream = new_stream()
    got = as_rows(feed(stream, messages[:12] + [(topic, bad)] + messages[12:]))
    assert stream.counts["resets"] == 0
    assert {r: n for r, n in stream.rejected.items() if n} == {reason: 1}
    assert stream.pending == 0 and stream.counts["lost_epochs"] == 0
    np.testing.assert_array_equal(got, reference)  # the next good message is not poisoned


# -- loops ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("length", [2, 5])
def test_a_short_bag_loops(length):
    """A bag of ``length`` epochs played three times: two resets, each loop the same estimates.
    (A one-epoch bag cannot loop: its second play repeats the stamp, ``repeated_stamp``.)"""
    ms = measurements(length)
    stream = new_stream()
    loops = [as_rows(feed(stream, pairs(ms))) for _ in range(3)]
    assert stream.counts["resets"] == 2 and sum(stream.rejected.values()) == 0
    assert len(loops[0]) == 2 * length
    np.testing.assert_array_equal(loops[1], loops[0])
    np.testing.assert_array_equal(loops[2], loops[0])


def test_loop_with_one_topic_arriving_first():
    """Across the jump the new run's IMU may come before its joint_states, and several of one
    topic before the other: still one reset, nothing rejected, every epoch used."""
    ms = measurements(5)
    first = pairs(ms)
    again = [m for m in first if m[0] == "imu"][:3] + [m for m in first if m[0] == "js"] + [m for m in first if m[0] == "imu"][3:]
    stream = new_stream()
    feed(stream, first)
    second = feed(stream, again)
    assert stream.counts["resets"] == 1 and sum(stream.rejected.values()) == 0 and stream.pending == 0
    np.testing.assert_array_equal(as_rows(second), as_rows(feed(new_stream(), first)))


# -- plausibility, loss and gaps -----------------------------------------------------------------


def test_limits_come_from_the_rover_config():
    limits = InputLimits.load()
    rover = load_rover()
    assert limits.max_wheel_rate > rover.v_max / rover.wheel_radius  # the fastest the rover drives
    low, high = limits.specific_force_range
    assert low < rover.gravity < high


@pytest.mark.parametrize("field, value", [
    ("wheel_rate", 1e150), ("wheel_rate", -3.0), ("steer", 2.0), ("yaw_rate", 1e300), ("yaw_rate", -0.5),
    ("force", 1e5), ("force", 0.5),
])
def test_absurd_finite_values_are_rejected_as_implausible(clean, field, value):
    ms, reference = clean
    messages = pairs(ms)
    m = ms[6]
    if field in ("wheel_rate", "steer"):
        bad = joint_state_from_measurement(m)
        if field == "wheel_rate":
            bad.velocity = [value] + list(bad.velocity[1:])
        else:
            bad.position = list(bad.position[:6]) + [value] + list(bad.position[7:])
        topic = "js"
    else:
        bad = imu_from_measurement(m)
        if field == "yaw_rate":
            bad.angular_velocity.z = value
        else:
            bad.linear_acceleration.x, bad.linear_acceleration.y, bad.linear_acceleration.z = 0.0, 0.0, value
        topic = "imu"
    stream = new_stream()
    got = as_rows(feed(stream, messages[:12] + [(topic, bad)] + messages[12:]))
    assert {r: n for r, n in stream.rejected.items() if n} == {"implausible_value": 1}
    np.testing.assert_array_equal(got, reference)


def test_lost_epochs_are_counted_from_the_cadence():
    ms = measurements(12)
    kept = ms[:4] + ms[7:]  # epochs 4, 5, 6 never arrive
    stream = new_stream()
    out = feed(stream, pairs(kept))
    assert stream.counts["lost_epochs"] == 3 and stream.counts["gaps_held"] == 0
    assert len(out) == len(kept)


def test_a_long_gap_is_held_not_bridged():
    """Five hours without data: the stale rates are not integrated over the gap (the issue's
    185 m step); the position is held and its variance grows by (v_max gap)^2."""
    ms = measurements(6)
    late = measurements(3, start=ms[-1].stamp + 5 * 3600.0, seed=8)
    stream = new_stream()
    out = feed(stream, pairs(ms + late))
    assert stream.counts["gaps_held"] == 1 and stream.counts["lost_epochs"] == 299
    before, after = out[5][0], out[6][0]
    assert (after.x, after.y) == (before.x, before.y)
    grown = (load_rover().v_max * 5 * 3600.0) ** 2
    assert after.covariance[0, 0] == pytest.approx(before.covariance[0, 0] + grown, rel=1e-12)
    assert after.psi == pytest.approx(before.psi, abs=1e-12)  # held too: no heading sensor is fused by default (issue 10)
    step = math.hypot(out[7][0].x - after.x, out[7][0].y - after.y)
    assert 0.0 < step < load_rover().v_max * PERIOD  # then one ordinary period again


# -- fuzz ----------------------------------------------------------------------------------------


def _corruptions(rng: np.random.Generator, m: Measurement, stamps: dict):
    """One invalid message for epoch ``m``: (topic, message, expected reason)."""
    js, imu = joint_state_from_measurement(m), imu_from_measurement(m)
    kind = int(rng.integers(16))
    if stamps["used"] is None and kind in (10, 13, 14):
        kind = 0  # nothing used yet: no repeat, nothing is "in the past"
    if kind == 0:
        js.velocity = [math.nan] + list(js.velocity[1:])
        return "js", js, "non_finite"
    if kind == 1:
        imu.linear_acceleration.y = -math.inf
        return "imu", imu, "non_finite"
    if kind == 2:
        js.velocity = list(js.velocity) + [0.0]
        return "js", js, "unequal_lengths"
    if kind == 3:
        js.name = ["wheel_4L_drive"] + list(js.name[1:])
        return "js", js, "unknown_joint"
    if kind == 4:
        js.name, js.position, js.velocity = list(js.name[:-1]), list(js.position[:-1]), list(js.velocity[:-1])
        return "js", js, "missing_joint"
    if kind == 5:
        js.name = list(js.name[:-1]) + [js.name[0]]
        return "js", js, "duplicate_joint"
    if kind == 6:
        js.velocity = [float(rng.choice([1e150, -1e30, 50.0]))] + list(js.velocity[1:])
        return "js", js, "implausible_value"
    if kind == 7:
        imu.angular_velocity.z = float(rng.choice([1e300, -1.0]))
        return "imu", imu, "implausible_value"
    if kind == 8:
        imu.orientation.w = 2.0
        return "imu", imu, "bad_orientation"
    if kind == 9:
        imu.angular_velocity_covariance[0] = -1.0
        return "imu", imu, "covariance_not_provided"
    if kind == 10:  # a repeat of a stamp already received on that topic
        topic = "js" if rng.random() < 0.5 else "imu"
        return topic, with_stamp(js if topic == "js" else imu, *stamps["used"]), "repeated_stamp"
    if kind == 11:
        return "js", with_stamp(js, -int(rng.integers(1, 10**6))), "bad_stamp"
    if kind == 12:
        return "imu", with_stamp(imu, 10, 1_000_000_000 + int(rng.integers(10**6))), "bad_stamp"
    if kind in (13, 14):  # a lone stamp in the past (also 0), never on the 60 s grid
        topic = "js" if kind == 13 else "imu"
        sec = int(rng.integers(0, max(1, stamps["used"][0])))
        return topic, with_stamp(js if topic == "js" else imu, sec, 1 + int(rng.integers(10**8))), "out_of_order"
    topic = "js" if rng.random() < 0.5 else "imu"  # a lone stamp far in the future
    bad = with_stamp(js if topic == "js" else imu, int(rng.integers(10**9, 2**31 - 1)), 1 + int(rng.integers(10**8)))
    return topic, bad, "unmatched_joint_states" if topic == "js" else "unmatched_imu"


def test_fuzz_mixed_valid_and_invalid_messages():
    """>= 10,000 messages: 0 crashes, 0 non-finite estimates, every invalid message counted
    under its reason, and the valid ones giving exactly the estimates of the valid ones alone."""
    rng = np.random.default_rng(FUZZ_SEED)
    ms = measurements(120)
    stream = new_stream()
    expected = dict.fromkeys(ALL_REASONS, 0)
    messages, n_invalid = [], 0
    stamps = {"used": None}
    for k, m in enumerate(ms):
        valid = pairs([m])
        burst = int(rng.integers(40, 130))  # invalid messages around this epoch, some between its two
        split = int(rng.integers(0, 4))
        for i in range(burst):
            topic, msg, reason = _corruptions(rng, m, stamps)
            messages.append((topic, msg))
            expected[reason] += 1
            n_invalid += 1
            if i == split:
                messages.append(valid[0])
        messages.append(valid[1])
        stamps["used"] = (int(m.stamp), 0)
    assert len(messages) >= 10_000
    out = feed(stream, messages)  # raises nothing: every failure is a count
    assert all(estimate_is_finite(e) for pair in out for e in pair)
    assert stream.counts["resets"] == 0 and stream.rejected["estimator_failure"] == 0
    # lone future stamps still waiting at the end are the only ones not yet rejected
    assert sum(stream.rejected.values()) + stream.pending == n_invalid
    waiting = stream.pending
    unmatched = expected["unmatched_joint_states"] + expected["unmatched_imu"]
    assert stream.rejected["unmatched_joint_states"] + stream.rejected["unmatched_imu"] == unmatched - waiting
    for reason, n in expected.items():
        if reason not in ("unmatched_joint_states", "unmatched_imu"):
            assert stream.rejected[reason] == n, reason
    np.testing.assert_array_equal(as_rows(out), as_rows(feed(new_stream(), pairs(ms))))
