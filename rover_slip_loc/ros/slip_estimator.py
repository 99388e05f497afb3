"""``slip_estimator``: wheel odometry + IMU localization with model-based slip correction.

Subscribes ``joint_states`` (sensor_msgs/JointState) and ``imu/data`` (sensor_msgs/Imu) — the
contract is in :mod:`rover_slip_loc.ros.conversions` — pairs them by exact stamp and feeds each
pair to :class:`SlipCorrectedOdometry` (the assumed soil) and :class:`DeadReckoning`. On every
measurement (no timer) it publishes:

* ``odometry/slip_corrected`` and ``odometry/wheel_imu`` (nav_msgs/Odometry, ``odom_frame`` ->
  ``base_frame``, stamped with the measurement's stamp);
* ``wheel_slip`` (sensor_msgs/JointState): drive joint names, ``effort`` = estimated slip [-];
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): input counts, rejections by reason,
  resets, mean slip and health (also after every rejection).

The input handling is :class:`~rover_slip_loc.estimation.measurement_stream.MeasurementStream`, shared
with the offline rerun of :mod:`rover_slip_loc.evaluation`. Pairing: messages wait in a small
buffer (``max_pending`` per topic) for their partner of the same stamp. A waiting message is
dropped (counted ``unmatched_imu`` / ``unmatched_joint_states``) once the other topic delivers a
later stamp (its partner can no longer come: each topic is in order) or when the buffer is full.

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

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.physics.config import Soil, load_rover
from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import FILTER_PARAMETERS, Estimate
from rover_slip_loc.estimation.measurement_stream import ESTIMATOR_DEFAULTS as DEFAULTS
from rover_slip_loc.estimation.measurement_stream import (
    DR_ODOM_TOPIC,
    IMU_TOPIC,
    JOINT_TOPIC,
    SLIP_ODOM_TOPIC,
    SOIL_VALUE_PARAMS,
    Event,
    MeasurementStream,
    soil_from_parameters,
)
from rover_slip_loc.ros.run import run_node
from rover_slip_loc.ros.conversions import odometry_from_estimate, slip_message

NODE_NAME = "slip_estimator"
SLIP_TOPIC = "wheel_slip"
DIAGNOSTICS_TOPIC = "/diagnostics"

INPUT_QOS = OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)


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
        self.initial_pose = (
            float(p("initial_x_m").value),
            float(p("initial_y_m").value),
            math.radians(float(p("initial_heading_deg").value)),
        )
        self.stream = MeasurementStream(
            load_rover(), self.soil, self.initial_pose,
            loop_reset_threshold_s=float(p("loop_reset_threshold_s").value), max_pending=int(p("max_pending").value),
            on_event=self._on_event, filter_parameters={name: p(name).value for name, *_ in FILTER_PARAMETERS},
        )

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

    @property
    def counts(self) -> dict[str, int]:
        """The stream's input counters (:attr:`MeasurementStream.counts`, updated in place)."""
        return self.stream.counts

    # -- parameters ---------------------------------------------------------------------------

    def _declare_parameters(self) -> None:
        d = self.declare_parameter
        d("soil", DEFAULTS["soil"], ParameterDescriptor(description="assumed soil: a name of config/soils.yaml (ignored when the soil is given by value)"))
        d("soil_error", DEFAULTS["soil_error"], _float_descriptor("relative soil mis-modelling (Soil.scaled): c*(1+e), phi*(1-e), rho*(1-e); 0 = the soil as named", -0.9, 0.9))
        for name, (_, _, description, (low, high)) in SOIL_VALUE_PARAMS.items():
            d(name, Parameter.Type.DOUBLE, _float_descriptor(f"soil by value (all soil_* or none): {description}", low, high))
        d("initial_x_m", DEFAULTS["initial_x_m"], _float_descriptor("known initial east position [m]", -1e7, 1e7))
        d("initial_y_m", DEFAULTS["initial_y_m"], _float_descriptor("known initial north position [m]", -1e7, 1e7))
        d("initial_heading_deg", DEFAULTS["initial_heading_deg"], _float_descriptor("known initial heading from east, counter-clockwise [deg]", -360.0, 360.0))
        d("odom_frame", "odom", ParameterDescriptor(description="frame_id of the published odometry"))
        d("base_frame", "base_link", ParameterDescriptor(description="child_frame_id of the published odometry"))
        d("warn_throttle_s", 10.0, _float_descriptor("at most one warning per this many seconds (wall time) per kind", 0.0, 3600.0))
        d("loop_reset_threshold_s", DEFAULTS["loop_reset_threshold_s"], _float_descriptor("a backward stamp jump larger than this [s] resets the estimators (a looping bag); smaller ones are rejected as out of order", 0.0, 1e9))
        d("max_pending", DEFAULTS["max_pending"], _int_descriptor("messages per topic waiting for their partner of the same stamp", 1, 1000))
        for name, default, low, high, description in FILTER_PARAMETERS:
            d(name, default, ParameterDescriptor(description=description) if low is None else _float_descriptor(description, low, high))

    def _assumed_soil(self) -> Soil:
        declared = {name: self.get_parameter_or(name, None) for name in SOIL_VALUE_PARAMS}
        params = {name: None if par is None else par.value for name, par in declared.items()}
        params.update(soil=self.get_parameter("soil").value, soil_error=self.get_parameter("soil_error").value)
        return soil_from_parameters(params)

    # -- input --------------------------------------------------------------------------------

    def _warn(self, kind: str, text: str) -> None:
        # rclpy throttles per logging call site: all input warnings share this one throttle
        # (the counts in /diagnostics stay exact).
        self.get_logger().warning(f"[{kind}] {text}", throttle_duration_sec=self.warn_throttle_s)

    def _on_event(self, event: Event) -> None:
        if event.kind == "reset":
            self.get_logger().warning(f"estimators reset to the initial pose: {event.text}")
            if event.reason != "non_finite_estimate":
                return  # the message goes on: its outcome is reported
        else:
            self._warn(event.reason, f"skipped: {event.text}")
        self._publish_diagnostics()

    def _on_joint_state(self, msg: JointState) -> None:
        self._publish(self.stream.add_joint_state(msg).estimates)

    def _on_imu(self, msg: Imu) -> None:
        self._publish(self.stream.add_imu(msg).estimates)

    # -- output -------------------------------------------------------------------------------

    def _publish(self, estimates: tuple[Estimate, Estimate] | None) -> None:
        if estimates is None:
            return
        try:
            self._publish_estimates(*estimates)
        except Exception as exc:  # noqa: BLE001 - the node never dies on input
            self.stream.reject("estimator_failure", f"{type(exc).__name__}: {exc}")

    def _publish_estimates(self, slip: Estimate, dr: Estimate) -> None:
        # Pose and twist covariances are the filters' own (REP 105 rows; unestimated rows large).
        for pub, estimate in ((self.slip_odom_pub, slip), (self.dr_odom_pub, dr)):
            pub.publish(odometry_from_estimate(estimate, None, self.odom_frame, self.base_frame))
        self.slip_pub.publish(slip_message(slip))
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: localization"
        status.hardware_id = "rover"
        stream = self.stream
        mean_slip = float(np.mean(stream.last_estimate.slip)) if stream.last_estimate is not None else 0.0
        status.level = DiagnosticStatus.OK if stream.ok else DiagnosticStatus.WARN
        status.message = stream.last_event if stream.ok else stream.last_event[:200]
        values = dict(stream.counts)
        values["rejected_total"] = sum(stream.rejected.values())
        values.update({f"rejected_{reason}": n for reason, n in stream.rejected.items()})
        values["mean_slip"] = f"{mean_slip:.6f}"
        values["last_stamp_s"] = "none" if stream.last_used is None else f"{stream.last_used:.3f}"
        values["assumed_soil"] = self.soil.name
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self.diag_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    """Run ``slip_estimator`` until SIGINT / shutdown (exit code 2 on a config error)."""
    return run_node(NODE_NAME, SlipEstimatorNode, args, errors=(ConfigError,))


if __name__ == "__main__":
    sys.exit(main())
