"""PeriodIntegrator: sensor-rate wheel and IMU streams become the estimator's period measurements.

The sensor-rate tests build a drive whose truth is known in closed form: wheel rates, steering,
torques, yaw rate and specific force piecewise constant, the wheel angles their integral, with one change per period at an *anchor* stamp ``k T - delta_k`` (delta a
few ms) that every stream samples. Each sample then carries exactly what the backward-hold rule
says it describes (its value over ``(t_prev, t]``; a change strictly between two samples is not
representable by any sample stream), so every period's mean, computed here from the truth's
own integral, must be reproduced to 1e-9 whatever the rates and jitter (the change 1-9 ms before
each boundary makes a wrong split of the straddling sample visible at the 1e-3 level). A truth
stepping exactly at a boundary, between samples, is the one case the samples cannot resolve:
its error is bounded (one test checks the bound).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
import pytest

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.inputs import contract_wheel_angles, key_from_seconds, seconds_from_key
from rover_slip_loc.estimation.periods import (
    IMU_TOPIC,
    REASONS,
    SAMPLE_REASONS,
    WHEEL_TOPIC,
    PeriodIntegrator,
)

T = 2.0  # [s] the period of the sensor-rate tests (short, so that many periods stay cheap)
N = 10  # periods of the sensor-rate drive
TOL = 1e-9


# -- the drive ---------------------------------------------------------------------------------


@dataclass
class Drive:
    """Truth of a drive: segment ``j`` is ``(a_j, a_{j+1}]`` with ``a_0 = -inf``, the anchors
    ``a_1..a_N`` (``a_k = k T - delta_k``) and ``a_{N+1} = +inf``."""

    anchors: np.ndarray  # (N,) [s]
    rates: np.ndarray  # (N+1, 6) [rad/s] per segment
    steer: np.ndarray  # (N+1, 6) [rad]
    torques: np.ndarray  # (N+1, 6) [N m]
    yaw: np.ndarray  # (N+1,) [rad/s]
    force: np.ndarray  # (N+1, 3) [m/s^2] per segment
    angle0: np.ndarray  # (6,) [rad] at t = 0
    heading0: float  # [rad] at t = 0

    @classmethod
    def random(cls, seed: int) -> Drive:
        rng = np.random.default_rng(seed)
        anchors = T * np.arange(1, N + 1) - rng.uniform(0.001, 0.009, N)
        return cls(
            anchors=anchors,
            rates=0.08 + 0.03 * rng.standard_normal((N + 1, 6)),
            steer=0.2 * rng.standard_normal((N + 1, 6)),
            torques=20.0 + 5.0 * rng.standard_normal((N + 1, 6)),
            yaw=0.01 * rng.standard_normal(N + 1),
            force=np.array([0.2, -0.1, 3.7]) + 0.05 * rng.standard_normal((N + 1, 3)),
            angle0=rng.uniform(-3.0, 3.0, 6),
            heading0=0.4,
        )

    def segment(self, t: float) -> int:
        return int(np.searchsorted(self.anchors, t, side="left"))

    def integral(self, values: np.ndarray, lo: float, hi: float) -> np.ndarray:
        """Exact integral of the piecewise-constant ``values`` over ``(lo, hi]``."""
        edges = np.concatenate([[-np.inf], self.anchors, [np.inf]])
        overlap = np.clip(np.minimum(hi, edges[1:]) - np.maximum(lo, edges[:-1]), 0.0, None)
        return overlap @ values

    def angle(self, t: float) -> np.ndarray:
        return self.angle0 + self.integral(self.rates, 0.0, t)

    def heading(self, t: float) -> float:
        return self.heading0 + float(self.integral(self.yaw, 0.0, t))

    def force_at(self, t: float) -> np.ndarray:
        return self.force[self.segment(t)].copy()

    def expected(self, k: int) -> dict[str, np.ndarray | float]:
        """The true period-``k`` values (means over ``((k-1) T, k T]``)."""
        lo, hi = (k - 1) * T, k * T
        return {
            "stamp": hi,
            "wheel_rates": self.integral(self.rates, lo, hi) / T,
            "steer": self.integral(self.steer, lo, hi) / T,
            "wheel_torques": self.integral(self.torques, lo, hi) / T,
            "yaw_rate": float(self.integral(self.yaw, lo, hi)) / T,
            "specific_force": self.integral(self.force, lo, hi) / T,
        }


def stamps(drive: Drive, hz: float, rng: np.random.Generator, horizon: float = N * T + 0.3,
           extra: np.ndarray | None = None) -> np.ndarray:
    """Jittered stamps at ``hz`` (+-30% of the interval), the anchors, ``extra``; none within
    0.1 ms of a period boundary."""
    dt = 1.0 / hz
    base = np.arange(rng.uniform(0.1, 0.9) * dt, horizon, dt)
    base = base + rng.uniform(-0.3, 0.3, base.size) * dt
    if extra is not None:
        base = np.concatenate([base, extra])
    near_anchor = np.min(np.abs(base[:, None] - drive.anchors[None, :]), axis=1) < 1e-4
    near_boundary = np.abs(base / T - np.round(base / T)) * T < 1e-4
    s = np.union1d(base[~near_anchor & ~near_boundary & (base > 0.0)], drive.anchors)
    return s


@dataclass(frozen=True)
class Sample:
    topic: str
    stamp: float
    args: tuple


def wheel_samples(drive: Drive, ts: np.ndarray, *, positions: str = "all", velocity_bias: float = 0.0,
                  torques: bool = True) -> list[Sample]:
    """``positions``: ``"all"``, ``"none"`` (None), ``"some"`` (NaN for wheels 2 and 5)."""
    out = []
    for t in ts:
        j = drive.segment(t)
        pos: np.ndarray | None = drive.angle(t)
        if positions == "none":
            pos = None
        elif positions == "some":
            pos = pos.copy()
            pos[[1, 4]] = np.nan
        out.append(Sample(WHEEL_TOPIC, float(t), (
            float(t), pos, drive.rates[j] + velocity_bias, drive.steer[j].copy(),
            drive.torques[j].copy() if torques else None,
        )))
    return out


def imu_samples(drive: Drive, ts: np.ndarray, *, heading: bool = True) -> list[Sample]:
    return [Sample(IMU_TOPIC, float(t), (float(t), float(drive.yaw[drive.segment(t)]), drive.force_at(t),
                                         drive.heading(t) if heading else None)) for t in ts]


def merged(*streams: list[Sample]) -> list[Sample]:
    """All samples in stamp order (ties: the order of ``streams``)."""
    return sorted((s for stream in streams for s in stream), key=lambda s: s.stamp)


@dataclass
class Run:
    measurements: list[Measurement]
    events: list
    integrator: PeriodIntegrator


def feed(samples: list[Sample], *, timeout: float = 0.5, window: float = 0.0, check_accounting: bool = False) -> Run:
    pi = PeriodIntegrator(T, sensor_timeout_s=timeout, reorder_window_s=window)
    measurements, events = [], []
    for s in samples:
        result = (pi.add_wheels if s.topic == WHEEL_TOPIC else pi.add_imu)(*s.args)
        measurements.extend(result.measurements)
        events.extend(result.events)
        if check_accounting:
            assert_accounted(pi)
    return Run(measurements, events, pi)


def assert_accounted(pi: PeriodIntegrator) -> None:
    for topic in (WHEEL_TOPIC, IMU_TOPIC):
        counted = sum(pi.topic_counts(topic).values())
        assert counted + pi.pending[topic] == pi.received[topic], (topic, pi.topic_counts(topic), pi.pending)


def assert_matches_truth(m: Measurement, drive: Drive, *, torques: bool = True, rate_offset: float = 0.0) -> None:
    k = round(m.stamp / T)
    want = drive.expected(k)
    assert m.stamp == want["stamp"]
    np.testing.assert_allclose(m.wheel_rates, want["wheel_rates"] + rate_offset, rtol=0, atol=TOL)
    np.testing.assert_allclose(m.steer, want["steer"], rtol=0, atol=TOL)
    assert m.yaw_rate == pytest.approx(want["yaw_rate"], rel=0, abs=TOL)
    np.testing.assert_allclose(m.specific_force, want["specific_force"], rtol=0, atol=TOL)
    if torques:
        np.testing.assert_allclose(m.wheel_torques, want["wheel_torques"], rtol=0, atol=TOL)
    else:
        assert m.wheel_torques is None
    assert m.commanded_wheel_rate is None


def stamps_of(run: Run) -> list[float]:
    return [m.stamp for m in run.measurements]


# -- (1) the 60 s contract ---------------------------------------------------------------------


def contract_measurements(n: int, start: float, seed: int, *, heading: bool, torques: bool) -> list[Measurement]:
    """What today's 60 s simulator publishes: one sample per period stamped k 60 s."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        out.append(Measurement(
            stamp=start + 60.0 * k,
            wheel_rates=0.0779 + 0.01 * rng.standard_normal(6),
            steer=0.1 * rng.standard_normal(6),
            yaw_rate=2e-4 + 1e-4 * rng.standard_normal(),
            heading=float(rng.uniform(-math.pi, math.pi)) if heading else None,
            specific_force=np.array([0.2, 0.1, 3.70]) + 0.01 * rng.standard_normal(3),
            wheel_torques=30.0 + rng.standard_normal(6) if torques else None,
        ))
    return out


