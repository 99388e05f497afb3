"""``slip_estimator``: wheel odometry + IMU localization with model-based slip correction.

Subscribes ``joint_states`` (sensor_msgs/JointState) and ``imu/data`` (sensor_msgs/Imu) — the
contract is in :mod:`rover_slip_loc.ros_conversions` — pairs them by exact stamp and feeds each
pair to :class:`SlipCorrectedOdometry` (the assumed soil) and :class:`DeadReckoning`. On every
measurement (no timer) it publishes:

* ``odometry/slip_corrected`` and ``odometry/wheel_imu`` (nav_msgs/Odometry, ``odom_frame`` ->
  ``base_frame``, stamped with the measurement's stamp);
* ``wheel_slip`` (sensor_msgs/JointState): drive joint names, ``effort`` = estimated slip [-];
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): input counts, rejections by reason,
  resets, mean slip and health (also after every rejection).

Pairing: messages wait in a small buffer (``max_pending`` per topic) for their partner of the
same stamp. A waiting message is dropped (counted ``unmatched_imu`` / ``unmatched_joint_states``)
once the other topic delivers a later stamp (its partner can no longer come: each topic is in
order) or when the buffer is full.

Bad input never stops the node: NaN/inf, unequal lengths, missing/unknown/duplicate joints,
bad orientation, stamps repeated or out of order — skipped with a throttled warning and counted.
A backward jump of the stamps by more than ``loop_reset_threshold_s`` (a looping bag) resets
both estimators to the initial pose instead (counted as ``resets``). A non-finite estimate is
never published (counted ``non_finite_estimate``; both estimators are reset).

Soil: ``soil`` names a soil of ``config/soils.yaml``; ``soil_error`` mis-models it as in
METHOD §7 (:meth:`Soil.scaled`). Or give the soil by value: all of ``soil_c_pa``,
``soil_phi_deg``, ``soil_n``, ``soil_kc``, ``soil_kphi``, ``soil_kx_m``, ``soil_ky_m``,
``soil_rho_kgm3`` (all or none; ``soil_error`` then still applies).
"""
from __future__ import annotations

import math
import sys
from collections import OrderedDict

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.config import Soil, load_rover, load_soil
from rover_slip_loc.errors import ConfigError, MeasurementError, RoverSlipLocError
from rover_slip_loc.estimators import DeadReckoning, Estimate, Measurement, SlipCorrectedOdometry
from rover_slip_loc.ros_conversions import (
    REASONS,
    InputError,
    estimate_is_finite,
    imu_inputs_from_imu,
    measurement_from_messages,
    odometry_from_estimate,
    slip_message,
    wheel_inputs_from_joint_state,
)

NODE_NAME = "slip_estimator"
JOINT_TOPIC = "joint_states"
IMU_TOPIC = "imu/data"
SLIP_ODOM_TOPIC = "odometry/slip_corrected"
DR_ODOM_TOPIC = "odometry/wheel_imu"
SLIP_TOPIC = "wheel_slip"
DIAGNOSTICS_TOPIC = "/diagnostics"

NODE_REASONS = (
    "repeated_stamp",
    "out_of_order",
    "unmatched_imu",
    "unmatched_joint_states",
    "estimator_failure",
    "non_finite_estimate",
)
ALL_REASONS = REASONS + NODE_REASONS

INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)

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


def _float_descriptor(description: str, low: float, high: float) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=description,
        floating_point_range=[FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)],
    )


def _int_descriptor(description: str, low: int, high: int) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, integer_range=[IntegerRange(from_value=low, to_value=high, step=1)])


