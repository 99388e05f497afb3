"""MeasurementStream without middleware: stamps and jumps, loops, plausibility bounds, lost
epochs and held gaps, and a fuzz test of mixed valid and invalid messages.

Every check compares the stream fed with extra bad messages against the same stream fed with
the valid messages only (the offline rerun's path): bad input must change nothing but counts.
"""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.inputs import contract_wheel_angles, estimate_is_finite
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
    """The 60 s contract's messages of ``ms``: the drive angles their integrated rates."""
    out = []
    for m, angles in zip(ms, contract_wheel_angles(ms)):
        out += [("js", joint_state_from_measurement(m, angles)), ("imu", imu_from_measurement(m))]
    return out


def new_stream(**options) -> MeasurementStream:
    return MeasurementStream(load_rover(), load_soil("drift"), (1.0, 2.0, 0.3), **options)


def feed(stream: MeasurementStream, messages) -> list:
    """Feed ``(topic, msg)`` in order; return the slip-corrected and dead-reckoning estimates."""
    out = []
    for topic, msg in messages:
        out.extend((stream.add_joint_state if topic == "js" else stream.add_imu)(msg).outputs)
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
        "zero": (0, 0, "late"),  # an uninitialised header
        "past": (100, 123, "late"),
        "far_future": (2_000_000_000, 5, "unconfirmed_jump"),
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


@pytest.mark.parametrize("length", [12, 15])
def test_a_short_bag_loops(length):
    """A bag of ``length`` epochs played three times: two resets, each loop the same estimates.
    (A jump back is one of more than ``max_bridged_gap_periods`` (5) periods, confirmed by the
    next message of each topic, also that far back: a bag of up to 11 epochs replays late.)"""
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
    ms = measurements(12)
    first = pairs(ms)
    imu, js = [m for m in first if m[0] == "imu"], [m for m in first if m[0] == "js"]
    again = imu[:2] + js[:3] + [m for pair in zip(imu[2:], js[3:] + [None]) for m in pair if m is not None]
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


@pytest.mark.parametrize("field, value", [("steer", 2.0), ("yaw_rate", 1e300), ("yaw_rate", -0.5), ("force", 1e5), ("force", 0.5)])
def test_absurd_finite_values_are_rejected_as_implausible(clean, field, value):
    """A message whose own value no rover can read is rejected before it enters a period."""
    ms, reference = clean
    messages = pairs(ms)
    m = ms[6]
    if field == "steer":
        bad = joint_state_from_measurement(m)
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


@pytest.mark.parametrize("value", [1e150, -3.0])
def test_a_period_of_absurd_wheel_rates_is_refused_and_its_messages_counted(clean, value):
    """A wheel rate is checked on the period, not on one sample (a sample's rate carries the
    sensor-rate noise). Epoch 6's joint_states without angles and with one absurd velocity: the
    period's rate is that velocity; the period is refused and both its messages are counted
    ``implausible_value``; the estimates before it are untouched, every later one publishable."""
    ms, reference = clean
    messages = pairs(ms)
    bad = copy.deepcopy(messages[12][1])
    assert messages[12][0] == "js" and bad.header.stamp.sec == int(ms[6].stamp)
    bad.position = [math.nan] * 6 + list(bad.position[6:])
    bad.velocity = [value] + list(bad.velocity[1:])
    events = []
    stream = new_stream(on_event=events.append)
    out = feed(stream, messages[:12] + [("js", bad)] + messages[13:])
    assert {r: n for r, n in stream.rejected.items() if n} == {"implausible_value": 2}
    assert stream.counts["periods_refused"] == 1 and stream.counts["samples_used"] == len(messages) - 2
    assert any(e.kind == "refused" and "implausible" in e.text for e in events)
    rows = as_rows(out)  # two rows (slip corrected, dead reckoning) per period
    np.testing.assert_array_equal(rows[:12], reference[:12])
    assert len(rows) == len(reference) - 2 and ms[6].stamp not in rows[:, 0]
    assert_publishable(out)


def test_lost_epochs_are_counted_from_the_cadence():
    ms = measurements(12)
    kept = ms[:4] + ms[7:]  # epochs 4, 5, 6 never arrive
    stream = new_stream()
    out = feed(stream, pairs(kept))
    assert stream.counts["lost_epochs"] == 3 and stream.counts["gaps_held"] == 0
    assert len(out) == len(kept)


