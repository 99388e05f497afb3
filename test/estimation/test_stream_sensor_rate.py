"""MeasurementStream on a rover's own streams: joint_states and imu/data at their own rates with
independent jittered stamps, integrated into the estimator's periods; odometry between the
closes; and bad input of the sensor-rate kind, each one clear diagnostic and a counted reason."""
from __future__ import annotations

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import DeadReckoning, Measurement, SlipCorrectedOdometry
from rover_slip_loc.estimation.measurement_stream import MeasurementStream
from rover_slip_loc.physics.config import load_rover, load_soil

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sensor_rate_messages import Drive, messages  # noqa: E402

PERIOD = 2.0  # [s] short periods: many of them stay cheap (the filters do not mind)


def new_stream(events=None, **options) -> MeasurementStream:
    options = {"sample_period_s": PERIOD, "sensor_timeout_s": 0.5, **options}
    return MeasurementStream(load_rover(), load_soil("drift"), (0.0, 0.0, 0.0), on_event=events.append if events is not None else None,
                             **options)


def feed(stream: MeasurementStream, msgs) -> list:
    out = []
    for topic, msg in msgs:
        step = stream.add_joint_state(msg) if topic == "js" else stream.add_imu(msg)
        out.extend(step.outputs)
    return out


def drive_measurements(drive: Drive) -> list[Measurement]:
    """The drive's own period measurements, as the filters take them from a sensor-rate stream
    that starts inside the first period: that period's values at its start (where the initial
    pose holds), then each period's."""
    first = Measurement(stamp=0.0, wheel_rates=drive.rates[0], steer=drive.steer[0], yaw_rate=float(drive.yaw[0]),
                        heading=None, specific_force=drive.force[0])
    return [first] + [Measurement(stamp=(k + 1) * drive.period_s, wheel_rates=drive.rates[k], steer=drive.steer[k], yaw_rate=float(drive.yaw[k]),
                        heading=None, specific_force=drive.force[k]) for k in range(len(drive.yaw))]


def accounted(stream: MeasurementStream) -> bool:
    received = stream.counts["joint_states_received"] + stream.counts["imu_received"]
    return stream.counts["samples_used"] + sum(stream.rejected.values()) + stream.pending == received


@pytest.mark.parametrize("js_hz, imu_hz, period", [(50.0, 200.0, PERIOD), (10.0, 100.0, 60.0), (100.0, 400.0, PERIOD)])
def test_sensor_rate_streams_give_the_estimates_of_their_period_means(js_hz, imu_hz, period):
    """The samples reproduce each period's means (rates, steering, yaw rate, specific force
    constant within a period and changing on its end, where each topic has a sample; angles
    their integral): the estimates equal those of the filters stepped on the period
    measurements themselves, to 1e-9, whatever the rates and jitter."""
    drive = Drive.random(12 if period == PERIOD else 4, period, seed=21)
    stream = new_stream(sample_period_s=period, sensor_timeout_s=period / 4)
    out = feed(stream, messages(drive, js_hz=js_hz, imu_hz=imu_hz, seed=22, on_boundaries=True))
    rover, soil = load_rover(), load_soil("drift")
    sc, dr = SlipCorrectedOdometry(rover, soil, (0.0, 0.0, 0.0)), DeadReckoning(rover, (0.0, 0.0, 0.0))
    expected = [(sc.step(m), dr.step(m)) for m in drive_measurements(drive)][1:]
    assert len(out) == len(expected)
    for (a, b), (ea, eb) in zip(out, expected):
        for got, want in ((a, ea), (b, eb)):
            assert got.stamp == want.stamp
            assert max(abs(got.x - want.x), abs(got.y - want.y), abs(got.psi - want.psi)) < 1e-9
            np.testing.assert_allclose(got.covariance, want.covariance, rtol=1e-9, atol=1e-15)
    assert sum(stream.rejected.values()) == 0 and accounted(stream)


def test_between_closes_the_stream_carries_the_estimate_forward():
    """After the first period with a velocity, every joint_states message gives a propagated
    estimate: stamped with it, newer than the last close, covariance growing from it."""
    drive = Drive.random(8, PERIOD, seed=23)
    stream = new_stream()
    props, closes = [], []
    for topic, msg in messages(drive, seed=24):
        step = stream.add_joint_state(msg) if topic == "js" else stream.add_imu(msg)
        closes.extend(slip for slip, _ in step.outputs)
        if topic == "js" and not step.outputs:
            p = stream.propagated()
            if p is not None:
                props.append((closes[-1], p, msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec))
    assert len(props) > 0.8 * 50 * PERIOD * (len(drive.yaw) - 3)  # from the third period on, nearly every message
    for close, p, stamp in props:
        assert p.stamp == pytest.approx(stamp, abs=1e-9) and close.stamp < p.stamp < close.stamp + PERIOD
        assert np.trace(p.covariance[:2, :2]) > np.trace(close.covariance[:2, :2])
        assert np.linalg.eigvalsh(p.covariance).min() > 0.0


