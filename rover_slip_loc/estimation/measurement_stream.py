"""The ``slip_estimator`` input handling without middleware (no rclpy).

:class:`MeasurementStream` is what the node (:mod:`rover_slip_loc.ros.slip_estimator`) and the
offline rerun (:mod:`rover_slip_loc.evaluation.rerun`) share: it takes ``joint_states`` and
``imu/data`` messages one at a time, checks them (:mod:`rover_slip_loc.estimation.inputs`, which
reads attributes only, so ROS messages and rosbags messages both work), pairs the two topics by
exact stamp and steps :class:`SlipCorrectedOdometry` and :class:`DeadReckoning` on each pair.
Every message is used, rejected and counted, or (at most ``max_pending`` per topic) waiting.

* Content: the checks of :mod:`~rover_slip_loc.estimation.inputs`, then the rover's
  plausibility bounds (:class:`~rover_slip_loc.estimation.limits.InputLimits`:
  ``implausible_value``). A negative stamp (or nanosec >= 1e9) is ``bad_stamp``.
* Order: the stamps of a topic are compared with the last measurement used, never with a lone
  message of one topic, so that one bad stamp (0 from an uninitialised header, far in the
  future or the past) cannot poison the next good one and never resets. A message
  stamped like the last measurement used, or like one already waiting, is ``repeated_stamp``.
  An older one waits like any other; it is used only if the other topic delivers the same
  stamp, i.e. both inputs jumped back together (a looping bag, of any length): then both
  estimators are reset to the initial pose and the pair starts the new run. A lone older
  message is dropped (``out_of_order``) once a later pair is complete.
* Pairing: a message waits for its partner of the same stamp; a waiting message is dropped
  (``unmatched_imu`` / ``unmatched_joint_states``) once a pair with a later stamp is complete,
  when the buffer is full (an older message first, else the newest stamp), or when ``max_pending`` measurements were
  used while it waited (a lone stamp far in the future).
* Cadence: consecutive measurements more than 1.5 ``sample_period_s`` apart mean lost epochs
  (counted ``lost_epochs``, the number of periods missing); a gap of more than
  ``max_bridged_gap_periods`` periods is not bridged with the stale rates: the estimators hold
  the pose and grow its covariance (:meth:`~rover_slip_loc.estimation.estimators.SlipCorrectedOdometry.hold`,
  counted ``gaps_held``).
* A non-finite estimate is never returned: counted ``non_finite_estimate``, both estimators reset.
* Bad input never raises: anything unexpected is counted ``estimator_failure``.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from rover_slip_loc.errors import InputError, MeasurementError, RoverSlipLocError, StaleMeasurementError
from rover_slip_loc.estimation.estimators import FILTER_PARAMETERS, DeadReckoning, Estimate, Measurement, SlipCorrectedOdometry, filter_options
from rover_slip_loc.estimation.inputs import (
    REASONS,
    estimate_is_finite,
    imu_inputs_from_imu,
    measurement_from_inputs,
    stamp_key,
    wheel_inputs_from_joint_state,
)
from rover_slip_loc.estimation.limits import InputLimits
from rover_slip_loc.estimation.parameters import DEFAULTS, soil_from_parameters
from rover_slip_loc.estimation.soil_bank import SoilBankOdometry, SoilPrior
from rover_slip_loc.physics.config import Rover, Soil, load_rover, load_soils

JOINT_TOPIC = "joint_states"
IMU_TOPIC = "imu/data"
SLIP_ODOM_TOPIC = "odometry/slip_corrected"  # the slip-corrected estimate (node output)
DR_ODOM_TOPIC = "odometry/wheel_imu"  # the dead-reckoning estimate (node output)

STREAM_REASONS = (
    "bad_stamp",
    "implausible_value",
    "repeated_stamp",
    "out_of_order",
    "unmatched_imu",
    "unmatched_joint_states",
    "estimator_failure",
    "non_finite_estimate",
)
"""Rejection reasons added by the stream to the message checks' :data:`REASONS`."""
ALL_REASONS = REASONS + STREAM_REASONS

