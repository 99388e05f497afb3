"""Sensor-rate wheel and IMU streams integrated into the estimator's period measurements (METHOD §7).

The estimators step once per sample period ``T`` (60 s in the paper) on a :class:`Measurement`
that describes the period ``(t_{k-1}, t_k]``; real encoders and IMUs publish at 10-400 Hz with
their own, jittered stamps. :class:`PeriodIntegrator` takes the already-parsed samples of the two
streams (``joint_states``: :meth:`PeriodIntegrator.add_wheels`; ``imu/data``:
:meth:`PeriodIntegrator.add_imu`; parsing ROS messages is another module's job, nothing here
imports rclpy or a message package) and returns, per call, the :class:`Measurement` s it could
close and what happened (:class:`PeriodResult`, :class:`Event`). All times are message time [s].

Rules
-----
R1 Period grid. Periods end at multiples of ``T``: period ``k`` is ``((k-1) T, k T]`` and its
   Measurement is stamped ``k T``, whatever the message rates, so the same drive gives the same
   periods at any rate. A stamp within ``STAMP_TOLERANCE_S`` (+ 4 ulp) of a multiple of ``T`` is
   snapped onto it (nanosecond stamps of a boundary then land on it exactly).
R2 Sample semantics (backward zero-order hold). A sample stamped ``t`` describes the interval
   ``(t_prev, t]`` since the previous sample of its stream. The integral of a held quantity over
   a period is ``sum_i x_i |(t_{i-1}, t_i] ∩ period|``: a sample whose interval straddles a
   boundary is split there; its mean is that integral / ``T``. The co-stamped 60 s contract of
   :mod:`~rover_slip_loc.estimation.inputs` (one JointState and one Imu per period, both stamped
   ``k T``) is the case of one sample per period: it reproduces exactly the values it carries.
   A period that no sample of a stream lies in (a gap of whole periods, within ``max_gap_s``)
   is merged into the next one that has a sample: one record whose means are over both, so
   nothing is invented for the gap and the estimator's next period is simply longer.
R3 Wheel rates (rad/s). From the drive angles: ``(theta(k T) - theta((k-1) T)) / T``, each
   boundary angle interpolated linearly between the two samples around the boundary (exact at a
   sample on the boundary): the period's true mean rate at any message rate or jitter (the angle
   between two samples is the straight line R2 implies). A wheel whose angle at either boundary
   is unknown (``positions`` None or NaN for that joint in a sample around it, the first period
   of a stream) takes its ``velocity`` averaged by R2. A wheel with neither (NaN velocity in a
   sample of the period too) makes the period unusable: skipped, ``no_wheel_rate``. Angles are
   continuous (unwrapped), as the contract's cumulative joint position is.
R4 Steering angles (rad): averaged by R2. Torques (N m): averaged by R2 when every sample of the
   period has all six (finite), else ``None``.
R5 Gyro yaw rate (rad/s) and specific force (m/s^2, body frame): integrated over the period by
   R2 and divided by ``T`` (their means; the mean specific force is the period's tilt, and
   averaging takes the accelerometer's per-sample noise down with the rate). Heading (rad): the
   latest one stamped in the period ``((k-1) T, k T]``, else ``None`` (an older heading is not
   repeated: the estimator would fuse one fix many times).
R6 Closing. A period closes when each stream has a *committed* sample at or beyond its end.
   With ``reorder_window_s = 0`` a sample is committed on arrival (a contract pair closes its
   period as soon as its second message arrives, whichever topic comes first); otherwise once
   its stream's newest stamp is ``reorder_window_s`` past it, so that no period closes while a
   sample that could be sorted into it can still arrive.
R7 Order. A sample older than the newest of its stream by at most ``reorder_window_s`` (and
   newer than the last committed one) is sorted in. An older one is counted ``late``; a stamp
   equal to the newest, to a buffered one or to the last committed one is ``repeated_stamp``.
   Nothing is silently dropped (R11).
R8 Timeout. A stream is timed out when the other stream has gone on more than
   ``sensor_timeout_s`` past its newest stamp with a sample in between (the first sample after a
   gap of both is not that) and, where the caller gives arrival times (``arrival_s``: the node
   passes its monotonic clock; a bag rerun none), nothing of it has arrived for
   ``sensor_timeout_s`` either (a backlog that delivers one topic ahead of the other is no
   silence: the leading topic's periods wait for the other), or when its own next sample is more than ``max_gap_s`` after its
   previous one (an own gap, e.g. a gap in a bag): event ``sensor_timeout`` naming the topic;
   its open period is abandoned.
   Nothing is invented for it: the periods it does not provide are skipped (``period_skipped``
   events, no Measurement; the estimator downstream sees a gap, which it handles). A sample of a
   timed-out (or never started) stream that is more than ``sensor_timeout_s`` older than the
   other stream's newest stamp is ``stale`` (it could only restart the stream behind the other).
   ``sensor_timeout_s`` must exceed each stream's message interval (60 s for the contract).
R9 Resume (choice: skip the partial period). A stream that resumes after a timeout restarts
   with no history: the period in which its first new sample lies is partial and skipped (its
   samples counted ``sensor_timeout``); the first period after the resume is the next one,
   observed over its whole length, and its wheel angles at both boundaries are known (the first
   new sample is at or before its start), so R3's angle increments apply to it.
R10 Start. The very first sample of a stream is held back to the start of its period (the one
   sample describes ``((k-1) T, t]``), so the first period a stream provides is the one its
   first sample lies in (for the contract: the first sample's own period, exactly its values),
   with velocities for its wheel rates (R3). The first Measurement emitted is for the first
   period both streams provide (:attr:`PeriodIntegrator.first_sample_s` says when the first
   sample came: a consumer may start the estimator there, at that period's start, where the
   first samples lie inside it; the 60 s contract's lie on its end). Periods of one stream
   that the other does not provide (it started later, it timed out) are skipped, ``unpaired``.
R12 Jumps. A sample more than ``max_gap_s`` behind its stream's newest stamp, or more than
   that ahead of both streams' newest (a stream resuming after a silence is not ahead of the
   other), waits in its stream's *jump run*; a later sample that follows the run (within
   ``max_gap_s``, increasing) joins it, any other sample of the stream drops it (counted
   ``late`` behind, ``unconfirmed_jump`` ahead). So one stray sample, or one stray pair on both
   streams, changes nothing. A run is taken once it persists (two samples) on both streams,
   their starts within ``max_gap_s``: ahead (an outage of both), both are integrated on (R8,
   R9); behind (a looping bag), both streams start afresh from their runs (event ``reset``;
   what waited from before the jump is counted ``unpaired``). A stream alone never moves the
   time, except back onto the other stream's timeline (its own first samples were strays far
   ahead): it alone restarts there. A run holds at most :data:`MAX_JUMP_RUN` samples.
R11 Accounting. Every sample received is exactly one of: used (it lies in a period that became a
   Measurement), counted by a reason (:data:`REASONS`), or pending (:attr:`PeriodIntegrator.pending`:
   in the reorder buffer, in the open period, or in a closed period waiting for the other
   stream). A sample is attributed to the period containing its stamp.

Cost: one sample is a few float-tuple operations (no per-sample numpy arrays), and each period
keeps running integrals, so the per-sample cost does not depend on the rate or ``T``.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.propagation import OpenPeriod

WHEEL_TOPIC = "joint_states"
IMU_TOPIC = "imu/data"

STAMP_TOLERANCE_S = 1e-9
"""A stamp this close [s] (plus 4 ulp) to a multiple of the period is snapped onto it (R1)."""

SAMPLE_REASONS = ("invalid", "late", "repeated_stamp", "stale", "unconfirmed_jump")
"""Reasons a single sample is not used (R7, R8; ``invalid``: wrong shape, non-finite stamp,
steer, yaw rate or specific force, or an infinite position, velocity or torque)."""

PERIOD_REASONS = ("unpaired", "sensor_timeout", "no_wheel_rate")
"""Reasons the samples of a whole period are not used (R3, R8-R10)."""

REASONS = ("used",) + SAMPLE_REASONS + PERIOD_REASONS
"""The keys of :attr:`PeriodIntegrator.counts` (``used`` is not a rejection)."""

JUMP_PERSISTS = 2
"""Samples a stream's jump run needs before the jump counts as persisting (R12): one is a stray."""