class SlipEstimatorNode(Node):
    """The ``slip_estimator`` node (see the module docstring). Raises ConfigError at
    construction for an unknown soil or an incomplete soil-by-value."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._declare_parameters()
        p = self.get_parameter
        self.soil = self._assumed_soil()
        self.odom_frame = str(p("odom_frame").value)
        self.base_frame = str(p("base_frame").value)
        self.warn_throttle_s = float(p("warn_throttle_s").value)
        self.loop_reset_threshold_s = float(p("loop_reset_threshold_s").value)
        self.max_pending = int(p("max_pending").value)
        self.initial_pose = (
            float(p("initial_x_m").value),
            float(p("initial_y_m").value),
            math.radians(float(p("initial_heading_deg").value)),
        )
        self.rover = load_rover()
        self.slip_corrected = SlipCorrectedOdometry(self.rover, self.soil, self.initial_pose)
        self.dead_reckoning = DeadReckoning(self.rover, self.initial_pose)

        self.counts = {"joint_states_received": 0, "imu_received": 0, "measurements_used": 0, "resets": 0}
        self.rejected = dict.fromkeys(ALL_REASONS, 0)
        self._pending_js: OrderedDict[tuple[int, int], JointState] = OrderedDict()
        self._pending_imu: OrderedDict[tuple[int, int], Imu] = OrderedDict()
        self._last_used: float | None = None  # stamp of the last measurement fed [s]
        self._last_seen = {JOINT_TOPIC: None, IMU_TOPIC: None}  # newest stamp per topic [s]
        self._last_event = "no input yet"
        self._last_ok = True
        self._last_estimate: Estimate | None = None

        self.slip_odom_pub = self.create_publisher(Odometry, SLIP_ODOM_TOPIC, OUTPUT_QOS)
        self.dr_odom_pub = self.create_publisher(Odometry, DR_ODOM_TOPIC, OUTPUT_QOS)
        self.slip_pub = self.create_publisher(JointState, SLIP_TOPIC, OUTPUT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, OUTPUT_QOS)
        self.create_subscription(JointState, JOINT_TOPIC, self._on_joint_state, INPUT_QOS)
        self.create_subscription(Imu, IMU_TOPIC, self._on_imu, INPUT_QOS)
        self.get_logger().info(
            f"assumed soil {self.soil.name} (c {self.soil.c:.1f} Pa, phi {math.degrees(self.soil.phi):.2f} deg, "
            f"rho {self.soil.rho:.0f} kg/m^3); initial pose ({self.initial_pose[0]:g} m, {self.initial_pose[1]:g} m, "
            f"{math.degrees(self.initial_pose[2]):g} deg); frames {self.odom_frame} -> {self.base_frame}"
        )

    # -- parameters ---------------------------------------------------------------------------

    def _declare_parameters(self) -> None:
        d = self.declare_parameter
        d("soil", "drift", ParameterDescriptor(description="assumed soil: a name of config/soils.yaml (ignored when the soil is given by value)"))
        d("soil_error", 0.0, _float_descriptor("relative soil mis-modelling (Soil.scaled): c*(1+e), phi*(1-e), rho*(1-e); 0 = the soil as named", -0.9, 0.9))
        for name, (_, _, description, (low, high)) in SOIL_VALUE_PARAMS.items():
            d(name, Parameter.Type.DOUBLE, _float_descriptor(f"soil by value (all soil_* or none): {description}", low, high))
        d("initial_x_m", 0.0, _float_descriptor("known initial east position [m]", -1e7, 1e7))
        d("initial_y_m", 0.0, _float_descriptor("known initial north position [m]", -1e7, 1e7))
        d("initial_heading_deg", 0.0, _float_descriptor("known initial heading from east, counter-clockwise [deg]", -360.0, 360.0))
        d("odom_frame", "odom", ParameterDescriptor(description="frame_id of the published odometry"))
        d("base_frame", "base_link", ParameterDescriptor(description="child_frame_id of the published odometry"))
        d("warn_throttle_s", 10.0, _float_descriptor("at most one warning per this many seconds (wall time) per kind", 0.0, 3600.0))
        d("loop_reset_threshold_s", 600.0, _float_descriptor("a backward stamp jump larger than this [s] resets the estimators (a looping bag); smaller ones are rejected as out of order", 0.0, 1e9))
        d("max_pending", 10, _int_descriptor("messages per topic waiting for their partner of the same stamp", 1, 1000))

    def _assumed_soil(self) -> Soil:
        values = {name: self.get_parameter_or(name, None) for name in SOIL_VALUE_PARAMS}
        given = {name: par.value for name, par in values.items() if par is not None and par.value is not None}
        error = float(self.get_parameter("soil_error").value)
        if given:
            missing = [name for name in SOIL_VALUE_PARAMS if name not in given]
            if missing:
                raise ConfigError(f"soil by value needs all of {', '.join(SOIL_VALUE_PARAMS)}; missing {', '.join(missing)}")
            fields = {SOIL_VALUE_PARAMS[n][0]: float(v) * SOIL_VALUE_PARAMS[n][1] for n, v in given.items()}
            soil = Soil(name="by_value", **fields)
        else:
            soil = load_soil(str(self.get_parameter("soil").value))
        return soil.scaled(error) if error != 0.0 else soil

    # -- input --------------------------------------------------------------------------------

    def _warn(self, kind: str, text: str) -> None:
        # rclpy throttles per logging call site: all input warnings share this one throttle
        # (the counts in /diagnostics stay exact).
        self.get_logger().warning(f"[{kind}] {text}", throttle_duration_sec=self.warn_throttle_s)

    def _reject(self, reason: str, text: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self._last_event = f"rejected ({reason}): {text}"
        self._last_ok = False
        self._warn(reason, f"skipped: {text}")
        self._publish_diagnostics()

    def _check_order(self, topic: str, stamp: float) -> bool:
        """Order checks on arrival; True if the message may be buffered. A large backward jump
        resets the estimators (and is then accepted)."""
        newest = max((s for s in (self._last_used, self._last_seen[topic]) if s is not None), default=None)
        if newest is None or stamp > newest:
            return True
        if newest - stamp > self.loop_reset_threshold_s:
            self.reset(f"{topic} stamp jumped back from {newest:.3f} s to {stamp:.3f} s")
            return True
        if stamp == newest:
            self._reject("repeated_stamp", f"{topic} stamped {stamp:.3f} s repeats a stamp already received")
        else:
            self._reject("out_of_order", f"{topic} stamped {stamp:.3f} s is older than {newest:.3f} s")
        return False

    def reset(self, why: str) -> None:
        """Both estimators back to the initial pose; buffers cleared (counted as a reset)."""
        self.slip_corrected.reset()
        self.dead_reckoning.reset()
        self._pending_js.clear()
        self._pending_imu.clear()
        self._last_used = None
        self._last_seen = dict.fromkeys(self._last_seen)
        self.counts["resets"] += 1
        self._last_event = f"reset: {why}"
        self.get_logger().warning(f"estimators reset to the initial pose: {why}")

    def _on_joint_state(self, msg: JointState) -> None:
        self.counts["joint_states_received"] += 1
        self._receive(JOINT_TOPIC, msg)

    def _on_imu(self, msg: Imu) -> None:
        self.counts["imu_received"] += 1
        self._receive(IMU_TOPIC, msg)

    def _receive(self, topic: str, msg: JointState | Imu) -> None:
        try:
            self._receive_checked(topic, msg)
        except Exception as exc:  # noqa: BLE001 - the node never dies on input
            self._reject("estimator_failure", f"{type(exc).__name__}: {exc}")

    def _receive_checked(self, topic: str, msg: JointState | Imu) -> None:
        try:
            if topic == JOINT_TOPIC:
                stamp = wheel_inputs_from_joint_state(msg)[0]
            else:
                stamp = imu_inputs_from_imu(msg)[0]
        except InputError as exc:
            self._reject(exc.reason, str(exc))
            return
        if not self._check_order(topic, stamp):
            return
        self._last_seen[topic] = stamp
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        mine, other = (self._pending_js, self._pending_imu) if topic == JOINT_TOPIC else (self._pending_imu, self._pending_js)
        other_reason = "unmatched_imu" if topic == JOINT_TOPIC else "unmatched_joint_states"
        # The other topic's messages older than this one can no longer be matched.
        for old in [k for k in other if k < key]:
            del other[old]
            self._reject(other_reason, f"{'imu/data' if topic == JOINT_TOPIC else 'joint_states'} stamped "
                         f"{old[0] + 1e-9 * old[1]:.3f} s had no partner on {topic}")
        partner = other.pop(key, None)
        if partner is None:
            mine[key] = msg
            while len(mine) > self.max_pending:
                old, _ = mine.popitem(last=False)
                self._reject("unmatched_joint_states" if topic == JOINT_TOPIC else "unmatched_imu",
                             f"{topic} stamped {old[0] + 1e-9 * old[1]:.3f} s: buffer full ({self.max_pending}) before its partner came")
            return
        js, imu = (msg, partner) if topic == JOINT_TOPIC else (partner, msg)
        try:
            m = measurement_from_messages(js, imu)
        except InputError as exc:
            self._reject(exc.reason, str(exc))
            return
        self._use(m)

    def _use(self, m: Measurement) -> None:
        try:
            slip = self.slip_corrected.step(m)
            dr = self.dead_reckoning.step(m)
        except MeasurementError as exc:
            self._reject("out_of_order" if "older" in str(exc) else "invalid_measurement", str(exc))
            return
        except (RoverSlipLocError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            self._reject("estimator_failure", f"{type(exc).__name__}: {exc}")
            return
        self._last_used = m.stamp
        if not (estimate_is_finite(slip) and estimate_is_finite(dr)):
            self.rejected["non_finite_estimate"] += 1
            self.reset(f"non-finite estimate at {m.stamp:.3f} s (not published)")
            self._last_ok = False
            self._publish_diagnostics()
            return
        self.counts["measurements_used"] += 1
        self._last_estimate = slip
        self._last_event = f"measurement at {m.stamp:.3f} s used"
        self._last_ok = True
        self._publish(slip, dr)

    # -- output -------------------------------------------------------------------------------

    def twist_variances(self, estimate: Estimate, slip_sigma: float) -> tuple[float, float, float]:
        """(u, v, yaw rate) variances from the estimator's own uncertainty model."""
        speed = math.hypot(estimate.u, estimate.v)
        sigma = speed * math.hypot(self.slip_corrected.uncertainty.speed_sigma_fraction, slip_sigma) + 1e-6
        return sigma**2, sigma**2, self.slip_corrected.imu.yaw_rate_sigma**2

    def _publish(self, slip: Estimate, dr: Estimate) -> None:
        sc = self.slip_corrected
        slip_sigma = sc.uncertainty.slip_floor + sc.uncertainty.slip_relative_sigma * float(np.mean(np.abs(slip.slip)))
        self.slip_odom_pub.publish(odometry_from_estimate(
            slip, None, self.odom_frame, self.base_frame, twist_variances=self.twist_variances(slip, slip_sigma)))
        self.dr_odom_pub.publish(odometry_from_estimate(
            dr, None, self.odom_frame, self.base_frame, twist_variances=self.twist_variances(dr, self.dead_reckoning.uncertainty.slip_sigma)))
        self.slip_pub.publish(slip_message(slip))
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: localization"
        status.hardware_id = "rover"
        rejected_total = sum(self.rejected.values())
        mean_slip = float(np.mean(self._last_estimate.slip)) if self._last_estimate is not None else 0.0
        if self._last_ok:
            status.level = DiagnosticStatus.OK
            status.message = self._last_event
        else:
            status.level = DiagnosticStatus.WARN
            status.message = self._last_event[:200]
        values = dict(self.counts)
        values["rejected_total"] = rejected_total
        values.update({f"rejected_{reason}": n for reason, n in self.rejected.items()})
        values["mean_slip"] = f"{mean_slip:.6f}"
        values["last_stamp_s"] = "none" if self._last_used is None else f"{self._last_used:.3f}"
        values["assumed_soil"] = self.soil.name
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self.diag_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    """Run ``slip_estimator`` until SIGINT / shutdown."""
    rclpy.init(args=args)
    node: SlipEstimatorNode | None = None
    status = 0
    try:
        node = SlipEstimatorNode()
        rclpy.spin(node)
    except ConfigError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(exc))
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