LOST_EPOCH_FACTOR = 1.5
"""Consecutive measurements more than this many sample periods apart mean lost epochs."""


@dataclass(frozen=True)
class Event:
    """What happened to a message: ``kind`` ``"rejected"`` (``reason`` one of
    :data:`ALL_REASONS`), ``"reset"`` (``reason`` ``"stamp_jump"`` or
    ``"non_finite_estimate"``), ``"lost"`` (epochs missing before a measurement) or ``"gap"``
    (a gap held, not bridged); ``text`` says what."""

    kind: str
    reason: str
    text: str


@dataclass(frozen=True)
class Step:
    """The outcome of one message: the new ``(slip_corrected, dead_reckoning)`` estimates, or
    ``None``; and the events the message caused, in order."""

    estimates: tuple[Estimate, Estimate] | None
    events: tuple[Event, ...]


@dataclass
class _Waiting:
    inputs: tuple
    backward: bool  # older than the last measurement used when it arrived
    used_before: int  # measurements used before it arrived


class MeasurementStream:
    """Input checks, stamp order, pairing, cadence and the two estimators (module docstring).

    Counters: :attr:`counts` (``joint_states_received``, ``imu_received``,
    ``measurements_used``, ``resets``, ``lost_epochs``, ``gaps_held``) and :attr:`rejected` (by
    :data:`ALL_REASONS`); both dicts are updated in place. ``on_event`` (optional) is called
    with every :class:`Event` as it happens (after the counters are updated)."""

    def __init__(
        self,
        rover: Rover,
        soil: Soil,
        initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        limits: InputLimits | None = None,
        sample_period_s: float = DEFAULTS["sample_period_s"],
        max_bridged_gap_periods: float = DEFAULTS["max_bridged_gap_periods"],
        max_pending: int = DEFAULTS["max_pending"],
        on_event: Callable[[Event], None] | None = None,
        filter_parameters: Mapping[str, Any] | None = None,
        soil_prior: SoilPrior | None = None,
    ) -> None:
        """``filter_parameters``: values of :data:`~rover_slip_loc.estimation.estimators.FILTER_PARAMETERS`
        (the filters' assumed noise, which IMU fields fuse, the gyro-bias state); missing: defaults.
        ``soil_prior``: a soil map's class probabilities ``(x, y) -> {soil name: p}`` (the node's
        map, or ``{soil.name: 1}`` where it has none): the slip correction is then the bank of
        :class:`~rover_slip_loc.estimation.soil_bank.SoilBankOdometry` over ``soil`` and every
        other soil of config/soils.yaml, which with ``{soil.name: 1}`` equals the single-soil filter."""
        self.soil = soil
        self.initial_pose = tuple(float(p) for p in initial_pose)
        self.limits = limits if limits is not None else InputLimits.load()
        self.sample_period_s = float(sample_period_s)
        self.max_bridged_gap_periods = float(max_bridged_gap_periods)
        self.max_pending = int(max_pending)
        self.on_event = on_event
        options = filter_options(filter_parameters or {})
        fuse_gyro = options.pop("fuse_gyro")  # the slip correction's choice; dead reckoning's yaw rate is the gyro
        if soil_prior is None:
            self.slip_corrected = SlipCorrectedOdometry(rover, soil, self.initial_pose, fuse_gyro=fuse_gyro, **options)
        else:
            candidates = {soil.name: soil, **{k: v for k, v in load_soils().items() if k != soil.name}}
            # No torque noise among the node's parameters: FilterNoise's None, so the bank fuses no torque.
            self.slip_corrected = SoilBankOdometry(rover, candidates, self.initial_pose, soil_prior, fuse_gyro=fuse_gyro, **options)
        self.dead_reckoning = DeadReckoning(rover, self.initial_pose, **options)
        self.counts = {"joint_states_received": 0, "imu_received": 0, "measurements_used": 0, "resets": 0,
                       "lost_epochs": 0, "gaps_held": 0}
        self.rejected = dict.fromkeys(ALL_REASONS, 0)
        self.last_used: float | None = None  # stamp of the last measurement fed [s]
        self.last_estimate: Estimate | None = None  # the last slip-corrected estimate returned
        self.last_event = "no input yet"
        self.ok = True  # False after a rejection, loss or held gap, until the next clean use
        # per topic: stamp key -> a checked message waiting for its partner (arrival order)
        self._pending: dict[str, OrderedDict[tuple[int, int], _Waiting]] = {JOINT_TOPIC: OrderedDict(), IMU_TOPIC: OrderedDict()}
        self._events: list[Event] = []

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
            sample_period_s=params["sample_period_s"],
            max_bridged_gap_periods=params["max_bridged_gap_periods"],
            max_pending=params["max_pending"],
            on_event=on_event,
            filter_parameters={name: params[name] for name, *_ in FILTER_PARAMETERS if name in params},
            soil_prior=soil_prior,
        )

    @property
    def pending(self) -> int:
        """Messages waiting for their partner (neither used nor rejected yet)."""
        return sum(len(p) for p in self._pending.values())

    # -- input --------------------------------------------------------------------------------

    def add_joint_state(self, msg: Any) -> Step:
        """One ``JointState`` message."""
        self.counts["joint_states_received"] += 1
        return self._add(JOINT_TOPIC, msg)

    def add_imu(self, msg: Any) -> Step:
        """One ``Imu`` message."""
        self.counts["imu_received"] += 1
        return self._add(IMU_TOPIC, msg)

    def _add(self, topic: str, msg: Any) -> Step:
        self._events = []
        estimates = None
        try:
            estimates = self._receive(topic, msg)
        except Exception as exc:  # noqa: BLE001 - input never stops the estimator
            self.reject("estimator_failure", f"{type(exc).__name__}: {exc}")
        return Step(estimates, tuple(self._events))

    def _emit(self, event: Event) -> None:
        self._events.append(event)
        if self.on_event is not None:
            self.on_event(event)

    def reject(self, reason: str, text: str) -> None:
        """Count a rejection (also for the caller's own failures, e.g. publishing)."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.last_event = f"rejected ({reason}): {text}"
        self.ok = False
        self._emit(Event("rejected", reason, text))

    def reset(self, why: str, reason: str = "stamp_jump") -> None:
        """Both estimators back to the initial pose (counted as a reset); waiting messages
        are kept for the caller to sort."""
        self.slip_corrected.reset()
        self.dead_reckoning.reset()
        self.last_used = None
        self.counts["resets"] += 1
        self.last_event = f"reset: {why}"
        self._emit(Event("reset", reason, why))

    def _drop(self, topic: str, key: tuple[int, int], waiting: _Waiting, why: str) -> None:
        reason = "out_of_order" if waiting.backward else ("unmatched_joint_states" if topic == JOINT_TOPIC else "unmatched_imu")
        self.reject(reason, f"{topic} stamped {waiting.inputs[0]:.3f} s {why}")

    def _receive(self, topic: str, msg: Any) -> tuple[Estimate, Estimate] | None:
        is_joint = topic == JOINT_TOPIC
        try:
            inputs = wheel_inputs_from_joint_state(msg) if is_joint else imu_inputs_from_imu(msg)
        except InputError as exc:
            self.reject(exc.reason, str(exc))
            return None
        stamp, key = inputs[0], stamp_key(msg)
        if key[0] < 0 or not 0 <= key[1] < 1_000_000_000:
            self.reject("bad_stamp", f"{topic} stamp sec {key[0]}, nanosec {key[1]}: allowed is sec >= 0 and 0 <= nanosec < 1e9")
            return None
        fault = self.limits.wheel_fault(inputs[1], inputs[2]) if is_joint else self.limits.imu_fault(inputs[1], inputs[3])
        if fault is not None:
            self.reject("implausible_value", f"{topic} stamped {stamp:.3f} s: {fault}")
            return None
        other_topic = IMU_TOPIC if is_joint else JOINT_TOPIC
        mine, other = self._pending[topic], self._pending[other_topic]
        if stamp == self.last_used or key in mine:
            self.reject("repeated_stamp", f"{topic} stamped {stamp:.3f} s repeats a stamp already received")
            return None
        backward = self.last_used is not None and stamp < self.last_used
        partner = other.pop(key, None)
        if partner is None:
            mine[key] = _Waiting(inputs, backward, self.counts["measurements_used"])
            while len(mine) > self.max_pending:
                # The least likely to be matched soon goes first: a message from before the last
                # measurement (the oldest), else the newest stamp.
                older = [k for k, w in mine.items() if w.backward]
                victim = min(older) if older else max(mine)
                self._drop(topic, victim, mine.pop(victim), f"dropped: buffer full ({self.max_pending}) before its partner came")
            return None
        wheel, inertial = (inputs, partner.inputs) if is_joint else (partner.inputs, inputs)
        if backward:
            self._jump_back(stamp, key)
        else:
            self._drop_older(key)
        try:
            m = measurement_from_inputs(wheel, inertial)
        except InputError as exc:
            self.reject(exc.reason, str(exc))
            return None
        return self._use(m)

    def _drop_older(self, key: tuple[int, int]) -> None:
        """A pair is complete at ``key``: the messages waiting with older stamps can no longer
        be matched (each topic is in order). Decided on a complete pair, never on a lone
        message, so that a lone stamp far in the future drops nothing."""
        for topic, pending in self._pending.items():
            for k in [k for k in pending if k < key]:
                self._drop(topic, k, pending.pop(k), "had no partner before a later measurement")

    def _jump_back(self, stamp: float, key: tuple[int, int]) -> None:
        """Both inputs delivered a stamp older than the last measurement used: a new run
        (a looping bag). Reset; messages from before the jump can no longer be matched."""
        self.reset(f"joint_states and imu/data jumped back from {self.last_used:.3f} s to {stamp:.3f} s")
        for topic, pending in self._pending.items():
            for k, waiting in list(pending.items()):
                if not waiting.backward or k < key:
                    self._drop(topic, k, pending.pop(k), "was from before the jump back")
                else:
                    waiting.backward = False  # of the new run

    def _age_out(self) -> None:
        """Drop the messages that waited through more than ``max_pending`` measurements: their
        partner is not coming (e.g. a lone stamp far in the future)."""
        used = self.counts["measurements_used"]
        for topic, pending in self._pending.items():
            for k, waiting in list(pending.items()):
                if used - waiting.used_before > self.max_pending:
                    self._drop(topic, k, pending.pop(k), f"waited through {self.max_pending} measurements without its partner")

    def _use(self, m: Measurement) -> tuple[Estimate, Estimate] | None:
        gap = None if self.last_used is None else m.stamp - self.last_used
        periods = 0.0 if gap is None else gap / self.sample_period_s
        hold = periods > self.max_bridged_gap_periods
        try:
            if hold:
                slip, dr = self.slip_corrected.hold(m), self.dead_reckoning.hold(m)
            else:
                slip, dr = self.slip_corrected.step(m), self.dead_reckoning.step(m)
        except StaleMeasurementError as exc:
            self.reject("out_of_order", str(exc))
            return None
        except MeasurementError as exc:
            self.reject("invalid_measurement", str(exc))
            return None
        except (RoverSlipLocError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            self.reject("estimator_failure", f"{type(exc).__name__}: {exc}")
            return None
        self.last_used = m.stamp
        if not (estimate_is_finite(slip) and estimate_is_finite(dr)):
            self.rejected["non_finite_estimate"] += 1
            self.ok = False
            self.reset(f"non-finite estimate at {m.stamp:.3f} s (not published)", "non_finite_estimate")
            return None
        self.counts["measurements_used"] += 1
        self._age_out()
        self.last_estimate = slip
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
        return slip, dr
