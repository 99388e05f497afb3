"""The ``slip_estimator`` input handling without middleware (no rclpy).

:class:`MeasurementStream` is what the node (:mod:`rover_slip_loc.ros.slip_estimator`) and the
offline rerun (:mod:`rover_slip_loc.evaluation._evaluate`) share: it takes ``joint_states`` and ``imu/data``
messages one at a time, checks them (:mod:`rover_slip_loc.ros.conversions`, which reads
attributes only, so ROS messages and rosbags messages both work), checks the stamp order per
topic, pairs the two topics by exact stamp and steps :class:`SlipCorrectedOdometry` and
:class:`DeadReckoning` on each pair.

* Order: a message no newer than the newest stamp of its topic (or of the last measurement
  used) is rejected (``repeated_stamp`` / ``out_of_order``) -- unless the stamps jumped back by
  more than ``loop_reset_threshold_s`` (a looping bag): then both estimators are reset to the
  initial pose and the message is accepted.
* Pairing: a message waits (at most ``max_pending`` per topic) for its partner of the same
  stamp; a waiting message is dropped (``unmatched_imu`` / ``unmatched_joint_states``) once the
  other topic delivers a later stamp, or when its buffer is full.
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

from rover_slip_loc.physics.config import Rover, Soil, load_soil
from rover_slip_loc.errors import ConfigError, MeasurementError, RoverSlipLocError
from rover_slip_loc.estimation.estimators import (
    FILTER_PARAMETERS,
    DeadReckoning,
    Estimate,
    Measurement,
    SlipCorrectedOdometry,
    StaleMeasurementError,
    filter_options,
)
from rover_slip_loc.estimation.inputs import REASONS, estimate_is_finite, imu_inputs_from_imu, measurement_from_inputs, stamp_key, wheel_inputs_from_joint_state
from rover_slip_loc.errors import InputError

JOINT_TOPIC = "joint_states"
IMU_TOPIC = "imu/data"
SLIP_ODOM_TOPIC = "odometry/slip_corrected"  # the slip-corrected estimate (node output)
DR_ODOM_TOPIC = "odometry/wheel_imu"  # the dead-reckoning estimate (node output)

STREAM_REASONS = (
    "repeated_stamp",
    "out_of_order",
    "unmatched_imu",
    "unmatched_joint_states",
    "estimator_failure",
    "non_finite_estimate",
)
"""Rejection reasons added by the stream to the message checks' :data:`REASONS`."""
ALL_REASONS = REASONS + STREAM_REASONS

ESTIMATOR_DEFAULTS: dict[str, Any] = {
    "soil": "drift",
    "soil_error": 0.0,
    "initial_x_m": 0.0,
    "initial_y_m": 0.0,
    "initial_heading_deg": 0.0,
    "loop_reset_threshold_s": 600.0,
    "max_pending": 10,
    **{name: default for name, default, *_ in FILTER_PARAMETERS},  # the filters' assumed noise
}
"""Defaults of the ``slip_estimator`` parameters that shape its estimates: the node declares
them, the offline rerun uses them where no params file says otherwise, and
:class:`MeasurementStream` takes its own from them."""


@dataclass(frozen=True)
class Event:
    """A rejection (``kind`` ``"rejected"``, ``reason`` one of :data:`ALL_REASONS`) or a reset
    (``kind`` ``"reset"``, ``reason`` ``"stamp_jump"`` or ``"non_finite_estimate"``); ``text``
    says what happened."""

    kind: str
    reason: str
    text: str


@dataclass(frozen=True)
class Step:
    """The outcome of one message: the new ``(slip_corrected, dead_reckoning)`` estimates, or
    ``None``; and the events the message caused, in order."""

    estimates: tuple[Estimate, Estimate] | None
    events: tuple[Event, ...]