def _closes_and_jumps(interim_update_rate_hz: float, seed: int) -> tuple[list, list[float]]:
    """The closes of a drive and how far the published pose moves at each: the close against the
    last propagated estimate before it (propagated() on every joint_states message)."""
    drive = Drive.random(12, PERIOD, seed=seed)
    stream = new_stream(interim_update_rate_hz=interim_update_rate_hz)
    closes, jumps, last = [], [], None
    for topic, msg in messages(drive, seed=seed + 1):
        step = stream.add_joint_state(msg) if topic == "js" else stream.add_imu(msg)
        for slip, _ in step.outputs:
            if last is not None:
                jumps.append(math.hypot(slip.x - last.x, slip.y - last.y))
            closes.append(slip)
            last = None
        if topic == "js" and not step.outputs:
            last = stream.propagated() or last
    assert stream.counts["interims_refused"] == 0
    return closes, jumps


def test_interim_updates_spread_the_correction_and_leave_the_closes_as_they_were():
    """Interim updates 5 times a period: the closes are bit for bit those without (the filter is
    never changed by them), and the published pose moves at a close by less than half as much
    (the last interim update took most of the period's data)."""
    plain, plain_jumps = _closes_and_jumps(0.0, 23)
    interim, interim_jumps = _closes_and_jumps(5.0 / PERIOD, 23)
    assert len(plain) == len(interim) > 8
    for a, b in zip(plain, interim):
        assert (a.stamp, a.x, a.y, a.psi) == (b.stamp, b.x, b.y, b.psi) and np.array_equal(a.covariance, b.covariance)
    assert np.median(interim_jumps) < 0.5 * np.median(plain_jumps)


# -- bad input at sensor rate ---------------------------------------------------------------------