def test_a_long_gap_is_held_not_bridged():
    """Five hours without data: the stale rates are not integrated over the gap (the issue's
    185 m step); the position is held and its variance grows by (v_max gap)^2. The first pair
    after the gap only restarts the integration (its period's start is unobserved: the
    integrator's R9), the second is held, the third an ordinary period again."""
    ms = measurements(6)
    late = measurements(4, start=ms[-1].stamp + 5 * 3600.0, seed=8)
    stream = new_stream()
    out = feed(stream, pairs(ms) + pairs(late))
    assert stream.counts["gaps_held"] == 1 and stream.counts["lost_epochs"] == 300
    assert stream.rejected["sensor_timeout"] == 2  # the two messages that restarted the topics
    before, after = out[5][0], out[6][0]
    assert after.stamp == late[1].stamp and (after.x, after.y) == (before.x, before.y)
    grown = (load_rover().v_max * (5 * 3600.0 + PERIOD)) ** 2
    assert after.covariance[0, 0] == pytest.approx(before.covariance[0, 0] + grown, rel=1e-12)
    assert after.psi == pytest.approx(before.psi, abs=1e-12)  # held too: no heading sensor is fused by default (issue 10)
    step = math.hypot(out[7][0].x - after.x, out[7][0].y - after.y)
    assert 0.0 < step < load_rover().v_max * PERIOD  # then one ordinary period again


# -- fuzz ----------------------------------------------------------------------------------------


def _corruptions(rng: np.random.Generator, m: Measurement, stamps: dict):
    """One invalid message for epoch ``m``: (topic, message, expected reason)."""
    js, imu = joint_state_from_measurement(m), imu_from_measurement(m)
    kind = int(rng.integers(16))
    if stamps["used"] is None and kind in (10, 13, 14, 15):
        kind = 0  # nothing used yet: no repeat, nothing "in the past" or "ahead" (the first messages set the time)
    if kind == 0:
        js.velocity = [math.inf] + list(js.velocity[1:])
        return "js", js, "non_finite"
    if kind == 1:
        imu.linear_acceleration.y = -math.inf
        return "imu", imu, "non_finite"
    if kind == 2:
        js.velocity = list(js.velocity) + [0.0]
        return "js", js, "unequal_lengths"
    if kind == 3:  # another joint in a configured one's place: not read, the configured one missing
        js.name = ["wheel_4L_drive"] + list(js.name[1:])
        return "js", js, "missing_joint"
    if kind == 4:
        js.name, js.position, js.velocity = list(js.name[:-1]), list(js.position[:-1]), list(js.velocity[:-1])
        return "js", js, "missing_joint"
    if kind == 5:
        js.name = list(js.name[:-1]) + [js.name[0]]
        return "js", js, "duplicate_joint"
    if kind == 6:
        js.position = list(js.position[:6]) + [float(rng.choice([1e150, -1e30, 2.0]))] + list(js.position[7:])
        return "js", js, "implausible_value"
    if kind == 7:
        imu.angular_velocity.z = float(rng.choice([1e300, -1.0]))
        return "imu", imu, "implausible_value"
    if kind == 8:
        imu.header.frame_id = "imu_link"  # not the configured imu_frame (base_link)
        return "imu", imu, "wrong_frame"
    if kind == 9:
        imu.angular_velocity_covariance[0] = -1.0
        return "imu", imu, "covariance_not_provided"
    if kind == 10:  # a repeat of a stamp already received on that topic (the newest: repeated, else late)
        topic = "js" if rng.random() < 0.5 else "imu"
        return topic, with_stamp(js if topic == "js" else imu, *stamps["used"]), "repeated_stamp"
    if kind == 11:
        return "js", with_stamp(js, -int(rng.integers(1, 10**6))), "bad_stamp"
    if kind == 12:
        return "imu", with_stamp(imu, 10, 1_000_000_000 + int(rng.integers(10**6))), "bad_stamp"
    if kind in (13, 14):  # a lone stamp in the past (down to 0), never on the 60 s grid
        # Each topic's strays go back in time: two that followed each other on both topics would
        # be a jump back that persists, i.e. a loop (the reset rule), not strays.
        topic = "js" if kind == 13 else "imu"
        floor = stamps.setdefault(topic, stamps["used"][0])
        if floor < 2:
            return "js", with_stamp(js, -1), "bad_stamp"
        sec = int(rng.integers(0, floor))
        stamps[topic] = sec
        return topic, with_stamp(js if topic == "js" else imu, sec, 1 + int(rng.integers(10**8))), "late"
    topic = "js" if rng.random() < 0.5 else "imu"  # a lone stamp far in the future
    bad = with_stamp(js if topic == "js" else imu, int(rng.integers(10**9, 2**31 - 1)), 1 + int(rng.integers(10**8)))
    return topic, bad, "unconfirmed_jump"