class MeasurementStream:
    """Input checks, stamp order, pairing and the two estimators (see the module docstring).

    Counters: :attr:`counts` (``joint_states_received``, ``imu_received``,
    ``measurements_used``, ``resets``) and :attr:`rejected` (by :data:`ALL_REASONS`); both dicts
    are updated in place. ``on_event`` (optional) is called with every :class:`Event` as it
    happens (after the counters are updated)."""

    def __init__(
        self,
        rover: Rover,
        soil: Soil,
        initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        loop_reset_threshold_s: float = ESTIMATOR_DEFAULTS["loop_reset_threshold_s"],
        max_pending: int = ESTIMATOR_DEFAULTS["max_pending"],
        on_event: Callable[[Event], None] | None = None,
        filter_parameters: Mapping[str, Any] | None = None,
    ) -> None:
        """``filter_parameters``: values of :data:`~rover_slip_loc.estimation.estimators.FILTER_PARAMETERS`
        (the filters' assumed noise, which IMU fields fuse, the gyro-bias state); missing: defaults."""
        self.soil = soil
        self.initial_pose = tuple(float(p) for p in initial_pose)
        self.loop_reset_threshold_s = float(loop_reset_threshold_s)
        self.max_pending = int(max_pending)
        self.on_event = on_event
        options = filter_options(dict(filter_parameters or {}))
        self.slip_corrected = SlipCorrectedOdometry(rover, soil, self.initial_pose, **options)
        self.dead_reckoning = DeadReckoning(rover, self.initial_pose, **options)
        self.counts = {"joint_states_received": 0, "imu_received": 0, "measurements_used": 0, "resets": 0}
        self.rejected = dict.fromkeys(ALL_REASONS, 0)
        self.last_used: float | None = None  # stamp of the last measurement fed [s]
        self.last_estimate: Estimate | None = None  # the last slip-corrected estimate returned
        self.last_event = "no input yet"
        self.ok = True  # False after a rejection or a non-finite estimate, until the next use
        # per topic: stamp key -> the checked inputs of a message waiting for its partner
        self._pending: dict[str, OrderedDict[tuple[int, int], tuple]] = {JOINT_TOPIC: OrderedDict(), IMU_TOPIC: OrderedDict()}
        self._last_seen: dict[str, float | None] = {JOINT_TOPIC: None, IMU_TOPIC: None}  # newest stamp per topic [s]
        self._events: list[Event] = []

    # -- input --------------------------------------------------------------------------------

    def add_joint_state(self, msg: Any) -> Step:
        """One ``sensor_msgs/JointState`` message."""
        self.counts["joint_states_received"] += 1
        return self._add(JOINT_TOPIC, msg)

    def add_imu(self, msg: Any) -> Step:
        """One ``sensor_msgs/Imu`` message."""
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
        """Both estimators back to the initial pose; buffers cleared (counted as a reset)."""
        self.slip_corrected.reset()
        self.dead_reckoning.reset()
        for pending in self._pending.values():
            pending.clear()
        self.last_used = None
        self._last_seen = dict.fromkeys(self._last_seen)
        self.counts["resets"] += 1
        self.last_event = f"reset: {why}"
        self._emit(Event("reset", reason, why))

    def _check_order(self, topic: str, stamp: float) -> bool:
        """True if the message may be buffered. A large backward jump resets the estimators
        (and the message is then accepted)."""
        newest = max((s for s in (self.last_used, self._last_seen[topic]) if s is not None), default=None)
        if newest is None or stamp > newest:
            return True
        if newest - stamp > self.loop_reset_threshold_s:
            self.reset(f"{topic} stamp jumped back from {newest:.3f} s to {stamp:.3f} s")
            return True
        if stamp == newest:
            self.reject("repeated_stamp", f"{topic} stamped {stamp:.3f} s repeats a stamp already received")
        else:
            self.reject("out_of_order", f"{topic} stamped {stamp:.3f} s is older than {newest:.3f} s")
        return False

    def _receive(self, topic: str, msg: Any) -> tuple[Estimate, Estimate] | None:
        is_joint = topic == JOINT_TOPIC
        try:
            inputs = wheel_inputs_from_joint_state(msg) if is_joint else imu_inputs_from_imu(msg)
        except InputError as exc:
            self.reject(exc.reason, str(exc))
            return None
        stamp = inputs[0]
        if not self._check_order(topic, stamp):
            return None
        self._last_seen[topic] = stamp
        key = stamp_key(msg)
        other_topic = IMU_TOPIC if is_joint else JOINT_TOPIC
        mine, other = self._pending[topic], self._pending[other_topic]
        mine_reason, other_reason = ("unmatched_joint_states", "unmatched_imu") if is_joint else ("unmatched_imu", "unmatched_joint_states")
        # The other topic's messages older than this one can no longer be matched.
        for old in [k for k in other if k < key]:
            old_stamp = other.pop(old)[0]
            self.reject(other_reason, f"{other_topic} stamped {old_stamp:.3f} s had no partner on {topic}")
        partner = other.pop(key, None)
        if partner is None:
            mine[key] = inputs
            while len(mine) > self.max_pending:
                _, (old_stamp, *_) = mine.popitem(last=False)
                self.reject(mine_reason, f"{topic} stamped {old_stamp:.3f} s: buffer full ({self.max_pending}) before its partner came")
            return None
        try:
            m = measurement_from_inputs(*((inputs, partner) if is_joint else (partner, inputs)))
        except InputError as exc:
            self.reject(exc.reason, str(exc))
            return None
        return self._use(m)

    def _use(self, m: Measurement) -> tuple[Estimate, Estimate] | None:
        try:
            slip = self.slip_corrected.step(m)
            dr = self.dead_reckoning.step(m)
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
        self.last_estimate = slip
        self.last_event = f"measurement at {m.stamp:.3f} s used"
        self.ok = True
        return slip, dr