@pytest.mark.parametrize("imu_first", [False, True])
@pytest.mark.parametrize("start, heading, torques", [(0.0, False, False), (60.0, True, True)])
def test_the_60s_contract_reproduces_its_measurements_exactly(imu_first: bool, start: float, heading: bool, torques: bool) -> None:
    n = 300
    original = contract_measurements(n, start, seed=11, heading=heading, torques=torques)
    angles = contract_wheel_angles(original)  # the simulator's joint positions
    pi = PeriodIntegrator(60.0, sensor_timeout_s=150.0, reorder_window_s=0.0)
    got = []
    for k, m in enumerate(original):
        stamp = seconds_from_key(key_from_seconds(m.stamp))  # what the message parser gives
        calls = [
            lambda: pi.add_wheels(stamp, angles[k], m.wheel_rates, m.steer, m.wheel_torques),
            lambda: pi.add_imu(stamp, m.yaw_rate, m.specific_force, m.heading),
        ]
        if imu_first:
            calls.reverse()
        first, second = calls[0](), calls[1]()
        assert first.measurements == () and first.events == ()
        assert len(second.measurements) == 1 and second.events == ()  # as soon as the pair is complete
        got.append(second.measurements[0])
    for m, o in zip(got, original):
        assert m.stamp == o.stamp
        np.testing.assert_allclose(m.wheel_rates, o.wheel_rates, rtol=1e-12, atol=0)
        np.testing.assert_allclose(m.steer, o.steer, rtol=0, atol=1e-12)
        assert m.yaw_rate == pytest.approx(o.yaw_rate, rel=0, abs=1e-12)
        np.testing.assert_allclose(m.specific_force, o.specific_force, rtol=1e-15, atol=0)  # f T / T: an ulp
        assert m.heading == o.heading
        if torques:
            np.testing.assert_allclose(m.wheel_torques, o.wheel_torques, rtol=0, atol=1e-12)
        else:
            assert m.wheel_torques is None
        m.validate()
    assert pi.counts["used"] == 2 * n and sum(pi.counts.values()) == 2 * n
    assert pi.pending == {WHEEL_TOPIC: 0, IMU_TOPIC: 0}