def test_fuzz_mixed_valid_and_invalid_messages():
    """>= 10,000 messages: 0 crashes, 0 non-finite estimates, every invalid message counted
    under its reason, and the valid ones giving exactly the estimates of the valid ones alone."""
    rng = np.random.default_rng(FUZZ_SEED)
    ms = measurements(120)
    stream = new_stream()
    expected = dict.fromkeys(ALL_REASONS, 0)
    messages, n_invalid = [], 0
    stamps = {"used": None}
    every = pairs(ms)
    for k, m in enumerate(ms):
        valid = every[2 * k:2 * k + 2]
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
    # every valid message used; a lone future stamp still waiting at the end is not yet rejected
    assert stream.counts["samples_used"] == 2 * len(ms)
    assert sum(stream.rejected.values()) + stream.pending == n_invalid
    assert stream.rejected["unconfirmed_jump"] == expected["unconfirmed_jump"] - stream.pending
    # a repeat of the previous epoch's stamp is repeated while it is its topic's newest, else late
    assert stream.rejected["repeated_stamp"] + stream.rejected["late"] == expected["repeated_stamp"] + expected["late"]
    for reason, n in expected.items():
        if reason not in ("unconfirmed_jump", "repeated_stamp", "late"):
            assert stream.rejected[reason] == n, reason
    np.testing.assert_array_equal(as_rows(out), as_rows(feed(new_stream(), pairs(ms))))


# -- integrity under any input (the fault campaign's cases) -------------------------------------


def assert_covariance(matrix: np.ndarray, what: str) -> None:
    """A published covariance: finite, symmetric, positive semi-definite."""
    assert np.all(np.isfinite(matrix)), what
    np.testing.assert_array_equal(matrix, matrix.T, err_msg=what)
    assert np.linalg.eigvalsh(matrix)[0] >= 0.0, (what, np.linalg.eigvalsh(matrix))


def assert_publishable(outputs) -> None:
    for pair in outputs:
        for e in pair:
            assert estimate_is_finite(e)
            assert_covariance(e.covariance, f"pose covariance at {e.stamp}")
            assert_covariance(e.twist_covariance, f"twist covariance at {e.stamp}")


@pytest.fixture(scope="module")
def demo_epochs():
    """The demo's epochs (reference traverse, paper sensors, seed 1) and their truth."""
    from rover_sim.world.sensors import load_sensor_set, sample_measurements
    from rover_sim.world.traverse import TraverseConfig, run_traverse

    rover = load_rover()
    run = run_traverse(rover, TraverseConfig.load(None))
    return sample_measurements(run.trajectory, load_sensor_set(), 1, rover.wheel_radius, rover.gravity), run.trajectory


def test_one_wheel_spun_backwards_never_breaks_the_covariance(demo_epochs):
    """The campaign's reproducer: epochs 0-299, then one whose drive rates are
    [-1.9, 0.078 x 5] rad/s (inside the 2 rad/s bound), then the rest. On the old main every
    later pose covariance was indefinite (smallest eigenvalue -1.5e8). Now the period is
    reported implausible (one wheel parts from the others further than a rigid chassis allows),
    every output is PSD, and the estimate is within its 3 sigma of the truth within 10 periods."""
    ms, truth = demo_epochs
    bad = dataclasses.replace(ms[300], wheel_rates=np.array([-1.9, 0.078, 0.078, 0.078, 0.078, 0.078]))
    events = []
    stream = MeasurementStream(load_rover(), load_soil("drift"), (0.0, 0.0, 0.0), soil_prior=lambda x, y: {"drift": 1.0},
                               on_event=events.append)
    out = feed(stream, pairs(ms[:300] + [bad] + ms[301:320]))
    assert_publishable(out)
    # the period is refused: both its messages counted (the wheel bounds hold for a period's means)
    assert stream.rejected["implausible_value"] == 2 and stream.counts["periods_refused"] == 1 and stream.counts["resets"] == 0
    assert any(e.reason == "implausible_value" and "rigid chassis" in e.text for e in events)
    slip = [pair[0] for pair in out]
    after = [e for e in slip if ms[300].stamp < e.stamp <= ms[310].stamp]
    k = int(np.searchsorted(truth.t, after[-1].stamp))
    error = np.array([after[-1].x - truth.x[k], after[-1].y - truth.y[k]])
    assert error @ np.linalg.solve(after[-1].covariance[:2, :2], error) < 9.0  # within 3 sigma (2 dof, Mahalanobis)