def test_a_joint_with_neither_position_nor_velocity_is_named_and_counted():
    drive = Drive.random(6, PERIOD, seed=31)
    msgs = messages(drive, seed=32)
    k = next(i for i, (topic, _) in enumerate(msgs) if topic == "js" and i > len(msgs) // 2)
    bad = copy.deepcopy(msgs[k][1])
    bad.position = list(bad.position[:2]) + [math.nan] + list(bad.position[3:])
    bad.velocity = list(bad.velocity[:2]) + [math.nan] + list(bad.velocity[3:])
    events = []
    stream = new_stream(events)
    out = feed(stream, msgs[:k] + [("js", bad)] + msgs[k + 1:])
    assert {r: n for r, n in stream.rejected.items() if n} == {"missing_value": 1}
    assert any("wheel_2L_drive" in e.text and e.reason == "missing_value" for e in events)
    assert len(out) == len(drive.yaw) - 1 and accounted(stream)  # the period closes from the other samples


@pytest.mark.parametrize("field", ["yaw_rate", "steer"])
def test_a_nan_in_one_sample_of_a_period_is_rejected_and_the_period_still_closes(field):
    drive = Drive.random(6, PERIOD, seed=33)
    msgs = messages(drive, seed=34)
    topic = "imu" if field == "yaw_rate" else "js"
    of_topic = [i for i, (t, _) in enumerate(msgs) if t == topic]
    k = of_topic[len(of_topic) // 2]
    bad = copy.deepcopy(msgs[k][1])
    if field == "yaw_rate":
        bad.angular_velocity.z = math.nan
    else:
        bad.position = list(bad.position[:7]) + [math.nan] + list(bad.position[8:])
    events = []
    stream = new_stream(events)
    out = feed(stream, msgs[:k] + [(topic, bad)] + msgs[k + 1:])
    assert {r: n for r, n in stream.rejected.items() if n} == {"non_finite": 1}
    assert sum(e.kind == "rejected" for e in events) == 1
    reference = feed(new_stream(), msgs)
    assert [a.stamp for a, _ in out] == [a.stamp for a, _ in reference]  # no period lost
    assert all(math.isfinite(a.x) for a, _ in out) and accounted(stream)


def test_a_stream_that_stops_while_the_other_goes_on_times_out_and_resumes():
    drive = Drive.random(12, PERIOD, seed=35)
    msgs = messages(drive, seed=36)
    silent = [(t, m) for t, m in msgs if not (t == "js" and 8.3 < m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec < 13.1)]
    events = []
    stream = new_stream(events)
    out = feed(stream, silent)
    timeouts = [e for e in events if e.kind == "timeout"]
    assert len(timeouts) == 2 and "joint_states silent" in timeouts[0].text and "resumed" in timeouts[1].text
    stamps = [a.stamp for a, _ in out]
    assert 10.0 not in stamps and 12.0 not in stamps and stamps[-1] == 22.0  # skipped, then used again
    assert stream.rejected["sensor_timeout"] + stream.rejected["unpaired"] > 0 and accounted(stream)
    assert all(math.isfinite(a.x) for a, _ in out)


def test_stamps_far_out_of_order_are_late_and_near_ones_sorted_in():
    drive = Drive.random(8, PERIOD, seed=37)
    msgs = messages(drive, seed=38)
    reference = feed(new_stream(reorder_window_s=0.05), msgs)
    rng = np.random.default_rng(39)
    shuffled = list(msgs)
    for i in range(0, len(shuffled) - 4, 5):  # neighbours swapped: at most ~20 ms out of order
        j = i + int(rng.integers(1, 4))
        shuffled[i], shuffled[j] = shuffled[j], shuffled[i]
    stream = new_stream(reorder_window_s=0.05)
    got = feed(stream, shuffled)
    assert sum(stream.rejected.values()) == 0
    np.testing.assert_array_equal([(a.x, a.y, a.psi) for a, _ in got], [(a.x, a.y, a.psi) for a, _ in reference])
    # one message from 3 s back: beyond the window, counted late, nothing else changes
    old = copy.deepcopy(msgs[200][1])
    late = shuffled[:900] + [("imu" if hasattr(old, "angular_velocity") else "js", old)] + shuffled[900:]
    stream = new_stream(reorder_window_s=0.05)
    got = feed(stream, late)
    assert {r: n for r, n in stream.rejected.items() if n} == {"late": 1}
    np.testing.assert_array_equal([(a.x, a.y, a.psi) for a, _ in got], [(a.x, a.y, a.psi) for a, _ in reference])


def test_a_1khz_imu_burst_is_integrated_like_any_rate():
    """The IMU at 1 kHz for two periods (a driver's burst) in a 200 Hz stream: every sample used,
    the estimates those of the period means."""
    drive = Drive.random(8, PERIOD, seed=41)
    slow = messages(drive, seed=42, on_boundaries=True)
    fast = [(t, m) for t, m in messages(drive, imu_hz=1000.0, seed=43, on_boundaries=True) if t == "imu"]
    def at(m):
        return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
    burst = [(t, m) for t, m in slow if not (t == "imu" and 6.0 < at(m) <= 10.0)] + [(t, m) for t, m in fast if 6.0 < at(m) <= 10.0]
    burst.sort(key=lambda x: at(x[1]))
    stream = new_stream()
    out = feed(stream, burst)
    reference = feed(new_stream(), slow)
    assert sum(stream.rejected.values()) == 0 and accounted(stream)
    for (a, _), (b, _) in zip(out, reference, strict=True):
        assert max(abs(a.x - b.x), abs(a.y - b.y), abs(a.psi - b.psi)) < 1e-9


def test_a_clock_jump_backwards_resets_once_and_warns():
    """The streams restart 14 s back (a bag looping, a clock set back): one reset, WARN, and the
    second run gives the estimates of the first."""
    drive = Drive.random(8, PERIOD, seed=45)
    msgs = messages(drive, seed=46)
    events = []
    stream = new_stream(events)
    first = feed(stream, msgs)
    second = feed(stream, msgs)
    assert stream.counts["resets"] == 1 and [e.kind for e in events].count("reset") == 1
    assert not stream.ok or stream.last_event
    np.testing.assert_array_equal([(a.x, a.y, a.psi) for a, _ in second], [(a.x, a.y, a.psi) for a, _ in first])



@pytest.mark.parametrize("fused", [False, True])
def test_an_imu_without_orientation_is_read_unless_a_heading_is_fused(fused):
    """Some IMU drivers send a zero quaternion with a covariance that is not REP 145's -1: the
    orientation is read only where a heading is fused (fuse_imu_orientation), else ignored."""
    drive = Drive.random(4, PERIOD, seed=47)
    msgs = messages(drive, seed=48)
    for topic, msg in msgs:
        if topic == "imu":
            msg.orientation.x = msg.orientation.y = msg.orientation.z = msg.orientation.w = 0.0
            msg.orientation_covariance = [0.0] * 9
    stream = new_stream(filter_parameters={"fuse_imu_orientation": fused})
    out = feed(stream, msgs)
    n_imu = sum(t == "imu" for t, _ in msgs)
    if fused:
        assert stream.rejected["bad_orientation"] == n_imu and not out
    else:
        assert sum(stream.rejected.values()) == 0 and len(out) == len(drive.yaw) - 1
