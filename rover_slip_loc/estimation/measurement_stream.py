"""The ``slip_estimator`` input handling without middleware (no rclpy).

:class:`MeasurementStream` is what the node (:mod:`rover_slip_loc.ros.slip_estimator`) and the
offline rerun (:mod:`rover_slip_loc.evaluation.rerun`) share: it takes ``joint_states`` and
``imu/data`` messages one at a time, of any rate and with independent stamps, checks them
(:mod:`rover_slip_loc.estimation.inputs`, which reads attributes only, so ROS messages and
rosbags messages both work), integrates them into the estimator's periods
(:class:`~rover_slip_loc.estimation.periods.PeriodIntegrator`, rules R1-R12 there) and steps
:class:`SlipCorrectedOdometry` and :class:`DeadReckoning` on each period. The 60 s co-stamped
contract of the simulator is the case of one message of each topic per period. Every message is
used (it went into a period), rejected and counted by reason, or pending.

* Content: the checks of :mod:`~rover_slip_loc.estimation.inputs`; every number of magnitude
  below the rover config's ``input_limits.zero_below`` (1e-12: subnormals, rates no encoder
  resolves) is read as 0 (:meth:`~rover_slip_loc.estimation.limits.InputLimits.as_read`); then
  the rover's plausibility bounds (:class:`~rover_slip_loc.estimation.limits.InputLimits`:
  ``implausible_value``, among them one wheel parting from the other five further than a rigid
  chassis allows). A negative stamp (or nanosec >= 1e9) is ``bad_stamp``.
* Order and jumps (the integrator's R7, R12): a message older than its topic's newest by up to
  ``reorder_window_s`` is sorted in, older ones are ``late``; a repeated stamp is
  ``repeated_stamp``. A message more than ``max_bridged_gap_periods`` periods behind or ahead of
  its topic's newest waits: if its topic goes on as before it is dropped (``late`` behind,
  ``unconfirmed_jump`` ahead), so one stray message or pair never resets or holds anything; if
  the next message of its topic follows it, the jump persists -- ahead, the topic restarts
  there (the gap is held, below); behind, once the other topic has jumped back too, both
  estimators are reset to the initial pose and integration starts afresh (a looping bag).
* Timeouts (R8): a topic silent for more than ``sensor_timeout_s`` of message time while the
  other goes on is timed out (``sensor_timeout``, WARN): the periods it does not provide are
  skipped (``unpaired``), nothing is invented.
* Cadence: consecutive periods more than 1.5 ``sample_period_s`` apart mean lost periods
  (counted ``lost_epochs``); a gap of more than ``max_bridged_gap_periods`` periods is not
  bridged with the stale rates: the estimators hold the pose and grow its covariance
  (:meth:`~rover_slip_loc.estimation.estimators.SlipCorrectedOdometry.hold`, counted ``gaps_held``).
* A period whose mean wheel rates are implausible (the rover config's bounds, among them one
  wheel parting from the other five further than a rigid chassis allows: checked on the period,
  since a single sample's rate carries the sensor-rate noise) is refused, its samples counted
  ``implausible_value``. A filter step whose outcome is not finite or whose covariance is not
  symmetric PSD (or whose force balance did not converge) is refused by the filter itself and
  leaves its previous estimate (:class:`~rover_slip_loc.errors.FilterStepError`): its samples
  counted ``filter_step_refused``. Either way ``periods_refused`` counts the period, nothing is
  published, and the next period bridges the refused one.
* After a reset, a timeout or a held gap :attr:`MeasurementStream.ok` is False (the node's
  ``/diagnostics`` WARN with the reason) until the next period used cleanly.
* Bad input never raises: anything unexpected is counted ``estimator_failure``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rover_slip_loc.errors import InputError, RoverSlipLocError, StaleMeasurementError
from rover_slip_loc.estimation.estimators import FILTER_PARAMETERS, DeadReckoning, Estimate, Measurement, SlipCorrectedOdometry, filter_options
from rover_slip_loc.estimation.inputs import REASONS, imu_inputs_from_imu, imu_rotation, stamp_key, wheel_sample_from_joint_state
from rover_slip_loc.estimation.limits import InputLimits
from rover_slip_loc.estimation.periods import REASONS as PERIOD_REASONS_ALL
from rover_slip_loc.estimation.periods import Event as PeriodEvent
from rover_slip_loc.estimation.periods import PeriodIntegrator, PeriodResult
from rover_slip_loc.estimation.parameters import DEFAULTS, soil_from_parameters
from rover_slip_loc.estimation.propagation import OpenPeriod, propagate
from rover_slip_loc.estimation.soil_bank import SoilBankOdometry, SoilPrior
from rover_slip_loc.physics.config import Rover, Soil, load_rover, load_soils

JOINT_TOPIC = "joint_states"
IMU_TOPIC = "imu/data"
SLIP_ODOM_TOPIC = "odometry/slip_corrected"  # the slip-corrected estimate (node output)
DR_ODOM_TOPIC = "odometry/wheel_imu"  # the dead-reckoning estimate (node output)

STREAM_REASONS = ("bad_stamp", "implausible_value", "filter_step_refused", "estimator_failure")
"""Rejection reasons added by the stream to the message checks' :data:`REASONS`."""
ALL_REASONS = REASONS + STREAM_REASONS + tuple(r for r in PERIOD_REASONS_ALL if r != "used")
"""Every reason a message is counted under (one count per message)."""