def test_the_wheels_reversing_give_a_balanced_prior_not_a_broken_covariance(demo_epochs):
    """The same epoch fed to the filter itself (no input check): the wheels' mean reverses for one
    period. The balance starts afresh (the old warm start from the forward solution gave
    u = -1.3e9 m/s and a covariance with eigenvalue -9e7); the outputs stay PSD and the
    estimate is within its 3 sigma of the truth 10 periods later."""
    from rover_slip_loc.estimation.estimators import SlipCorrectedOdometry

    ms, truth = demo_epochs
    f = SlipCorrectedOdometry(load_rover(), load_soil("drift"), (0.0, 0.0, 0.0))
    for m in ms[:300]:
        f.step(m)
    bad = dataclasses.replace(ms[300], wheel_rates=np.array([-1.9, 0.078, 0.078, 0.078, 0.078, 0.078]))
    out = [(f.step(m), f.estimate) for m in [bad, *ms[301:311]]]
    assert_publishable(out)
    last = out[-1][0]
    k = int(np.searchsorted(truth.t, last.stamp))
    error = np.array([last.x - truth.x[k], last.y - truth.y[k]])
    assert error @ np.linalg.solve(last.covariance[:2, :2], error) < 9.0


@pytest.mark.parametrize("value", [5e-324, 1e-310, 1e-13])
def test_rates_no_encoder_resolves_are_read_as_zero(clean, value):
    """Subnormal (or sub-resolution) wheel rates on all six: read as 0 (one rule, the rover
    config's zero_below), i.e. exactly the estimates of zero rates; no reset, nothing rejected."""
    ms = measurements(12)
    tiny = [dataclasses.replace(m, wheel_rates=np.full(6, value)) if k == 6 else m for k, m in enumerate(ms)]
    zero = [dataclasses.replace(m, wheel_rates=np.zeros(6)) if k == 6 else m for k, m in enumerate(ms)]
    stream = new_stream()
    got = feed(stream, pairs(tiny))
    assert stream.counts["resets"] == 0 and sum(stream.rejected.values()) == 0 and len(got) == 12
    assert_publishable(got)
    # equal to the run with zero rates up to the round-off of the (equal) wheel angles' increments
    np.testing.assert_allclose(as_rows(got), as_rows(feed(new_stream(), pairs(zero))), rtol=0, atol=1e-9)


@pytest.mark.parametrize("where", ["zero", "1 s back", "100 s back", "replayed 3 epochs back", "1e6 s ahead"])
def test_one_stray_pair_on_both_topics_is_dropped_never_a_reset(clean, where):
    """A pair stamped 0, 1 s or 100 s back, replayed from 3 epochs back, or 1e6 s ahead, on both
    topics at once: the next pair continues the run, so the stray is dropped (both messages
    ``late`` behind, ``unconfirmed_jump`` ahead); no reset, no held gap, no lost epoch, the
    estimates untouched."""
    ms, reference = clean
    last = ms[11].stamp
    stamp = {"zero": 0.0, "1 s back": last - 1.0, "100 s back": last - 100.0,
             "replayed 3 epochs back": ms[8].stamp, "1e6 s ahead": last + 1e6}[where]
    messages = pairs(ms)
    source = messages[16:18] if where.startswith("replayed") else messages[22:24]  # epoch 8's pair, or epoch 11's
    sec, nanosec = divmod(round(stamp * 1e9), 1_000_000_000)
    stray = [(topic, with_stamp(msg, sec, nanosec)) for topic, msg in source]
    events = []
    stream = new_stream(on_event=events.append)
    got = feed(stream, messages[:24] + stray + messages[24:])
    assert stream.counts["resets"] == 0 and stream.counts["gaps_held"] == 0 and stream.counts["lost_epochs"] == 0
    assert {r: n for r, n in stream.rejected.items() if n} == {"unconfirmed_jump" if stamp > last else "late": 2}
    assert stream.pending == 0
    np.testing.assert_array_equal(as_rows(got), reference)
    assert not any(e.kind == "reset" for e in events)


def test_a_confirmed_jump_back_resets_and_warns():
    """Two consecutive pairs more than 5 periods older than the last one used (a loop): one
    reset, reported (``ok`` False with the reason) after the second pair, and the new run's
    estimates are the run's own."""
    ms = measurements(12)
    stream = new_stream()
    feed(stream, pairs(ms))
    assert stream.ok
    again = pairs(ms)
    first = feed(stream, again[:2])
    assert first == [] and stream.pending == 2 and stream.counts["resets"] == 0  # waits for the next message
    second = feed(stream, again[2:4])
    assert stream.counts["resets"] == 1 and len(second) == 2
    assert not stream.ok and "jumped back" in stream.last_event
    np.testing.assert_array_equal(as_rows(second), as_rows(feed(new_stream(), again[:4])))
    feed(stream, again[4:6])
    assert stream.ok  # the next clean measurement