# -- (2) sensor rate -> period means -----------------------------------------------------------


@pytest.mark.parametrize("seed", [3, 17, 404])
def test_sensor_rate_streams_reproduce_the_period_means(seed: int) -> None:
    drive = Drive.random(seed)
    rng = np.random.default_rng(seed + 1)
    tw, ti = stamps(drive, 50.0, rng), stamps(drive, 200.0, rng)
    run = feed(merged(wheel_samples(drive, tw), imu_samples(drive, ti)))
    # The first period ends at T (both streams start within its first few ms, held back, R10).
    assert stamps_of(run) == [k * T for k in range(1, N + 1)]
    for m in run.measurements:
        assert_matches_truth(m, drive)
        # Heading: the last IMU sample at or before the period end, as it was at its stamp.
        assert m.heading == pytest.approx(drive.heading(ti[ti <= m.stamp][-1]), abs=1e-12)
    assert run.events == []
    assert run.integrator.counts["used"] > 0.9 * (tw.size + ti.size)


def test_a_step_exactly_at_a_boundary_costs_at_most_one_sample_interval() -> None:
    """Not representable (R2): the straddling sample holds one value over both sides. The
    error of a period mean is at most |step| x the straddling interval / T."""
    drive = Drive.random(5)
    drive.anchors = T * np.arange(1, N + 1)  # the changes exactly at the boundaries
    rng = np.random.default_rng(6)
    base = np.arange(0.013, N * T + 0.05, 0.02)
    base = base + rng.uniform(-0.004, 0.004, base.size)
    tw = base[np.abs(base / T - np.round(base / T)) * T > 1e-4]
    ti = np.arange(0.0021, N * T + 0.05, 0.005)
    dt_wheel, dt_imu = 0.028, 0.005  # the longest sample intervals
    run = feed(merged(wheel_samples(drive, tw), imu_samples(drive, ti)))
    assert stamps_of(run) == [k * T for k in range(1, N + 1)]
    worst = 0.0
    for m in run.measurements:
        k = round(m.stamp / T)  # period k holds segment k - 1; the step at its end is to segment k
        want = drive.expected(k)
        end_step = lambda v: np.abs(v[k] - v[k - 1])  # noqa: E731
        start_step = lambda v: np.abs(v[k - 1] - v[k - 2]) if k >= 2 else 0.0 * v[0]  # noqa: E731
        # Held quantities: the straddling sample at the end holds the next value over <= dt.
        assert abs(m.yaw_rate - want["yaw_rate"]) <= end_step(drive.yaw) * dt_imu / T + 1e-12
        assert np.all(np.abs(m.steer - want["steer"]) <= end_step(drive.steer) * dt_wheel / T + 1e-12)
        assert np.all(np.abs(m.specific_force - want["specific_force"]) <= end_step(drive.force) * dt_imu / T + 1e-12)
        # Interpolated angles: the kink's error a b / (a + b) |step| <= dt / 4 |step| at each
        # boundary (the first period's start is held back exactly, its end held like the steer).
        error = np.abs(m.wheel_rates - want["wheel_rates"])
        if k == 1:
            assert np.all(error <= end_step(drive.rates) * dt_wheel / T + 1e-12)
        else:
            assert np.all(error <= (start_step(drive.rates) + end_step(drive.rates)) * dt_wheel / 4 / T + 1e-12)
            worst = max(worst, float(np.max(error)))
    assert worst > 1e-6  # the limitation is real


# -- (3) the same drive at any message rate ----------------------------------------------------