# Soil by value: parameter -> (Soil field, to SI, description, range)
SOIL_VALUE_PARAMS = {
    "soil_c_pa": ("c", 1.0, "cohesion c [Pa]", (0.0, 1e6)),
    "soil_phi_deg": ("phi", math.pi / 180.0, "internal friction angle phi [deg]", (0.1, 89.9)),
    "soil_n": ("n", 1.0, "sinkage exponent n [-]", (0.01, 5.0)),
    "soil_kc": ("kc", 1.0, "cohesive modulus kc [N/m^(n+1)]", (-1e8, 1e8)),
    "soil_kphi": ("kphi", 1.0, "frictional modulus kphi [N/m^(n+2)]", (-1e10, 1e10)),
    "soil_kx_m": ("kx", 1.0, "longitudinal shear deformation modulus Kx [m]", (1e-5, 1.0)),
    "soil_ky_m": ("ky", 1.0, "lateral shear deformation modulus Ky [m]", (1e-5, 1.0)),
    "soil_rho_kgm3": ("rho", 1.0, "bulk density rho [kg/m^3]", (1.0, 1e4)),
}


def soil_from_parameters(params: Mapping[str, Any]) -> Soil:
    """The assumed soil as the node builds it: by value (all ``soil_*`` keys) or by name,
    then mis-modelled by ``soil_error`` (:meth:`Soil.scaled`) unless that is 0."""
    given = {k: params[k] for k in SOIL_VALUE_PARAMS if params.get(k) is not None}
    error = float(params.get("soil_error", 0.0))
    if given:
        missing = [k for k in SOIL_VALUE_PARAMS if k not in given]
        if missing:
            raise ConfigError(f"soil by value needs all of {', '.join(SOIL_VALUE_PARAMS)}; missing {', '.join(missing)}")
        soil = Soil(name="by_value", **{SOIL_VALUE_PARAMS[k][0]: float(v) * SOIL_VALUE_PARAMS[k][1] for k, v in given.items()})
    else:
        soil = load_soil(str(params["soil"]))
    return soil.scaled(error) if error != 0.0 else soil