STREAM_PARAMETERS = ("sample_period_s", "max_bridged_gap_periods", "sensor_timeout_s", "reorder_window_s",
                     "interim_update_rate_hz", "drive_joints", "steer_joints", "imu_frame", "imu_rotation_rpy_deg")
"""The node parameters that set up the stream (besides the soil, the pose and the filters')."""


def stream_options(params: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments of :class:`MeasurementStream` from the node's (validated) parameters."""
    options: dict[str, Any] = {name: params[name] for name in STREAM_PARAMETERS}
    options["filter_parameters"] = {name: params[name] for name, *_ in FILTER_PARAMETERS if name in params}
    return options


LOST_EPOCH_FACTOR = 1.5
"""Consecutive measurements more than this many sample periods apart mean lost epochs."""


@dataclass(frozen=True)
class Event:
    """What happened to a message: ``kind`` ``"rejected"`` (``reason`` one of
    :data:`ALL_REASONS`), ``"reset"`` (``reason`` ``"stamp_jump"``), ``"timeout"`` (a topic
    timed out or restarted, ``reason`` ``"sensor_timeout"``), ``"refused"`` (a period the
    filters refused, ``"periods_refused"``), ``"lost"`` (epochs missing before a measurement) or ``"gap"``
    (a gap held, not bridged); ``text`` says what."""

    kind: str
    reason: str
    text: str


@dataclass(frozen=True)
class Step:
    """The outcome of one message: the ``(slip_corrected, dead_reckoning)`` estimates of the
    periods it closed, in time order (usually none or one), and the events it caused, in order."""

    outputs: tuple[tuple[Estimate, Estimate], ...]
    events: tuple[Event, ...]

    @property
    def estimates(self) -> tuple[Estimate, Estimate] | None:
        """The newest estimates of :attr:`outputs`, or None."""
        return self.outputs[-1] if self.outputs else None


class MeasurementStream:
    """Input checks, period integration, cadence and the two estimators (module docstring).

    Counters: :attr:`counts` (``joint_states_received``, ``imu_received``, ``samples_used``,
    ``measurements_used`` (periods), ``periods_refused``, ``resets``, ``lost_epochs``,
    ``gaps_held``) and :attr:`rejected` (by :data:`ALL_REASONS`, one count per message). Every
    message received is used (``samples_used``), rejected, or :attr:`pending`. ``on_event``
    (optional) is called with every :class:`Event` as it happens (after the counters are updated)."""

    def __init__(
        self,
        rover: Rover,
        soil: Soil,
        initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        limits: InputLimits | None = None,
        sample_period_s: float = DEFAULTS["sample_period_s"],
        max_bridged_gap_periods: float = DEFAULTS["max_bridged_gap_periods"],
        sensor_timeout_s: float = DEFAULTS["sensor_timeout_s"],
        reorder_window_s: float = DEFAULTS["reorder_window_s"],
        interim_update_rate_hz: float = DEFAULTS["interim_update_rate_hz"],
        drive_joints: Sequence[str] = DEFAULTS["drive_joints"],
        steer_joints: Sequence[str] = DEFAULTS["steer_joints"],
        imu_frame: str = DEFAULTS["imu_frame"],
        imu_rotation_rpy_deg: Sequence[float] = DEFAULTS["imu_rotation_rpy_deg"],
        on_event: Callable[[Event], None] | None = None,
        filter_parameters: Mapping[str, Any] | None = None,
        soil_prior: SoilPrior | None = None,
    ) -> None:
        """``filter_parameters``: values of :data:`~rover_slip_loc.estimation.estimators.FILTER_PARAMETERS`
        (the filters' assumed noise, which IMU fields fuse, the gyro-bias state); missing: defaults.
        ``soil_prior``: a soil map's class probabilities ``(x, y) -> {soil name: p}`` (the node's
        map, or ``{soil.name: 1}`` where it has none): the slip correction is then the bank of
        :class:`~rover_slip_loc.estimation.soil_bank.SoilBankOdometry` over ``soil`` and every
        other soil of config/soils.yaml, which with ``{soil.name: 1}`` equals the single-soil filter.
        ``sensor_timeout_s``, ``reorder_window_s``: the period integration's (R6-R8 of
        :mod:`~rover_slip_loc.estimation.periods`); its jumps and own gaps are bridged up to
        ``max_bridged_gap_periods`` periods. ``interim_update_rate_hz``: how often (message
        time) :meth:`propagated` starts from an interim update (0: never). ``drive_joints``, ``steer_joints``: the joint_states
        names read, six each in wheel order (others are ignored); ``imu_frame``: the frame_id
        imu/data must carry (``""``: any); ``imu_rotation_rpy_deg``: the IMU's mounting, imu_frame
        -> base_link (:func:`~rover_slip_loc.estimation.inputs.imu_rotation`)."""
        self.soil = soil
        self.joints = (tuple(drive_joints), tuple(steer_joints))
        self.imu_frame = str(imu_frame)
        self.imu_rotation = imu_rotation(imu_rotation_rpy_deg)  # None: aligned, read as it stands
        self.initial_pose = tuple(float(p) for p in initial_pose)
        self.limits = limits if limits is not None else InputLimits.load()
        self.sample_period_s = float(sample_period_s)
        self.max_bridged_gap_periods = float(max_bridged_gap_periods)
        self.on_event = on_event
        self.interim_update_rate_hz = float(interim_update_rate_hz)
        # The newest interim update: (its period's start [s], the estimate, the wheels' mean rates
        # over (start, its stamp]); None: none yet.
        self._interim: tuple[float, Estimate, np.ndarray] | None = None
        self.integrator = PeriodIntegrator(self.sample_period_s, sensor_timeout_s=float(sensor_timeout_s),
                                           reorder_window_s=float(reorder_window_s),
                                           max_gap_s=self.max_bridged_gap_periods * self.sample_period_s)
        options = filter_options(filter_parameters or {})
        fuse_gyro = options.pop("fuse_gyro")  # the slip correction's choice; dead reckoning's yaw rate is the gyro
        if soil_prior is None:
            self.slip_corrected = SlipCorrectedOdometry(rover, soil, self.initial_pose, fuse_gyro=fuse_gyro, **options)
        else:
            candidates = {soil.name: soil, **{k: v for k, v in load_soils().items() if k != soil.name}}
            # No torque noise among the node's parameters: FilterNoise's None, so the bank fuses no torque.
            self.slip_corrected = SoilBankOdometry(rover, candidates, self.initial_pose, soil_prior, fuse_gyro=fuse_gyro, **options)
        self.dead_reckoning = DeadReckoning(rover, self.initial_pose, **options)
        # The orientation is read only where a heading is fused (both filters share the noise
        # options; else an IMU may send any quaternion).
        self._fuses_heading = self.dead_reckoning.noise.heading_sigma is not None
        self.counts = {"joint_states_received": 0, "imu_received": 0, "samples_used": 0, "measurements_used": 0,
                       "periods_refused": 0, "resets": 0, "lost_epochs": 0, "gaps_held": 0, "interims_refused": 0}
        self._rejected = dict.fromkeys(ALL_REASONS, 0)  # the stream's own (content, stamps, plausibility)
        self._samples_refused = 0  # samples of periods refused (counted in _rejected, "used" by the integrator)
        self.last_used: float | None = None  # stamp of the last period fed [s]
        self.last_estimate: Estimate | None = None  # the last slip-corrected estimate returned
        self._last_wheel_rate = 0.0  # mean drive rate of the period of last_estimate [rad/s]
        self._velocity_known = False  # last_estimate's velocity is a period's (not the first, not a held gap)
        self.wheel_radius = rover.wheel_radius
        self.last_event = "no input yet"
        self.ok = True  # False after a rejection, loss, timeout, held gap or reset, until the next clean use
        self._events: list[Event] = []
        self._outputs: list[tuple[Estimate, Estimate]] = []

    @classmethod
    def from_parameters(
        cls, params: Mapping[str, Any], rover: Rover | None = None, *, on_event: Callable[[Event], None] | None = None,
        soil_prior: SoilPrior | None = None,
    ) -> MeasurementStream:
        """The stream the node builds from its (validated, complete) parameters
        (:func:`~rover_slip_loc.estimation.parameters.validate`)."""
        return cls(
            rover if rover is not None else load_rover(),
            soil_from_parameters(params),
            (float(params["initial_x_m"]), float(params["initial_y_m"]), math.radians(float(params["initial_heading_deg"]))),
            **stream_options(params),
            on_event=on_event,
            soil_prior=soil_prior,
        )

    @property
    def rejected(self) -> dict[str, int]:
        """Messages counted by reason: the stream's own and the period integration's."""
        merged = dict(self._rejected)
        for reason, n in self.integrator.counts.items():
            if reason != "used":
                merged[reason] += n
        return merged

    @property
    def pending(self) -> int:
        """Messages neither used nor counted yet (in a period still open, a reorder window or a
        jump run)."""
        return sum(self.integrator.pending.values())

    def propagated(self) -> Estimate | None:
        """The slip-corrected estimate now, between two closes: the newest interim update of the
        open period (:meth:`_interim_update`), or before the first the last close's estimate,
        carried over what the wheels have reported since
        (:func:`~rover_slip_loc.estimation.propagation.propagate`), stamped with the newest
        wheel sample integrated; None while there is nothing to carry (no estimate yet, the
        streams not both in the period after it, no wheel sample in it yet)."""
        e, open_period = self.last_estimate, self.integrator.open_period()
        if not self._velocity_known or open_period is None or open_period.start != e.stamp:
            return None
        noise = self.slip_corrected.noise
        rate_sigma = noise.wheel_rim_sigma / (self.wheel_radius * noise.nominal_wheel_rate)
        carry = {"wheel_radius": self.wheel_radius, "rate_sigma": rate_sigma, "period_s": self.sample_period_s}
        interim = self._interim_update(open_period)
        if interim is None:
            return propagate(e, self._last_wheel_rate, open_period, **carry)
        start, base, base_rates = interim
        span, tau = base.stamp - start, open_period.wheel_stamp - start
        if tau <= span:
            return base
        # The wheels' mean rates over (base.stamp, now] from the two means since the start; the
        # drive they are a ratio of is the last period's (the filter's rate over the interim's
        # span is that period's, where its rim-speed state holds it: the encoders' mean over a
        # few seconds carries ~sqrt(T / span) times a period's noise, near zero at times).
        rest = (open_period.wheel_rates * tau - base_rates * span) / (tau - span)
        return propagate(base, self._last_wheel_rate, OpenPeriod(base.stamp, open_period.wheel_stamp, rest), **carry)

    def _interim_update(self, open_period: OpenPeriod) -> tuple[float, Estimate, np.ndarray] | None:
        """The open period's newest interim update, renewed once ``1 / interim_update_rate_hz``
        of message time has passed since it (or since the period's start): the slip-corrected
        filter's :meth:`~rover_slip_loc.estimation.estimators.PlanarKalmanFilter.preview` of the
        period's means so far (:meth:`~rover_slip_loc.estimation.periods.PeriodIntegrator.open_measurement`),
        with the white noise of a mean over ``tau`` (``noise_scale = T / tau``). The filter
        itself is untouched: the period's close is what it would be without. A preview the
        filter refuses keeps the previous base (counted ``interims_refused``)."""
        if self.interim_update_rate_hz <= 0.0:
            return None
        interim = self._interim
        if interim is not None and interim[0] != open_period.start:
            interim = self._interim = None  # an update of an earlier period
        since = open_period.start if interim is None else interim[1].stamp
        if open_period.wheel_stamp - since < 1.0 / self.interim_update_rate_hz:
            return interim
        m = self.integrator.open_measurement()
        if m is None:
            return interim
        span = m.stamp - open_period.start
        try:
            estimate = self.slip_corrected.preview(self._as_read(m), noise_scale=max(1.0, self.sample_period_s / span))
        except (RoverSlipLocError, ArithmeticError, ValueError, np.linalg.LinAlgError):
            self.counts["interims_refused"] += 1
            return interim
        self._interim = (open_period.start, estimate, m.wheel_rates)
        return self._interim

    # -- input --------------------------------------------------------------------------------

    def add_joint_state(self, msg: Any, *, arrival_s: float | None = None) -> Step:
        """One ``JointState`` message; ``arrival_s``: when it arrived [s] on a monotonic clock
        (the node's; None offline): a topic is timed out only once nothing of it has arrived for
        ``sensor_timeout_s`` either (periods R8)."""
        self.counts["joint_states_received"] += 1
        return self._add(JOINT_TOPIC, msg, arrival_s)

    def add_imu(self, msg: Any, *, arrival_s: float | None = None) -> Step:
        """One ``Imu`` message (``arrival_s`` as for :meth:`add_joint_state`)."""
        self.counts["imu_received"] += 1
        return self._add(IMU_TOPIC, msg, arrival_s)

    def _add(self, topic: str, msg: Any, arrival_s: float | None) -> Step:
        self._events = []
        self._outputs = []
        try:
            self._receive(topic, msg, arrival_s)
        except Exception as exc:  # noqa: BLE001 - input never stops the estimator
            self.reject("estimator_failure", f"{type(exc).__name__}: {exc}")
        return Step(tuple(self._outputs), tuple(self._events))

    def _emit(self, event: Event) -> None:
        self._events.append(event)
        if self.on_event is not None:
            self.on_event(event)

    def reject(self, reason: str, text: str) -> None:
        """Count a rejection of one message (also for the caller's own failures, e.g. publishing)."""
        self._rejected[reason] = self._rejected.get(reason, 0) + 1
        self._rejected_event(reason, text)

    def _rejected_event(self, reason: str, text: str) -> None:
        self.last_event = f"rejected ({reason}): {text}"
        self.ok = False
        self._emit(Event("rejected", reason, text))

    def reset(self, why: str, reason: str = "stamp_jump") -> None:
        """Both estimators back to the initial pose (counted as a reset, WARN until the next
        clean period)."""
        self.slip_corrected.reset()
        self.dead_reckoning.reset()
        self.last_used = None
        self._velocity_known = False
        self.counts["resets"] += 1
        self.ok = False
        self.last_event = f"reset: {why}"
        self._emit(Event("reset", reason, why))

    def _receive(self, topic: str, msg: Any, arrival_s: float | None) -> None:
        is_joint = topic == JOINT_TOPIC
        try:
            sample = (wheel_sample_from_joint_state(msg, *self.joints) if is_joint
                      else imu_inputs_from_imu(msg, self.imu_frame, self.imu_rotation,
                                                                       orientation=self._fuses_heading))
        except InputError as exc:
            self.reject(exc.reason, str(exc))
            return
        key = stamp_key(msg)
        if key[0] < 0 or not 0 <= key[1] < 1_000_000_000:
            self.reject("bad_stamp", f"{topic} stamp sec {key[0]}, nanosec {key[1]}: allowed is sec >= 0 and 0 <= nanosec < 1e9")
            return
        # One message: the bounds that hold for any sample (a wheel sample's rate carries the
        # sensor-rate noise, sigma sqrt(f T): its bounds are checked on the period, in _use).
        if is_joint:
            stamp, positions, velocities, steer, torques = sample
            fault = self.limits.steer_fault(steer)
        else:
            stamp, yaw_rate, heading, force = sample
            fault = self.limits.imu_fault(yaw_rate, force)
        if fault is not None:
            self.reject("implausible_value", f"{topic} stamped {stamp:.3f} s: {fault}")
            return
        if is_joint:
            result = self.integrator.add_wheels(stamp, positions, velocities, steer, torques, arrival_s=arrival_s)
        else:
            result = self.integrator.add_imu(stamp, yaw_rate, force, heading, arrival_s=arrival_s)
        self._integrated(result)

    def _integrated(self, result: PeriodResult) -> None:
        """The integration's events (counted there), then its periods through the estimators."""
        warning = None
        for e in result.events:
            self._period_event(e)
            if e.kind != "sample":
                warning = self.last_event
        for m, n in zip(result.measurements, result.samples, strict=True):
            self._use(m, n)
        self.counts["samples_used"] = self.integrator.used - self._samples_refused
        if warning is not None and result.measurements and self.ok:  # a reset, timeout or skip stays reported (WARN)
            self.ok, self.last_event = False, warning

    def _period_event(self, e: PeriodEvent) -> None:
        if e.kind == "reset":
            if self.last_used is not None:  # before any period was used there is nothing to reset
                self.reset(e.text)
        elif e.kind == "sample":
            self._rejected_event(e.reason, e.text)
        elif e.kind == "period_skipped":
            self.ok = False
            self.last_event = e.text
            self._emit(Event("rejected", e.reason, e.text))
        else:  # a topic timed out or resumed
            self.ok = False
            self.last_event = e.text
            self._emit(Event("timeout", "sensor_timeout", e.text))

    def _as_read(self, m: Measurement) -> Measurement:
        """``m`` with every number below ``zero_below`` read as 0 (the rover config's one rule)."""
        read = self.limits.as_read
        return replace(m, wheel_rates=read(m.wheel_rates), steer=read(m.steer), yaw_rate=float(read(m.yaw_rate)),
                       specific_force=read(m.specific_force),
                       wheel_torques=None if m.wheel_torques is None else read(m.wheel_torques))

    def _refuse(self, m: Measurement, samples: int, reason: str, why: str, *, stale: bool = False) -> None:
        """A period not folded in: counted, its ``samples`` counted by ``reason``, WARN; the
        previous estimate is kept and the next period bridges this one."""
        if not stale:
            self.last_used = m.stamp
        self.counts["periods_refused"] += 1
        self._rejected[reason] += samples
        self._samples_refused += samples
        self.ok = False
        self.last_event = f"period ending {m.stamp:.3f} s refused: {why}; the previous estimate is kept"
        self._emit(Event("refused", reason, self.last_event))

    def _use(self, m: Measurement, samples: int) -> None:
        """Step the estimators on one period integrated from ``samples`` messages."""
        m = self._as_read(m)
        fault = self.limits.wheel_fault(m.wheel_rates, m.steer)
        if fault is not None:
            self._refuse(m, samples, "implausible_value", f"implausible: {fault}")
            return
        gap = None if self.last_used is None else m.stamp - self.last_used
        periods = 0.0 if gap is None else gap / self.sample_period_s
        hold = periods > self.max_bridged_gap_periods
        # The first period of a run whose first sample lies inside it (a sensor-rate stream: the
        # sample is held back to the period's start, periods R10): the initial pose holds at the
        # period's start, and the filters step over the whole period. (The 60 s contract's first
        # pair lies on the period's end: the filters initialise there.)
        start = self.integrator.first_sample_s
        begin = gap is None and start is not None and start < m.stamp
        try:
            # Each filter refuses a step it cannot take soundly and keeps its previous estimate.
            if begin:
                opening = replace(m, stamp=m.stamp - self.sample_period_s)
                self.slip_corrected.step(opening), self.dead_reckoning.step(opening)
            if hold:
                slip, dr = self.slip_corrected.hold(m), self.dead_reckoning.hold(m)
            else:
                slip, dr = self.slip_corrected.step(m), self.dead_reckoning.step(m)
        except (RoverSlipLocError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            # Refused by a filter (FilterStepError, or a period whose Measurement is invalid).
            self._refuse(m, samples, "filter_step_refused", f"{type(exc).__name__}: {exc}",
                         stale=isinstance(exc, StaleMeasurementError))
            return
        self.last_used = m.stamp
        self.counts["measurements_used"] += 1
        self.last_estimate = slip
        self._last_wheel_rate = float(np.mean(m.wheel_rates))
        self._velocity_known = (gap is not None or begin) and not hold
        self.last_event = f"measurement at {m.stamp:.3f} s used"
        self.ok = True
        if periods > LOST_EPOCH_FACTOR:
            lost = max(1, round(periods) - 1)
            self.counts["lost_epochs"] += lost
            self.ok = False
            self.last_event = f"{lost} epoch(s) lost before {m.stamp:.3f} s ({gap:.3f} s since the last measurement, cadence {self.sample_period_s:g} s)"
            self._emit(Event("lost", "lost_epochs", self.last_event))
        if hold:
            self.counts["gaps_held"] += 1
            self.last_event = (f"gap of {gap:.3f} s (> {self.max_bridged_gap_periods:g} periods) before {m.stamp:.3f} s "
                               "not bridged: pose held, covariance grown")
            self._emit(Event("gap", "gaps_held", self.last_event))
        self._outputs.append((slip, dr))