def test_a_held_gap_warns_until_the_next_clean_measurement():
    ms = measurements(4)
    late = measurements(3, start=ms[-1].stamp + 3600.0, seed=8)
    stream = new_stream()
    messages = pairs(ms + late)
    feed(stream, messages[:12])
    assert stream.counts["gaps_held"] == 1 and not stream.ok and "not bridged" in stream.last_event
    feed(stream, messages[12:])
    assert stream.ok


def _mutated(rng: np.random.Generator, msg, topic: str, epochs: list[Measurement]):
    """``msg`` with one field mutated at random: values (subnormal, huge finite, non-finite,
    spun-back wheels, zeros), lengths, names, stamps (0, back, ahead, another epoch's)."""
    bad = copy.deepcopy(msg)
    choice = int(rng.integers(9))
    special = [5e-324, 1e-310, -1e-310, 1e300, -1e300, 1.7e308, math.nan, math.inf, 0.0, -1.9, 1.999, 1e-13]
    value = float(rng.choice(special)) if rng.random() < 0.6 else float(rng.normal(0.0, 10.0 ** rng.integers(-8, 3)))
    if choice == 0:
        sec = int(rng.choice([0, max(0, bad.header.stamp.sec - 1), bad.header.stamp.sec + 10**6, int(rng.choice(epochs).stamp)]))
        bad.header.stamp.sec, bad.header.stamp.nanosec = sec, int(rng.choice([0, 0, 1, 999_999_999]))
    elif topic == "js":
        field = ["velocity", "position", "effort"][int(rng.integers(3))]
        values = list(getattr(bad, field)) or [0.0] * len(bad.name)
        if choice == 1:
            values = values[:-1]  # a length mismatch
        elif choice == 2:
            bad.name = list(rng.permutation(bad.name))
        else:
            for i in rng.choice(len(values), size=int(rng.integers(1, 7)), replace=False):
                values[int(i)] = value
        setattr(bad, field, values)
    else:
        target = [(bad.angular_velocity, "z"), (bad.linear_acceleration, "x"), (bad.linear_acceleration, "z"),
                  (bad.orientation, "w"), (bad.angular_velocity, "x")][int(rng.integers(5))]
        if choice == 1:
            bad.angular_velocity_covariance[0] = -1.0
        else:
            setattr(*target, value)
    return bad


def fuzz_messages(rng: np.random.Generator, epochs: int) -> list[tuple[str, object]]:
    """``(topic, message)``: the valid pairs of ``epochs`` epochs, each after 5-49 mutated copies
    (values, lengths, names, stamps; a tenth of them mutated pairs on both topics at once)."""
    ms = measurements(epochs)
    messages = []
    every = pairs(ms)
    for k in range(len(ms)):
        valid = every[2 * k:2 * k + 2]
        for _ in range(int(rng.integers(5, 50))):
            k = int(rng.integers(2))
            topic, msg = valid[k]
            if rng.random() < 0.1:  # a mutated pair on both topics, same stamp
                a, b = _mutated(rng, valid[0][1], "js", ms), copy.deepcopy(valid[1][1])
                b.header.stamp = copy.deepcopy(a.header.stamp)
                messages += [("js", a), ("imu", b)]
            else:
                messages.append((topic, _mutated(rng, msg, topic, ms)))
        order = rng.permutation(2)
        messages += [valid[int(order[0])], valid[int(order[1])]]
    return messages


def test_fuzz_every_output_is_publishable_and_every_input_accounted_for():
    """>= 10,000 messages of :func:`fuzz_messages`, in a seeded order. Every output finite with
    a symmetric PSD pose and twist covariance; every message used, rejected by reason, or waiting."""
    epochs = 400
    messages = fuzz_messages(np.random.default_rng(FUZZ_SEED + 1), epochs)
    assert len(messages) >= 10_000
    stream = new_stream()
    out = feed(stream, messages)
    assert_publishable(out)
    counts = stream.counts
    received = counts["joint_states_received"] + counts["imu_received"]
    assert received == len(messages)
    assert counts["samples_used"] + sum(stream.rejected.values()) + stream.pending == received
    # A mutated message that arrives before the valid one of its stamp is that period's sample
    # (the valid one is then repeated_stamp): a huge drive angle in it makes the period
    # implausible. Every period is used or refused with its messages counted, none lost silently.
    assert counts["measurements_used"] + counts["periods_refused"] >= 0.9 * epochs
    assert counts["measurements_used"] >= 0.5 * epochs
    assert stream.rejected["estimator_failure"] == 0