MAX_JUMP_RUN = 4096
"""Samples a stream's jump run holds at most while it waits for the other stream (R12)."""

_NAN6 = (math.nan,) * 6
_ZERO18 = [0.0] * 18
_INF = math.inf
_NINF = -math.inf


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened to a sample, a period or a stream.

    ``kind``: ``"sample"`` (one sample counted by ``reason``: one of :data:`SAMPLE_REASONS`),
    ``"period_skipped"`` (a period of ``topic`` not emitted; ``reason`` one of
    :data:`PERIOD_REASONS`), ``"sensor_timeout"`` (``topic`` timed out; ``reason`` ``"silent"``:
    the other stream went on, or ``"gap"``: its own stamps jumped) or ``"sensor_resumed"``
    (``reason`` ``"resumed"``). ``stamp`` [s]: the sample's stamp, the period's end, or the stamp
    that revealed the timeout."""

    kind: str
    reason: str
    topic: str
    stamp: float
    text: str


@dataclass(frozen=True, slots=True)
class PeriodResult:
    """What one ``add_*`` call produced: the Measurements it closed, in time order, the number of
    samples (both topics) each was integrated from, and its events."""

    measurements: tuple[Measurement, ...] = ()
    events: tuple[Event, ...] = ()
    samples: tuple[int, ...] = ()


_EMPTY = PeriodResult()


class _InvalidSample(Exception):
    pass


def _floats(values: Any, n: int, name: str) -> list[float]:
    """``values`` as a list of ``n`` floats (no numpy array kept)."""
    if type(values) is np.ndarray:
        if values.shape != (n,):
            raise _InvalidSample(f"{name} has shape {values.shape}; expected ({n},)")
        out = values.tolist()
    else:
        out = [float(v) for v in values]
        if len(out) != n:
            raise _InvalidSample(f"{name} has {len(out)} values; expected {n}")
    return out


def _no_inf(values: list[float], name: str) -> None:
    if _INF in values or _NINF in values:
        raise _InvalidSample(f"{name} holds an infinite value: {values}")


def _finite(values: list[float], name: str) -> None:
    if not all(map(math.isfinite, values)):
        raise _InvalidSample(f"{name} holds a non-finite value: {values}")


class _Stream:
    """One topic's reorder buffer, run state, open period and closed periods (base class).

    ``records``: closed periods ``(k, samples, values)`` waiting for the other stream, in
    increasing ``k``. ``n``: samples attributed to the open period ``k`` (end ``end``)."""

    def __init__(self, topic: str, period: float) -> None:
        self.topic = topic
        self.T = period
        self.newest = _NINF  # newest accepted stamp [s]
        self.last = _NINF  # last committed stamp [s]
        self.buffer: list[tuple[float, Any]] = []  # accepted, not committed, sorted by stamp
        self.running = False
        self.started = False
        self.k = 0
        self.end = _INF
        self.n = 0
        self.partial = False
        self.records: deque[tuple[int, int, Any]] = deque()
        self.jump: list[tuple[float, Any]] = []  # samples that jumped from the stream, in arrival order (R12)
        self.received = 0
        self.arrival = _NINF  # when its last sample arrived [s, monotonic], where the caller says (R8)
        self.first_arrival = _NINF
        self.counts = dict.fromkeys(REASONS, 0)
        self.span = 1  # periods the open period covers (R2: periods without a sample merge)

    def _extend(self) -> None:
        """No sample lies in the open period: it merges into the next one (R2), whose means are
        then over both (the estimator's next period is simply longer)."""
        self.k += 1
        self.end = self.k * self.T
        self.span += 1

    def period_of(self, s: float) -> int:
        """Index ``k`` of the period ``((k-1) T, k T]`` holding the (snapped) stamp ``s``."""
        q = s / self.T
        k = round(q)
        return k if k * self.T == s else math.ceil(q)

    def pending(self) -> int:
        return len(self.buffer) + self.n + sum(r[1] for r in self.records) + len(self.jump)

    def end_run(self) -> None:
        """Abandon the open period (R8): its samples are counted ``sensor_timeout``."""
        self.counts["sensor_timeout"] += self.n
        self.n = 0
        self.running = False

    def begin(self, s: float, payload: Any, resumed: bool) -> None:
        """Start a run with its first sample: held back to its period's start (R10), or after a
        timeout (R9) opening the next full period (the sample on a boundary: its own period is
        not observed) or a partial one that will be skipped."""
        k = self.period_of(s)
        self.running = self.started = True
        if not resumed:
            self._open(k)
            self.n = 1
            self._first(s, payload, "hold", s - (k - 1) * self.T)
        elif k * self.T == s:
            self.counts["sensor_timeout"] += 1
            self._open(k + 1)
            self._first(s, payload, "boundary", 0.0)
        else:
            self._open(k)
            self.partial = True
            self.n = 1
            self._first(s, payload, "partial", 0.0)

    def _open(self, k: int) -> None:
        raise NotImplementedError

    def _first(self, s: float, payload: Any, mode: str, hold: float) -> None:
        """The run's first sample ``s`` in the open period: ``mode`` ``"hold"`` (held over the
        ``hold`` [s] before it), ``"boundary"`` (at the open period's start) or ``"partial"``."""
        raise NotImplementedError

    def advance(self, s: float, payload: Any) -> None:
        raise NotImplementedError

    def _close(self, end: Any) -> None:
        """Close the open period with the stream's value ``end`` at its end: its record (R2-R5),
        unless no sample of the stream lies in it (then it merges into the next, R2) or it is a
        resumed stream's partial one (R9)."""
        if self.n == 0 and not self.partial:
            self._extend()
            return
        if self.partial:
            self.counts["sensor_timeout"] += self.n
        else:
            self.records.append((self.k, self.n, self._values(end)))
        self._next(end)

    def _values(self, end: Any) -> tuple:
        raise NotImplementedError

    def _next(self, end: Any) -> None:
        raise NotImplementedError


class _WheelStream(_Stream):
    """Payload ``(positions (6) [rad] NaN = unknown, held (18): velocities [rad/s], steer [rad],
    torques [N m])``; ``acc`` the running R2 integrals of ``held`` over the open period, ``a0``
    the drive angles at its start (NaN: unknown)."""

    def __init__(self, topic: str, period: float) -> None:
        super().__init__(topic, period)
        self.acc: list[float] = list(_ZERO18)
        self.a0: Sequence[float] = _NAN6
        self.p_prev: Sequence[float] = _NAN6

    def _open(self, k: int, angles: Sequence[float] = _NAN6) -> None:
        self.k = k
        self.end = k * self.T
        self.acc = list(_ZERO18)
        self.a0 = angles
        self.n = 0
        self.span = 1
        self.partial = False

    def _first(self, s: float, payload: Any, mode: str, hold: float) -> None:
        pos, held = payload
        self.p_prev = pos
        if mode == "hold":
            self.acc = [z * hold for z in held]
            if s == self.end:
                self._close(pos)
        elif mode == "boundary":
            self.a0 = pos

    def advance(self, s: float, payload: Any) -> None:
        pos, held = payload
        t0 = t = self.last
        end = self.end
        while s >= end:
            dt = end - t
            self.acc = [a + z * dt for a, z in zip(self.acc, held)]
            if s == end:
                self.n += 1
                self._close(pos)
                self.p_prev = pos
                return
            w = (end - t0) / (s - t0)
            self._close([a + (b - a) * w for a, b in zip(self.p_prev, pos)])
            t, end = end, self.end
        dt = s - t
        self.acc = [a + z * dt for a, z in zip(self.acc, held)]
        self.n += 1
        self.p_prev = pos

    def _values(self, angles: Sequence[float]) -> tuple:
        """The closed period's ``(rates, steer, torques)`` from the drive angles ``angles`` at its
        end (R3, R4)."""
        T, acc, a0 = self.T * self.span, self.acc, self.a0
        rates: list[float] | None = []
        for i in range(6):
            r = (angles[i] - a0[i]) / T
            if r != r:
                r = acc[i] / T
                if r != r:
                    rates = None
                    break
            rates.append(r)
        steer = [a / T for a in acc[6:12]]
        torques: list[float] | None = [a / T for a in acc[12:18]]
        if any(x != x for x in torques):
            torques = None
        return rates, steer, torques

    def _next(self, angles: Sequence[float]) -> None:
        self._open(self.k + 1, angles)


class _ImuStream(_Stream):
    """Payload ``(yaw_rate [rad/s], specific_force (3) [m/s^2], heading [rad] or None)``;
    ``acc`` the running R2 integrals of the yaw rate and the specific force over the open period
    ``[rad, m/s, m/s, m/s]``."""

    def __init__(self, topic: str, period: float) -> None:
        super().__init__(topic, period)
        self.acc = [0.0] * 4
        self.heading: float | None = None

    def _open(self, k: int) -> None:
        self.k = k
        self.end = k * self.T
        self.acc = [0.0] * 4
        self.heading = None
        self.n = 0
        self.span = 1
        self.partial = False

    def _first(self, s: float, payload: Any, mode: str, hold: float) -> None:
        held, heading = payload
        if mode == "hold":
            self.acc = [z * hold for z in held]
            self.heading = heading
            if s == self.end:
                self._close(None)
        elif mode == "partial":
            self.heading = heading

    def advance(self, s: float, payload: Any) -> None:
        held, heading = payload
        t = self.last
        end = self.end
        while s >= end:
            dt = end - t
            self.acc = [a + z * dt for a, z in zip(self.acc, held)]
            if s == end:
                self.n += 1
                if heading is not None:
                    self.heading = heading
                self._close(None)
                return
            self._close(None)
            t, end = end, self.end
        dt = s - t
        self.acc = [a + z * dt for a, z in zip(self.acc, held)]
        self.n += 1
        if heading is not None:
            self.heading = heading

    def _values(self, _: None) -> tuple:
        """The closed period's ``(yaw rate, specific force, heading)`` (R5)."""
        T = self.T * self.span
        yaw, fx, fy, fz = self.acc
        return yaw / T, (fx / T, fy / T, fz / T), self.heading

    def _next(self, _: None) -> None:
        self._open(self.k + 1)


class PeriodIntegrator:
    """Asynchronous wheel and IMU samples in, period :class:`Measurement` s out (rules R1-R12 of
    the module docstring).

    ``sample_period_s`` [s]: the estimator's period ``T`` (> 0). ``sensor_timeout_s`` [s]: a
    stream silent for longer (in message time) is timed out (R8); must exceed each stream's
    message interval. ``reorder_window_s`` [s]: how far behind its stream's newest stamp a
    sample is still sorted in (R6, R7); 0 commits on arrival; must be below the timeout.
    ``max_gap_s`` [s] (default ``sensor_timeout_s``): the longest own gap of a stream that is
    bridged (R2, R8), and the distance beyond which a sample is a jump (R12).
    Raises :class:`~rover_slip_loc.errors.ConfigError` for values out of range."""

    def __init__(self, sample_period_s: float, *, sensor_timeout_s: float, reorder_window_s: float,
                 max_gap_s: float | None = None) -> None:
        max_gap_s = sensor_timeout_s if max_gap_s is None else max_gap_s
        for name, value in (("sample_period_s", sample_period_s), ("sensor_timeout_s", sensor_timeout_s), ("max_gap_s", max_gap_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name} = {value!r}: must be finite and > 0 [s]")
        if not (math.isfinite(reorder_window_s) and 0.0 <= reorder_window_s < sensor_timeout_s):
            raise ConfigError(
                f"reorder_window_s = {reorder_window_s!r}: must be >= 0 and below sensor_timeout_s = {sensor_timeout_s!r} [s]"
            )
        self.sample_period_s = float(sample_period_s)
        self.sensor_timeout_s = float(sensor_timeout_s)
        self.reorder_window_s = float(reorder_window_s)
        self.max_gap_s = float(max_gap_s)
        self._wheels = _WheelStream(WHEEL_TOPIC, self.sample_period_s)
        self._imu = _ImuStream(IMU_TOPIC, self.sample_period_s)
        self._measurements: list[Measurement] = []
        self._samples: list[int] = []  # samples integrated into each of _measurements
        self._events: list[Event] = []
        self._now: float | None = None  # the arrival time of the sample being added (R8)
        self.first_sample_s: float | None = None
        """The stamp [s] of the first sample integrated (either stream) since the start or the last
        jump back of both (R10, R12), None before."""

    # -- inputs -------------------------------------------------------------------------------

    def add_wheels(
        self,
        stamp: float,
        positions: np.ndarray | Sequence[float] | None,
        velocities: np.ndarray | Sequence[float] | None,
        steer: np.ndarray | Sequence[float],
        torques: np.ndarray | Sequence[float] | None = None,
        *,
        arrival_s: float | None = None,
    ) -> PeriodResult:
        """One ``joint_states`` sample stamped ``stamp`` [s], wheels 1L, 1R, 2L, 2R, 3L, 3R:
        ``positions`` (6,) drive angles [rad] (None, or NaN for a joint, where there is no
        position), ``velocities`` (6,) drive rates [rad/s] (None or NaN likewise), ``steer``
        (6,) steering angles [rad] (finite), ``torques`` (6,) drive torques [N m] or None.
        ``arrival_s``: when it arrived [s] on a monotonic clock (R8), or None."""
        w = self._wheels
        self._arrived(w, arrival_s)
        try:
            pos = _NAN6 if positions is None else _floats(positions, 6, "positions")
            vel = list(_NAN6) if velocities is None else _floats(velocities, 6, "velocities")
            st = _floats(steer, 6, "steer")
            tq = list(_NAN6) if torques is None else _floats(torques, 6, "torques")
            _finite(st, "steer")
            _no_inf(pos, "positions")
            _no_inf(vel, "velocities")
            _no_inf(tq, "torques")
            s = float(stamp)
            if not math.isfinite(s):
                raise _InvalidSample(f"stamp {stamp!r} is not finite")
        except (_InvalidSample, TypeError, ValueError) as exc:
            return self._reject(w, stamp, "invalid", f"{w.topic}: {exc}")
        return self._add(w, self._imu, s, (pos, vel + st + tq))

    def add_imu(
        self,
        stamp: float,
        yaw_rate: float,
        specific_force: np.ndarray | Sequence[float],
        heading: float | None = None,
        *,
        arrival_s: float | None = None,
    ) -> PeriodResult:
        """One ``imu/data`` sample stamped ``stamp`` [s]: ``yaw_rate`` [rad/s] about body z
        (base_link), ``specific_force`` (3,) [m/s^2] body frame, ``heading`` [rad] (absolute,
        from +X, CCW) or None (no heading sensor). ``arrival_s`` as for :meth:`add_wheels`."""
        m = self._imu
        self._arrived(m, arrival_s)
        try:
            f = _floats(specific_force, 3, "specific_force")
            _finite(f, "specific_force")
            s, r = float(stamp), float(yaw_rate)
            if not (math.isfinite(s) and math.isfinite(r)):
                raise _InvalidSample(f"stamp {stamp!r} or yaw_rate {yaw_rate!r} is not finite")
            h = None if heading is None else float(heading)
            if h is not None and not math.isfinite(h):
                raise _InvalidSample(f"heading {heading!r} is not finite (None when there is none)")
        except (_InvalidSample, TypeError, ValueError) as exc:
            return self._reject(m, stamp, "invalid", f"{m.topic}: {exc}")
        return self._add(m, self._wheels, s, ((r, f[0], f[1], f[2]), h))

    # -- the open period ----------------------------------------------------------------------

    def open_period(self) -> OpenPeriod | None:
        """What the wheels have integrated of the one period both streams have open, or None when
        they are not in the same period, a stream is not running (not started, timed out,
        resuming) or a closed period still waits for its partner.

        Wheel rates from the drive angles as R3 (the increment since the period's start over the
        time since, where both angles are known), else the mean velocity (R2). Samples in the
        reorder window are not yet integrated."""
        start = self._open_start()
        if start is None:
            return None
        w = self._wheels
        tau = w.last - start
        rates = np.empty(6)
        for i in range(6):
            r = (w.p_prev[i] - w.a0[i]) / tau
            rates[i] = r if r == r else w.acc[i] / tau
        if np.isnan(rates).any():
            return None
        return OpenPeriod(start, w.last, rates)

    def open_measurement(self) -> Measurement | None:
        """The open period's :class:`Measurement` so far, when :meth:`open_period` has one and the
        IMU has a sample in it too: every mean of R3-R5 over what each stream has integrated
        (the wheels' over ``(start, wheel_stamp]``, the IMU's over ``(start, its newest]``, a
        few milliseconds apart at sensor rate), stamped with the newest wheel sample; the heading
        the latest in it. What the period's Measurement would be if it ended there."""
        so_far = self.open_period()
        m = self._imu
        if so_far is None or m.last <= so_far.start:
            return None
        tau, tau_imu = so_far.wheel_stamp - so_far.start, m.last - so_far.start
        acc = self._wheels.acc
        torques = np.array(acc[12:18]) / tau
        yaw, fx, fy, fz = m.acc
        return Measurement(
            stamp=so_far.wheel_stamp,
            wheel_rates=so_far.wheel_rates,
            steer=np.array(acc[6:12]) / tau,
            yaw_rate=yaw / tau_imu,
            heading=m.heading,
            specific_force=np.array([fx, fy, fz]) / tau_imu,
            wheel_torques=None if np.isnan(torques).any() else torques,
        )

    def _open_start(self) -> float | None:
        """The start [s] of the one period both streams have open and the wheels have a sample
        in, or None (see :meth:`open_period`)."""
        w, m = self._wheels, self._imu
        if not (w.running and m.running) or w.partial or m.partial or w.records or m.records or w.k != m.k:
            return None
        start = (w.k - w.span) * self.sample_period_s
        if start != (m.k - m.span) * self.sample_period_s or w.last <= start:
            return None
        return start

    # -- accounting ---------------------------------------------------------------------------

    @property
    def used(self) -> int:
        """Samples of both topics used (``counts["used"]``, without building the dict)."""
        return self._wheels.counts["used"] + self._imu.counts["used"]

    @property
    def counts(self) -> dict[str, int]:
        """Samples of both topics by :data:`REASONS` (``used`` included)."""
        return {r: self._wheels.counts[r] + self._imu.counts[r] for r in REASONS}

    def topic_counts(self, topic: str) -> dict[str, int]:
        """Samples of ``topic`` (:data:`WHEEL_TOPIC` or :data:`IMU_TOPIC`) by :data:`REASONS`."""
        return dict(self._stream(topic).counts)

    @property
    def pending(self) -> dict[str, int]:
        """Samples per topic neither used nor counted yet (reorder buffer, open period, closed
        periods waiting for the other topic)."""
        return {s.topic: s.pending() for s in (self._wheels, self._imu)}

    @property
    def received(self) -> dict[str, int]:
        """Samples per topic passed to ``add_*`` (R11: ``= counts + pending`` per topic)."""
        return {s.topic: s.received for s in (self._wheels, self._imu)}

    def _stream(self, topic: str) -> _Stream:
        for s in (self._wheels, self._imu):
            if s.topic == topic:
                return s
        raise KeyError(f"unknown topic {topic!r}; expected {WHEEL_TOPIC!r} or {IMU_TOPIC!r}")

    # -- the machinery ------------------------------------------------------------------------

    def _arrived(self, st: _Stream, arrival_s: float | None) -> None:
        st.received += 1
        self._now = arrival_s
        if arrival_s is not None and st.first_arrival == _NINF:
            st.first_arrival = arrival_s

    def _silent(self, st: _Stream, other: _Stream) -> bool:
        """R8: nothing of ``st`` arrived for ``sensor_timeout_s`` before the sample being added
        (always true without arrival times); a stream that never arrived has been waited for
        since the other's first arrival."""
        if self._now is None:
            return True
        return self._now - max(st.arrival, other.first_arrival) > self.sensor_timeout_s

    def _add(self, st: _Stream, other: _Stream, s: float, payload: Any) -> PeriodResult:
        T = self.sample_period_s
        b = round(s / T) * T
        if s != b and abs(s - b) <= STAMP_TOLERANCE_S + 4.0 * math.ulp(b):
            s = b
        # A jump: more than max_gap_s behind its own stream, or ahead of both (a stream resuming
        # after a silence is not ahead of the other).
        if st.newest != _NINF and (s < st.newest - self.max_gap_s or s > max(st.newest, other.newest) + self.max_gap_s):
            self._jumped(st, other, s, payload)
        else:
            if st.jump:
                self._drop_jump(st, f"{st.topic} went on at {s:.6f} s")
            self._accept(st, other, s, payload)
        if self._now is not None:
            st.arrival = self._now  # after the sample: _silent(st) sees the arrival before it
        return self._result()

    def _jumped(self, st: _Stream, other: _Stream, s: float, payload: Any) -> None:
        """R12: ``s`` jumped from its stream (more than ``max_gap_s`` back or ahead of its newest
        stamp). It waits in the stream's jump run; the run persists once a second sample follows
        it. A jump is taken only when both streams' runs persist and start within ``max_gap_s``
        of each other (one sensor's clock alone cannot move the estimator's): ahead (an outage
        of both), the runs are integrated on (each stream restarts there, R8); back (a new run
        of the data, e.g. a looping bag), both streams start afresh from their runs: event ``reset``."""
        if st.jump and not 0.0 < s - st.jump[-1][0] <= self.max_gap_s:
            self._drop_jump(st, f"the next sample, at {s:.6f} s, did not follow it")
        run = st.jump
        run.append((s, payload))
        if len(run) > MAX_JUMP_RUN:
            t, _ = run.pop(0)
            self._count_sample(st, t, "unconfirmed_jump", f"{st.topic}: stamp {t:.6f} s: more than {MAX_JUMP_RUN} samples "
                                                          "jumped back before the other stream did")
        if len(run) < JUMP_PERSISTS:
            return
        if other.newest != _NINF and abs(run[-1][0] - other.newest) <= self.max_gap_s and not other.jump:
            # It jumped back onto the other stream's timeline (e.g. its own first sample was a
            # stray far ahead): this stream alone restarts from its run.
            self._restart(st)
            return
        theirs = other.jump
        if len(theirs) < JUMP_PERSISTS or abs(theirs[0][0] - run[0][0]) > self.max_gap_s:
            return
        ahead = run[0][0] > st.newest
        if ahead != (theirs[0][0] > other.newest):
            return
        if not ahead:
            self._event("reset", "stamp_jump", st, min(run[0][0], theirs[0][0]),
                        f"{WHEEL_TOPIC} and {IMU_TOPIC} jumped back from {self._wheels.newest:.6f} s / {self._imu.newest:.6f} s "
                        f"to {min(run[0][0], theirs[0][0]):.6f} s: integration starts afresh")
            self._restart(st, other)
            return
        runs = sorted([(t, p, 0) for t, p in self._wheels.jump] + [(t, p, 1) for t, p in self._imu.jump], key=lambda x: x[0])
        self._wheels.jump, self._imu.jump = [], []
        streams = (self._wheels, self._imu)
        for t, p, i in runs:
            self._accept(streams[i], streams[1 - i], t, p)

    def _drop_jump(self, st: _Stream, why: str) -> None:
        """The stream went on without its jump run: the run's samples are counted, ``late``
        behind the stream and ``unconfirmed_jump`` ahead of it."""
        for t, _ in st.jump:
            reason = "late" if t < st.newest else "unconfirmed_jump"
            self._count_sample(st, t, reason, f"{st.topic}: stamp {t:.6f} s jumped from the stream at {st.newest:.6f} s "
                                              f"and was dropped: {why}")
        st.jump = []

    def _restart(self, *streams: _Stream) -> None:
        """``streams`` start afresh from their jump runs, in stamp order (R12); what waited in
        them from before the jump is counted ``unpaired``."""
        runs = sorted(((t, p, st.topic) for st in streams for t, p in st.jump), key=lambda x: x[0])
        if len(streams) == 2:
            self.first_sample_s = None
        for st in streams:
            fresh = type(st)(st.topic, self.sample_period_s)
            fresh.received, fresh.counts = st.received, st.counts
            fresh.arrival, fresh.first_arrival = st.arrival, st.first_arrival
            fresh.counts["unpaired"] += st.pending() - len(st.jump)
            if st is self._wheels:
                self._wheels = fresh
            else:
                self._imu = fresh
        for t, p, topic in runs:
            st, other = (self._wheels, self._imu) if topic == WHEEL_TOPIC else (self._imu, self._wheels)
            self._accept(st, other, t, p)

    def _accept(self, st: _Stream, other: _Stream, s: float, payload: Any) -> None:
        """R6-R8 for a sample that continues its stream."""
        window = self.reorder_window_s
        if s > st.newest:
            st.newest = s
            # The other stream is silent once this one has gone on past it by more than the
            # timeout with a sample in between (the first sample after a common gap is not that),
            # and nothing of it arrived for as long (a backlog draining one topic first is no silence).
            if s - other.newest > self.sensor_timeout_s and other.running and st.last > other.newest and self._silent(other, st):
                self._time_out(other, "silent", st)
            if window == 0.0:
                self._commit(st, other, s, payload)
            else:
                st.buffer.append((s, payload))
        else:
            if s == st.newest or s == st.last or any(x[0] == s for x in st.buffer):
                self._count_sample(st, s, "repeated_stamp", f"{st.topic}: stamp {s:.9f} s already received")
                return
            if s < st.newest - window or s < st.last:
                self._count_sample(
                    st, s, "late",
                    f"{st.topic}: stamp {s:.9f} s is {st.newest - s:.6f} s behind the newest ({st.newest:.9f} s), "
                    f"beyond the reorder window of {window:g} s or before the last sample integrated",
                )
                return
            bisect.insort(st.buffer, (s, payload), key=_stamp_of)
        if st.buffer:
            limit = st.newest - window
            buf = st.buffer
            while buf and buf[0][0] <= limit:
                t, p = buf.pop(0)
                self._commit(st, other, t, p)
        if self._wheels.records or self._imu.records:
            self._pair()

    def _commit(self, st: _Stream, other: _Stream, s: float, payload: Any) -> None:
        """Integrate one sample in stamp order (R8-R10)."""
        timeout = self.sensor_timeout_s
        if st.running:
            if s - st.last <= self.max_gap_s:
                st.advance(s, payload)
                st.last = s
                return
            st.end_run()
            self._event("sensor_timeout", "gap", st, s,
                        f"{st.topic}: {s - st.last:.3f} s since its previous sample at {st.last:.3f} s "
                        f"(max_gap_s = {self.max_gap_s:g}): the open period is abandoned, integration restarts")
        if s <= other.newest - timeout and self._silent(st, other):
            self._count_sample(st, s, "stale",
                               f"{st.topic}: stamp {s:.6f} s is more than sensor_timeout_s = {timeout:g} s behind "
                               f"{other.topic} ({other.newest:.6f} s): not restarting behind it")
            return
        resumed = st.started
        st.begin(s, payload, resumed)
        st.last = s
        if not resumed:
            self.first_sample_s = s if self.first_sample_s is None else min(self.first_sample_s, s)
        if resumed:
            first = st.k + 1 if st.partial else st.k
            self._event("sensor_resumed", "resumed", st, s,
                        f"{st.topic} resumed at {s:.6f} s; its first full period ends at {first * self.sample_period_s:.6f} s")

    def _time_out(self, st: _Stream, reason: str, by: _Stream) -> None:
        buf = st.buffer
        while buf:
            t, p = buf.pop(0)
            self._commit(st, by, t, p)
        if st.running:
            st.end_run()
            self._event("sensor_timeout", reason, st, by.newest,
                        f"{st.topic} silent for {by.newest - st.newest:.3f} s of message time (last stamp {st.newest:.6f} s, "
                        f"{by.topic} at {by.newest:.6f} s; sensor_timeout_s = {self.sensor_timeout_s:g}): "
                        "the periods it does not provide are skipped")

    def _min_future(self, st: _Stream, other: _Stream) -> float:
        """The smallest period index ``st`` can still provide (R8-R10: a lower bound)."""
        if st.running:
            return st.k + 1 if st.partial else st.k
        # A silent stream cannot restart more than the timeout behind the other (R8: stale).
        lo = max(st.newest - self.reorder_window_s, other.newest - self.sensor_timeout_s if self._silent(st, other) else _NINF)
        if lo == _NINF:
            return _NINF
        k = math.floor(lo / self.sample_period_s)
        return k + 1 if st.started else k

    def _pair(self) -> None:
        """Emit the periods both streams closed; skip those the other cannot provide."""
        w, m = self._wheels, self._imu
        wr, mr = w.records, m.records
        while True:
            if wr and mr:
                kw, km = wr[0][0], mr[0][0]
                if kw == km:
                    self._emit(wr.popleft(), mr.popleft())
                elif kw < km:
                    self._skip(w, wr.popleft(), "unpaired", f"{m.topic} has no data for it")
                else:
                    self._skip(m, mr.popleft(), "unpaired", f"{w.topic} has no data for it")
            elif wr and wr[0][0] < self._min_future(m, w):
                self._skip(w, wr.popleft(), "unpaired", f"{m.topic} has no data for it")
            elif mr and mr[0][0] < self._min_future(w, m):
                self._skip(m, mr.popleft(), "unpaired", f"{w.topic} has no data for it")
            else:
                return

    def _emit(self, wheel: tuple[int, int, Any], imu: tuple[int, int, Any]) -> None:
        k, n_wheel, (rates, steer, torques) = wheel
        _, n_imu, (yaw_rate, force, heading) = imu
        if rates is None:
            text = "a wheel has neither an angle at both boundaries nor a velocity throughout"
            self._skip(self._wheels, wheel, "no_wheel_rate", text)
            self._skip(self._imu, imu, "no_wheel_rate", text)
            return
        self._wheels.counts["used"] += n_wheel
        self._imu.counts["used"] += n_imu
        self._samples.append(n_wheel + n_imu)
        self._measurements.append(Measurement(
            stamp=k * self.sample_period_s,
            wheel_rates=np.array(rates),
            steer=np.array(steer),
            yaw_rate=yaw_rate,
            heading=heading,
            specific_force=np.array(force),
            wheel_torques=None if torques is None else np.array(torques),
        ))

    def _skip(self, st: _Stream, record: tuple[int, int, Any], reason: str, why: str) -> None:
        st.counts[reason] += record[1]
        end = record[0] * self.sample_period_s
        self._event("period_skipped", reason, st, end, f"{st.topic}: period ending at {end:.6f} s skipped: {why}")

    def _reject(self, st: _Stream, stamp: Any, reason: str, text: str) -> PeriodResult:
        self._count_sample(st, stamp, reason, text)
        return self._result()

    def _count_sample(self, st: _Stream, stamp: Any, reason: str, text: str) -> None:
        st.counts[reason] += 1
        try:
            s = float(stamp)
        except (TypeError, ValueError):
            s = math.nan
        self._event("sample", reason, st, s, text)

    def _event(self, kind: str, reason: str, st: _Stream, stamp: float, text: str) -> None:
        self._events.append(Event(kind, reason, st.topic, stamp, text))

    def _result(self) -> PeriodResult:
        if not self._measurements and not self._events:
            return _EMPTY
        result = PeriodResult(tuple(self._measurements), tuple(self._events), tuple(self._samples))
        self._measurements.clear()
        self._samples.clear()
        self._events.clear()
        return result


def _stamp_of(item: tuple[float, Any]) -> float:
    return item[0]