def test_the_same_drive_gives_the_same_periods_at_any_message_rate() -> None:
    drive = Drive.random(42)
    runs = []
    for seed, (wheel_hz, imu_hz) in enumerate([(10.0, 25.0), (50.0, 200.0), (100.0, 1000.0), (37.0, 113.0)]):
        rng = np.random.default_rng(100 + seed)
        samples = merged(wheel_samples(drive, stamps(drive, wheel_hz, rng)), imu_samples(drive, stamps(drive, imu_hz, rng), heading=False))
        if seed % 2:  # the IMU delivered in chunks of 20, 0.1 s late (each topic still in stamp order)
            imu = [s for s in samples if s.topic == IMU_TOPIC]
            arrival = {id(s): imu[min(i // 20 * 20 + 19, len(imu) - 1)].stamp + 0.1 for i, s in enumerate(imu)}
            samples = sorted(samples, key=lambda s: arrival.get(id(s), s.stamp))
        runs.append(feed(samples))
    reference = runs[0].measurements
    assert [m.stamp for m in reference] == [k * T for k in range(1, N + 1)]
    for run in runs:
        assert stamps_of(run) == [m.stamp for m in reference]
        for m, r in zip(run.measurements, reference):
            assert_matches_truth(m, drive)
            np.testing.assert_allclose(m.wheel_rates, r.wheel_rates, rtol=0, atol=TOL)
            assert m.yaw_rate == pytest.approx(r.yaw_rate, abs=TOL)
            assert m.heading is None


# -- (4) velocity-only joints ------------------------------------------------------------------


@pytest.mark.parametrize("positions", ["none", "some"])
def test_joints_without_positions_use_their_time_averaged_velocity(positions: str) -> None:
    drive = Drive.random(8)
    rng = np.random.default_rng(9)
    run = feed(merged(wheel_samples(drive, stamps(drive, 50.0, rng), positions=positions, torques=False),
                      imu_samples(drive, stamps(drive, 200.0, rng))))
    assert stamps_of(run) == [k * T for k in range(1, N + 1)]
    for m in run.measurements:
        assert_matches_truth(m, drive, torques=False)


def test_positions_are_preferred_and_position_only_joints_skip_their_first_period() -> None:
    drive = Drive.random(12)
    rng = np.random.default_rng(13)
    tw, ti = stamps(drive, 50.0, rng), stamps(drive, 200.0, rng)
    # Biased velocities: only the first period (no angle at its start, R3/R10) uses them.
    run = feed(merged(wheel_samples(drive, tw, velocity_bias=0.5), imu_samples(drive, ti)))
    assert_matches_truth(run.measurements[0], drive, rate_offset=0.5)
    for m in run.measurements[1:]:
        assert_matches_truth(m, drive)
    # No velocities at all: the first period has no wheel rate and is skipped, not invented.
    samples = [Sample(s.topic, s.stamp, (s.args[0], s.args[1], None, *s.args[3:])) for s in wheel_samples(drive, tw)]
    run = feed(merged(samples, imu_samples(drive, ti)), check_accounting=True)
    assert stamps_of(run) == [k * T for k in range(2, N + 1)]
    for m in run.measurements:
        assert_matches_truth(m, drive)
    skipped = [e for e in run.events if e.kind == "period_skipped"]
    assert {(e.reason, e.topic, e.stamp) for e in skipped} == {("no_wheel_rate", WHEEL_TOPIC, T), ("no_wheel_rate", IMU_TOPIC, T)}
    assert run.integrator.counts["no_wheel_rate"] == sum(1 for t in np.concatenate([tw, ti]) if t <= T)


# -- (5) out of order --------------------------------------------------------------------------


def test_out_of_order_within_the_window_is_sorted_in_and_beyond_it_counted_late() -> None:
    window = 0.05
    drive = Drive.random(21)
    rng = np.random.default_rng(22)
    tw, ti = stamps(drive, 50.0, rng), stamps(drive, 200.0, rng)
    in_order = merged(wheel_samples(drive, tw), imu_samples(drive, ti))
    reference = feed(in_order, window=window)
    # Delay samples by up to 0.8 x the window (each topic's order scrambled within it).
    delay = {id(s): (rng.uniform(0.0, 0.8 * window) if rng.random() < 0.5 else 0.0) for s in in_order}
    scrambled = sorted(in_order, key=lambda s: s.stamp + delay[id(s)])
    assert any(a.topic == b.topic and a.stamp > b.stamp for a, b in zip(scrambled, scrambled[1:]))
    run = feed(scrambled, window=window, check_accounting=True)
    assert run.events == []
    assert stamps_of(run) == stamps_of(reference) == [k * T for k in range(1, N + 1)]
    for m, r in zip(run.measurements, reference.measurements):
        np.testing.assert_array_equal(m.wheel_rates, r.wheel_rates)
        assert m.yaw_rate == r.yaw_rate
        assert_matches_truth(m, drive)
    # Nothing closes before both streams are a window past the period end (R6).
    pi = PeriodIntegrator(T, sensor_timeout_s=0.5, reorder_window_s=window)
    newest = {WHEEL_TOPIC: -math.inf, IMU_TOPIC: -math.inf}
    for s in scrambled:
        newest[s.topic] = max(newest[s.topic], s.stamp)
        for m in (pi.add_wheels if s.topic == WHEEL_TOPIC else pi.add_imu)(*s.args).measurements:
            assert min(newest.values()) >= m.stamp + window
    # Samples delayed beyond the window (non-anchor ones, so the truth stays representable) are
    # counted late, never sorted in, and the periods stay exact; a repeated stamp is counted too.
    late_ids = {id(s) for s in in_order[200::97] if s.stamp not in drive.anchors}
    arrival = sorted(in_order, key=lambda s: s.stamp + (3 * window if id(s) in late_ids else 0.0))
    j = next(i for i in range(499, len(arrival)) if id(arrival[i]) not in late_ids)
    arrival.insert(j + 1, arrival[j])
    run = feed(arrival, window=window, check_accounting=True)
    late = [e for e in run.events if e.reason == "late"]
    assert len(late) == len(late_ids) and all(e.kind == "sample" for e in late)
    assert [e.reason for e in run.events if e.reason != "late"] == ["repeated_stamp"]
    assert run.integrator.counts["late"] == len(late_ids) and run.integrator.counts["repeated_stamp"] == 1
    for m in run.measurements:
        assert_matches_truth(m, drive)
    assert stamps_of(run) == [k * T for k in range(1, N + 1)]
    # Late by the window even where nothing after it was integrated yet (a hole in the stream).
    imu = imu_samples(drive, ti[(ti <= 7.3) | (ti >= 7.6)])
    wheels = wheel_samples(drive, tw)
    arrival = merged(wheels, imu)
    after = next(i for i, s in enumerate(arrival) if s.topic == IMU_TOPIC and s.stamp >= 7.6)
    arrival.insert(after + 1, imu_samples(drive, np.array([7.4]))[0])
    run = feed(arrival, window=window, check_accounting=True)
    assert [(e.reason, e.topic, e.stamp) for e in run.events] == [("late", IMU_TOPIC, 7.4)]


# -- (6) a stream stops ------------------------------------------------------------------------


@pytest.mark.parametrize("silent, on_boundary", [(IMU_TOPIC, False), (WHEEL_TOPIC, False), ("both", False),
                                                 (IMU_TOPIC, True), (WHEEL_TOPIC, True)])
def test_a_silent_stream_times_out_no_measurement_is_invented_and_it_restarts_cleanly(silent: str, on_boundary: bool) -> None:
    drive = Drive.random(31)
    rng = np.random.default_rng(32)
    tw, ti = stamps(drive, 50.0, rng), stamps(drive, 200.0, rng)
    gap = (5.3, 9.1)
    if on_boundary:  # the first sample after the silence exactly on a boundary: its period (8, 10] is not observed
        gap = (5.3, 10.0)
        tw, ti = np.union1d(tw, [10.0]), np.union1d(ti, [10.0])
    quiet = lambda ts: ts[(ts <= gap[0]) | (ts >= gap[1])]  # noqa: E731
    if silent in (WHEEL_TOPIC, "both"):
        tw = quiet(tw)
    if silent in (IMU_TOPIC, "both"):
        ti = quiet(ti)
    # Biased velocities: only the very first period may use them (a resumed stream uses angles).
    run = feed(merged(wheel_samples(drive, tw, velocity_bias=0.5), imu_samples(drive, ti)), check_accounting=True)
    # Period (4, 6] has no full data, (6, 8] none, (8, 10] is the resumed stream's partial one.
    assert stamps_of(run) == [2.0, 4.0] + [k * T for k in range(6, N + 1)]
    assert_matches_truth(run.measurements[0], drive, rate_offset=0.5)
    for m in run.measurements[1:]:
        assert_matches_truth(m, drive)
    timeouts = [e for e in run.events if e.kind == "sensor_timeout"]
    resumed = [e for e in run.events if e.kind == "sensor_resumed"]
    topics = [WHEEL_TOPIC, IMU_TOPIC] if silent == "both" else [silent]
    assert sorted(e.topic for e in timeouts) == sorted(topics)
    assert sorted(e.topic for e in resumed) == sorted(topics)
    for e in timeouts:
        assert e.topic in e.text
        if silent == "both":  # revealed by the first stamp after the gap (the other's or its own)
            assert e.reason in ("silent", "gap") and e.stamp >= gap[1]
        else:
            last = (tw if silent == WHEEL_TOPIC else ti)[(tw if silent == WHEEL_TOPIC else ti) <= gap[0]][-1]
            assert e.reason == "silent" and last + 0.5 < e.stamp < min(last + 0.5 + 0.02, gap[1])
    for e in resumed:
        assert e.stamp >= gap[1]
    skipped = [e for e in run.events if e.kind == "period_skipped"]
    assert all(4.0 < e.stamp <= 10.0 for e in skipped)
    if silent != "both":
        other = IMU_TOPIC if silent == WHEEL_TOPIC else WHEEL_TOPIC
        assert {e.stamp for e in skipped if e.topic == other} == {6.0, 8.0, 10.0}
        assert all(e.reason == "unpaired" for e in skipped)
    counts = run.integrator.counts
    assert counts["sensor_timeout"] > 0
    assert counts["sensor_timeout"] + counts["unpaired"] == sum(1 for t in np.concatenate([tw, ti]) if 4.0 < t <= 10.0)


def test_a_stream_restarting_far_behind_the_other_is_stale() -> None:
    drive = Drive.random(33)
    rng = np.random.default_rng(34)
    tw, ti = stamps(drive, 50.0, rng), stamps(drive, 200.0, rng)
    samples = merged(wheel_samples(drive, tw), imu_samples(drive, ti[ti <= 5.3]))
    late_imu = imu_samples(drive, ti[(ti > 6.0) & (ti < 6.4)])  # arrives after the wheels reached 8 s
    cut = next(i for i, s in enumerate(samples) if s.stamp > 8.0)
    run = feed(samples[:cut] + late_imu + samples[cut:], check_accounting=True)
    stale = [e for e in run.events if e.reason == "stale"]
    assert len(stale) == len(late_imu) and run.integrator.counts["stale"] == len(late_imu)
    assert not any(e.kind == "sensor_resumed" for e in run.events)
    assert stamps_of(run) == [2.0, 4.0]


def _backlog(samples: list[Sample], lead: str, skew_s: float) -> list[Sample]:
    """The arrival order of a backlog that delivers ``lead`` ``skew_s`` of message time ahead
    of the other topic (what a node sees while a burst drains one topic first)."""
    return sorted(samples, key=lambda x: x.stamp - (skew_s if x.topic == lead else 0.0))


@pytest.mark.parametrize("lead", [WHEEL_TOPIC, IMU_TOPIC])
def test_a_backlog_delivering_one_topic_ahead_is_no_silence_where_arrivals_are_known(lead: str) -> None:
    """R8: with arrival times (both topics arriving all along), one topic 3 s of message time
    ahead of the other (timeout 0.5 s) times nothing out: the same Measurements as in stamp
    order. Without arrival times (a rerun, in log order) that arrival order would lose periods."""
    drive = Drive.random(41)
    rng = np.random.default_rng(42)
    samples = merged(wheel_samples(drive, stamps(drive, 50.0, rng)), imu_samples(drive, stamps(drive, 200.0, rng)))
    ordered = feed(samples)
    late = _backlog(samples, lead, 3.0)
    pi = PeriodIntegrator(T, sensor_timeout_s=0.5, reorder_window_s=0.0)
    got = []
    for i, x in enumerate(late):
        got.extend((pi.add_wheels if x.topic == WHEEL_TOPIC else pi.add_imu)(*x.args, arrival_s=1e-3 * i).measurements)
    assert [m.stamp for m in got] == stamps_of(ordered)
    for a, b in zip(got, ordered.measurements):
        np.testing.assert_array_equal(a.wheel_rates, b.wheel_rates)
        assert a.yaw_rate == b.yaw_rate
    blind = feed(late)  # message time alone: the late topic's first samples are stale, periods lost
    assert len(blind.measurements) < len(ordered.measurements)


def test_a_real_silence_times_out_also_where_arrivals_are_known() -> None:
    """The IMU stops arriving (message time and arrival time both go on for the wheels): timed out."""
    drive = Drive.random(43)
    rng = np.random.default_rng(44)
    ti = stamps(drive, 200.0, rng)
    samples = merged(wheel_samples(drive, stamps(drive, 50.0, rng)), imu_samples(drive, ti[ti < 7.0]))
    pi = PeriodIntegrator(T, sensor_timeout_s=0.5, reorder_window_s=0.0)
    events = []
    for x in samples:
        events.extend((pi.add_wheels if x.topic == WHEEL_TOPIC else pi.add_imu)(*x.args, arrival_s=x.stamp).events)
    assert [e.topic for e in events if e.kind == "sensor_timeout"] == [IMU_TOPIC]


def test_a_gap_shorter_than_the_timeout_is_bridged_across_periods() -> None:
    """A sample describes its whole interval (R2), even one spanning two boundaries: the drive
    is held constant over (a_3, a_5] and neither stream has a sample strictly inside. The period
    (6, 8] that no sample lies in is merged into (8, 10]: one Measurement over (6, 10], nothing
    invented for (6, 8] on its own (the estimator's period is then simply longer)."""
    drive = Drive.random(35)
    for values in (drive.rates, drive.steer, drive.torques, drive.yaw, drive.force):
        values[4] = values[5] = values[3]
    rng = np.random.default_rng(36)
    hole = lambda ts: ts[(ts <= drive.anchors[2]) | (ts >= drive.anchors[4])]  # noqa: E731  (a_3, a_5): ~4 s
    tw, ti = hole(stamps(drive, 50.0, rng)), hole(stamps(drive, 200.0, rng))
    run = feed(merged(wheel_samples(drive, tw), imu_samples(drive, ti, heading=False)), timeout=5.0)
    assert stamps_of(run) == [k * T for k in range(1, N + 1) if k != 4]
    for m in run.measurements:
        assert_matches_truth(m, drive)
    assert run.events == []


def test_the_heading_is_the_latest_one_stamped_in_the_period() -> None:
    drive = Drive.random(37)
    rng = np.random.default_rng(38)
    tw, ti = stamps(drive, 50.0, rng), stamps(drive, 200.0, rng)
    fixes = {float(ti[np.argmin(np.abs(ti - t))]) for t in (1.0, 1.5, 5.2, 11.9)}  # an occasional absolute heading
    imu = [Sample(s.topic, s.stamp, s.args[:3] + ((s.args[3] if s.stamp in fixes else None),))
           for s in imu_samples(drive, ti)]
    run = feed(merged(wheel_samples(drive, tw), imu))
    headings = {m.stamp: m.heading for m in run.measurements}
    latest = {k * T: max((f for f in fixes if (k - 1) * T < f <= k * T), default=None) for k in range(1, N + 1)}
    assert headings == {t: (None if f is None else pytest.approx(drive.heading(f), abs=1e-12)) for t, f in latest.items()}
    assert sum(h is not None for h in headings.values()) == 3  # never repeated into a later period


# -- (7) a 1 kHz burst -------------------------------------------------------------------------


def test_a_dense_imu_burst_is_integrated_exactly() -> None:
    drive = Drive.random(51)
    rng = np.random.default_rng(52)
    burst = np.concatenate([np.arange(3.0003, 3.5, 0.001), np.arange(5.95005, 6.05, 1e-4), np.arange(13.99, 14.01, 1e-5)])
    tw, ti = stamps(drive, 50.0, rng), stamps(drive, 200.0, rng, extra=burst)
    assert ti.size > 500 + 1000 + 2000
    run = feed(merged(wheel_samples(drive, tw), imu_samples(drive, ti)))
    assert stamps_of(run) == [k * T for k in range(1, N + 1)]
    for m in run.measurements:
        assert_matches_truth(m, drive)
    assert run.events == []


# -- (8) every sample accounted for ------------------------------------------------------------


def test_every_sample_is_used_counted_or_pending() -> None:
    drive = Drive.random(61)
    rng = np.random.default_rng(62)
    tw = stamps(drive, 50.0, rng)
    ti = stamps(drive, 200.0, rng)
    tw = tw[(tw > 3.1) & ((tw <= 11.2) | (tw >= 13.4))]  # the IMU starts first; a wheel silence
    samples = merged(wheel_samples(drive, tw), imu_samples(drive, ti))
    bad = [
        Sample(WHEEL_TOPIC, 7.0, (7.0, np.zeros(6), np.zeros(6), np.full(6, np.nan), None)),  # NaN steer
        Sample(WHEEL_TOPIC, 7.0, (7.0, np.zeros(5), np.zeros(6), np.zeros(6), None)),  # wrong shape
        Sample(IMU_TOPIC, math.nan, (math.nan, 0.0, np.array([0.0, 0.0, 9.8]), None)),  # NaN stamp
        Sample(IMU_TOPIC, 8.0, (8.0, math.inf, np.array([0.0, 0.0, 9.8]), None)),  # infinite yaw rate
    ]
    for i, b in enumerate(bad):
        samples.insert(300 + 50 * i, b)
    samples.insert(900, samples[899])  # a repeated stamp
    lagging = next(i for i, s in enumerate(samples) if s.stamp > 9.0)
    samples.insert(lagging, next(s for s in samples if s.stamp > 8.5))  # beyond the window: late
    run = feed(samples, window=0.02, check_accounting=True)
    pi = run.integrator
    counts = pi.counts
    assert set(counts) == set(REASONS)
    assert counts["invalid"] == 4 and counts["repeated_stamp"] == 1 and counts["late"] == 1
    assert counts["unpaired"] > 0 and counts["sensor_timeout"] > 0 and counts["used"] > 0
    assert sum(counts.values()) + sum(pi.pending.values()) == sum(pi.received.values()) == len(samples)
    assert pi.pending[WHEEL_TOPIC] + pi.pending[IMU_TOPIC] > 0  # the open last period
    by_reason = Counter(e.reason for e in run.events if e.kind == "sample")
    assert all(by_reason[r] == counts[r] for r in SAMPLE_REASONS)
    # The IMU-only start (before the wheels' first period) and the wheel silence: no Measurement.
    assert stamps_of(run) == [4.0, 6.0, 8.0, 10.0, 16.0, 18.0, 20.0]
    for m in run.measurements[1:]:
        assert_matches_truth(m, drive)


def test_bad_configuration_is_refused() -> None:
    with pytest.raises(ConfigError):
        PeriodIntegrator(0.0, sensor_timeout_s=1.0, reorder_window_s=0.0)
    with pytest.raises(ConfigError):
        PeriodIntegrator(60.0, sensor_timeout_s=math.nan, reorder_window_s=0.0)
    with pytest.raises(ConfigError):
        PeriodIntegrator(60.0, sensor_timeout_s=1.0, reorder_window_s=1.0)


# -- (9) jumps: strays dropped, a jump of both streams taken (R12) --------------------------------


def _contract_pairs(n: int, start: float = 60.0, seed: int = 41) -> list[Sample]:
    """The 60 s contract's samples of ``n`` periods (positions the integrated rates)."""
    ms = contract_measurements(n, start, seed=seed, heading=False, torques=False)
    dt = np.diff([m.stamp for m in ms], prepend=ms[0].stamp)
    angles = np.cumsum(np.array([m.wheel_rates for m in ms]) * dt[:, None], axis=0)
    out = []
    for m, a in zip(ms, angles):
        out += [Sample(WHEEL_TOPIC, m.stamp, (m.stamp, a, m.wheel_rates, m.steer, None)),
                Sample(IMU_TOPIC, m.stamp, (m.stamp, m.yaw_rate, m.specific_force, None))]
    return out


def _restamped(sample: Sample, stamp: float) -> Sample:
    return Sample(sample.topic, stamp, (stamp, *sample.args[1:]))


def _contract_feed(samples: list[Sample]) -> Run:
    pi = PeriodIntegrator(60.0, sensor_timeout_s=150.0, reorder_window_s=0.0, max_gap_s=300.0)
    measurements, events = [], []
    for s in samples:
        result = (pi.add_wheels if s.topic == WHEEL_TOPIC else pi.add_imu)(*s.args)
        measurements.extend(result.measurements)
        events.extend(result.events)
        assert_accounted(pi)
    return Run(measurements, events, pi)


@pytest.mark.parametrize("offset, reason", [(-1.0, "late"), (-400.0, "late"), (-719.0, "late"), (1e6, "unconfirmed_jump")])
@pytest.mark.parametrize("both", [False, True])
def test_a_stray_sample_or_pair_is_dropped_and_the_periods_are_untouched(offset: float, reason: str, both: bool) -> None:
    """One sample (or a pair on both streams) stamped back or far ahead of the stream, then the
    stream goes on: the strays are counted, every period is the one without them, no reset."""
    clean = _contract_pairs(20)
    strays = [_restamped(s, clean[22].stamp + offset) for s in clean[22:24 if both else 23]]
    run = _contract_feed(clean[:24] + strays + clean[24:])
    reference = _contract_feed(clean)
    assert [m.stamp for m in run.measurements] == [m.stamp for m in reference.measurements]
    for m, r in zip(run.measurements, reference.measurements):
        np.testing.assert_array_equal(m.wheel_rates, r.wheel_rates)
    assert not any(e.kind == "reset" for e in run.events)
    assert run.integrator.counts[reason] == len(strays)


def test_a_jump_back_of_both_streams_that_persists_starts_afresh() -> None:
    """A looping bag: both streams jump back by more than max_gap_s and go on there: one
    ``reset`` event, then the periods of the new run, the same as a fresh integrator's."""
    first = _contract_pairs(12)
    run = _contract_feed(first + first)
    resets = [e for e in run.events if e.kind == "reset"]
    assert len(resets) == 1 and "jumped back" in resets[0].text
    stamps = [m.stamp for m in run.measurements]
    assert stamps == [60.0 * (k + 1) for k in range(12)] * 2
    fresh = _contract_feed(first)
    for m, r in zip(run.measurements[12:], fresh.measurements):
        np.testing.assert_array_equal(m.wheel_rates, r.wheel_rates)


def test_one_stream_alone_cannot_jump() -> None:
    """Only the IMU's clock jumps ahead (and stays there): its samples wait as a jump run, the
    wheels' periods then have no IMU (skipped), nothing is taken from the jumped clock."""
    clean = _contract_pairs(12)
    jumped = [_restamped(s, s.stamp + 1e6) if s.topic == IMU_TOPIC and s.stamp > 300.0 else s for s in clean]
    run = _contract_feed(jumped)
    assert all(m.stamp <= 300.0 for m in run.measurements)
    assert not any(e.kind == "reset" for e in run.events)
    assert run.integrator.pending[IMU_TOPIC] == 7  # the jump run, waiting


def test_a_stream_whose_first_sample_was_a_stray_rejoins_the_other() -> None:
    """The wheels' very first sample is stamped far ahead: once their next two samples agree with
    the IMU's timeline, the wheels restart there; the stray is counted, the periods follow."""
    clean = _contract_pairs(10)
    stray = _restamped(clean[0], 5e5)
    run = _contract_feed([stray] + clean)
    assert [m.stamp for m in run.measurements][-8:] == [60.0 * k for k in range(3, 11)]
    assert not any(e.kind == "reset" for e in run.events)


def test_a_common_gap_of_whole_periods_is_one_longer_period() -> None:
    """The 60 s contract with periods 4-6 lost on both streams (a gap within max_gap_s): one
    Measurement at 420 s whose rates are the mean over (240, 420] (its angle increment / 180 s),
    nothing invented for the lost periods."""
    clean = _contract_pairs(10)
    kept = [s for s in clean if not 240.0 < s.stamp < 420.0]
    run = _contract_feed(kept)
    assert [m.stamp for m in run.measurements] == [60.0, 120.0, 180.0, 240.0, 420.0, 480.0, 540.0, 600.0]
    after = run.measurements[4]
    a0, a1 = kept[6].args[1], kept[8].args[1]  # the wheels' angles at 240 s and 420 s
    np.testing.assert_allclose(after.wheel_rates, (a1 - a0) / 180.0, rtol=1e-12)


def test_the_open_measurement_is_the_period_so_far() -> None:
    """Mid-period, ``open_measurement`` holds the drive's exact means over what each stream has
    integrated: the wheels' over ``(start, newest wheel stamp]`` (rates from the angles,
    steering and torques averaged), the IMU's over ``(start, newest IMU stamp]``, the heading
    the latest; stamped with the newest wheel sample. None unless both streams are in the period."""
    drive = Drive.random(41)
    rng = np.random.default_rng(42)
    samples = merged(wheel_samples(drive, stamps(drive, 50.0, rng)), imu_samples(drive, stamps(drive, 200.0, rng)))
    pi = PeriodIntegrator(T, sensor_timeout_s=0.5, reorder_window_s=0.0)
    newest = {WHEEL_TOPIC: -math.inf, IMU_TOPIC: -math.inf}
    checked = missing = 0
    for s in samples:
        (pi.add_wheels if s.topic == WHEEL_TOPIC else pi.add_imu)(*s.args)
        newest[s.topic] = s.stamp
        if newest[WHEEL_TOPIC] == -math.inf:
            continue
        start = T * math.floor(newest[WHEEL_TOPIC] / T)
        m = pi.open_measurement()
        if start < T or newest[WHEEL_TOPIC] == start:  # the first period (held back, R10); a boundary
            continue
        if not start < newest[IMU_TOPIC] < start + T:  # the IMU not (yet, or no longer) in this period
            assert m is None
            missing += 1
            continue
        t_w, t_m = newest[WHEEL_TOPIC], newest[IMU_TOPIC]
        assert m.stamp == t_w
        np.testing.assert_allclose(m.wheel_rates, drive.integral(drive.rates, start, t_w) / (t_w - start), rtol=0, atol=TOL)
        np.testing.assert_allclose(m.steer, drive.integral(drive.steer, start, t_w) / (t_w - start), rtol=0, atol=TOL)
        np.testing.assert_allclose(m.wheel_torques, drive.integral(drive.torques, start, t_w) / (t_w - start), rtol=0, atol=TOL)
        assert m.yaw_rate == pytest.approx(float(drive.integral(drive.yaw, start, t_m)) / (t_m - start), rel=0, abs=TOL)
        np.testing.assert_allclose(m.specific_force, drive.integral(drive.force, start, t_m) / (t_m - start), rtol=0, atol=TOL)
        assert m.heading == pytest.approx(drive.heading(t_m), abs=TOL)
        checked += 1
    assert checked > 0.9 * (N - 1) * T * 250 and missing > 0
