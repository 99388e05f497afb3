"""``slip_estimator``: wheel odometry + IMU localization with model-based slip correction.

Subscribes ``joint_states`` (sensor_msgs/JointState, reliable by default, as ros2_control's
joint_state_broadcaster publishes) and ``imu/data`` (sensor_msgs/Imu, best effort by default:
SensorDataQoS, as IMU drivers publish) -- the contract is in
:mod:`rover_slip_loc.estimation.inputs` and docs/pipeline.md -- at any rates, with independent
stamps; integrates them into the estimator's periods of ``sample_period_s`` (60 s, METHOD §7;
:mod:`rover_slip_loc.estimation.periods`) and steps on each period the slip correction --
:class:`~rover_slip_loc.estimation.soil_bank.SoilBankOdometry` over the soils of
config/soils.yaml on the node's soil map, which without a map is the single-soil
:class:`SlipCorrectedOdometry` on the assumed soil -- and :class:`DeadReckoning`. At each
period close it publishes:

* ``odometry/slip_corrected`` and ``odometry/wheel_imu`` (nav_msgs/Odometry, ``odom_frame`` ->
  ``base_frame``, stamped with the measurement's stamp);
* ``wheel_slip`` (sensor_msgs/JointState): the ``drive_joints``, ``effort`` = estimated slip [-];
* between the closes, on incoming ``joint_states`` and at most ``publish_rate_hz`` in message
  time (default 20; 0: once per period), ``odometry/slip_corrected`` again: the last estimate
  carried over the open period's wheel increments with a growing covariance
  (:mod:`rover_slip_loc.estimation.propagation`), and its TF;
* ``odom_frame -> base_frame`` on TF (``publish_tf``, from the slip-corrected estimate) where
  ``tf2_ros`` is importable (every ROS install; the PyPI wheels have none: then one log line);
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), at start-up, on every output or
  rejection, and every second of wall time in between: input counts, rejections by reason,
  lost epochs, held gaps, resets, mean slip; WARN after a rejection, a loss, a held gap or a
  reset, with its reason, until the next clean measurement;
  the soil map's source, size and counts (``soil_maps_received``, ``soil_maps_rejected``,
  ``soil_map_outside``), WARN while a rejected map left the node without one.

Soil map (docs/soil_maps.md): ``soil_map_yaml`` loads one at start-up; ``soil_map``
(nav_msgs/OccupancyGrid, reliable, transient-local, depth 1: as nav2 map_server publishes, so a
map published before the node started still arrives) replaces it, read with the class table of
``soil_classes_yaml``. A map that does not load, holds a class id without a soil or does not
cover the initial pose is a one-line warning and a count, and the node keeps its previous map
or, without one, the single assumed soil. :attr:`SlipEstimatorNode.soil_map` is the active map,
:meth:`SlipEstimatorNode.soil_probabilities` the soil prior at a position.

The robot's own joint names (``drive_joints``, ``steer_joints``: other joints in
``joint_states`` are ignored, a configured one missing rejects the message) and its IMU's frame
and mounting (``imu_frame``, ``imu_rotation_rpy_deg``: readings rotated into base_link) are
parameters.

The input handling -- content and plausibility checks, stamps, period integration, timeouts
(message time, and the node's monotonic clock: a backlog is no silence), loss detection, gaps,
loops -- is :class:`~rover_slip_loc.estimation.measurement_stream.MeasurementStream`,
shared with the offline rerun (``evaluate --rerun``). Bad input never stops the node and is
never silent: skipped with a throttled warning and counted in ``/diagnostics``.

Parameters: one table, :data:`rover_slip_loc.estimation.parameters.SCHEMA` (every parameter
declared with its value, type, description, range; all read-only: read once at start-up, so
``ros2 param set`` is refused); ``config/slip_estimator.yaml`` holds each with a comment.
Values are read as ROS reads them (``8.2e5``, ``1e-3`` floats; an integer for a float parameter,
``soil_error:=0``, is that float: the node hands rclpy the checked values). A bad value, params
file or ``-p`` gives one line naming the key or file, what was wrong and what is allowed (exit
2, no traceback; :mod:`rover_slip_loc.ros.run`); an unknown key a warning naming it. Inputs: ``joint_states_qos`` and ``imu_qos``,
``reliable`` or ``best_effort`` each, ``input_depth`` messages each.
"""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.errors import ConfigError, MapError
from rover_slip_loc.estimation.estimators import Estimate
from rover_slip_loc.estimation.measurement_stream import (
    DR_ODOM_TOPIC,
    IMU_TOPIC,
    JOINT_TOPIC,
    SLIP_ODOM_TOPIC,
    Event,
    MeasurementStream,
)
from rover_slip_loc.estimation.inputs import seconds_from_time
from rover_slip_loc.estimation.parameters import NODE_NAME, SCHEMA, ParameterSpec, soil_from_parameters, validate
from rover_slip_loc.maps.soil_map import ClassTable, SoilMap, load_class_table, load_soil_map, soil_prior
from rover_slip_loc.ros.conversions import (
    odometry_from_estimate,
    quaternion_from_euler,
    slip_message,
    soil_map_from_occupancy_grid,
    time_from_seconds,
)
from rover_slip_loc.ros.run import parameter_values_from_args, run_node

SLIP_TOPIC = "wheel_slip"
SOIL_MAP_TOPIC = "soil_map"
DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTICS_PERIOD_S = 1.0  # [s] of wall time between /diagnostics without news (diagnostic_updater's default)
RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_ROS_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
              float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_ROS_ARRAY_TYPES = {bool: ParameterType.PARAMETER_BOOL_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                    float: ParameterType.PARAMETER_DOUBLE_ARRAY, str: ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a schema row: type, description, range, read-only (an
    array's range, which ROS applies to single numbers only, is in ``additional_constraints``)."""
    ros_type = (_ROS_ARRAY_TYPES if spec.length else _ROS_TYPES)[spec.type]
    d = ParameterDescriptor(name=spec.name, type=ros_type, description=spec.description,
                            additional_constraints=f"allowed: {spec.allowed}", read_only=spec.read_only)
    if spec.length:
        return d
    if spec.type is float and spec.low is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.type is int and spec.low is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return d


def tf2_broadcaster(node: Node) -> Any | None:
    """A ``tf2_ros.TransformBroadcaster`` of ``node``, or None where tf2_ros is not installed."""
    try:
        from tf2_ros import TransformBroadcaster
    except ImportError:
        return None
    return TransformBroadcaster(node)


def _override_values(kwargs: Mapping[str, Any], node_name: str = NODE_NAME) -> dict[str, Any]:
    """The values given to the node in-process: ``cli_args``, then ``parameter_overrides``
    (which win, as in rclpy)."""
    values = parameter_values_from_args(kwargs.get("cli_args") or (), node_name)
    values.update({p.name: p.value for p in kwargs.get("parameter_overrides") or ()})
    return values


def _checked_overrides(overrides: Sequence[Parameter] | None, given: Mapping[str, Any], checked: Mapping[str, Any]) -> list[Parameter]:
    """``overrides`` plus every schema parameter of ``given`` with its checked value (``0`` for a
    float parameter as ``0.0``): given to ``Node.__init__``, they replace what rclpy parsed from
    the command line and params files, which it would refuse at declaration or read otherwise."""
    result = {p.name: p for p in overrides or ()}
    result.update({name: Parameter(name, value=checked[name]) for name in given if name in checked})
    return list(result.values())


class SlipEstimatorNode(Node):
    """The ``slip_estimator`` node (see the module docstring).

    ``ros_args``: the process's ROS arguments (``main`` passes them) whose params files and
    ``-p`` values are validated before the node starts; ``tf_broadcaster``: anything with
    ``sendTransform(TransformStamped)`` instead of tf2_ros's. Raises ConfigError (one line:
    key, value, what is allowed) for a bad parameter value."""

    def __init__(self, node_name: str = NODE_NAME, *, ros_args: Sequence[str] = (), tf_broadcaster: Any = None, **kwargs) -> None:
        given = parameter_values_from_args(ros_args, node_name)
        given.update(_override_values(kwargs, node_name))
        checked, warnings = validate(given)  # before rclpy applies them: our one-line errors
        kwargs["parameter_overrides"] = _checked_overrides(kwargs.get("parameter_overrides"), given, checked)
        super().__init__(node_name, **kwargs)
        self.startup_warnings = warnings  # also logged; and notes logged once at start-up
        self.startup_notes: list[str] = []
        for warning in warnings:
            self.get_logger().warning(warning)
        params = {spec.name: self._declare(spec) for spec in SCHEMA}
        self.params, _ = validate(params)
        p = self.params
        self.odom_frame, self.base_frame = p["odom_frame"], p["base_frame"]
        self.warn_throttle_s = p["warn_throttle_s"]
        # The slip correction is the soil bank on the node's map (none yet: the assumed soil alone,
        # which equals the single-soil filter); a map loaded or received later takes effect at once.
        self.soil_map: SoilMap | None = None
        self.soil = soil_from_parameters(p)
        self.stream = MeasurementStream.from_parameters(p, on_event=self._on_event, soil_prior=self.soil_probabilities)
        self.soil = self.stream.soil
        self.initial_pose = self.stream.initial_pose

        joint_qos, imu_qos = (QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=p["input_depth"], reliability=RELIABILITY[p[name]])
                              for name in ("joint_states_qos", "imu_qos"))
        # Outputs: reliable, transient-local (a recorder or a late subscriber that joins after the
        # first measurements still gets them), as deep as the inputs.
        output_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=p["input_depth"], reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.slip_odom_pub = self.create_publisher(Odometry, SLIP_ODOM_TOPIC, output_qos)
        self.dr_odom_pub = self.create_publisher(Odometry, DR_ODOM_TOPIC, output_qos)
        self.slip_pub = self.create_publisher(JointState, SLIP_TOPIC, output_qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, output_qos)
        self.tf_broadcaster = None
        if p["publish_tf"]:
            self.tf_broadcaster = tf_broadcaster if tf_broadcaster is not None else tf2_broadcaster(self)
            if self.tf_broadcaster is None:
                self.startup_notes.append(
                    f"publish_tf: tf2_ros is not importable here (the PyPI ROS wheels have no tf2), so "
                    f"{self.odom_frame} -> {self.base_frame} is not broadcast; the odometry topics carry the same pose")
                self.get_logger().info(self.startup_notes[-1])
        self._last_slot = -math.inf  # the publish_rate_hz slot of message time of the last odometry
        self.propagated_published = 0
        self.create_subscription(JointState, JOINT_TOPIC, self._on_joint_state, joint_qos)
        self.create_subscription(Imu, IMU_TOPIC, self._on_imu, imu_qos)
        self._init_soil_map(p)
        self.get_logger().info(
            f"assumed soil {self.soil.name} (c {self.soil.c:.1f} Pa, phi {math.degrees(self.soil.phi):.2f} deg, "
            f"rho {self.soil.rho:.0f} kg/m^3); initial pose ({self.initial_pose[0]:g} m, {self.initial_pose[1]:g} m, "
            f"{math.degrees(self.initial_pose[2]):g} deg); frames {self.odom_frame} -> {self.base_frame}; "
            f"inputs {JOINT_TOPIC} {p['joint_states_qos']}, {IMU_TOPIC} {p['imu_qos']}, depth {p['input_depth']}; "
            f"period {p['sample_period_s']:g} s; imu/data frame {p['imu_frame'] or '(any)'}, "
            f"mounting rpy {list(p['imu_rotation_rpy_deg'])} deg")
        # /diagnostics from start-up, before any input, and at least every second of wall time
        # (diagnostic_updater's habit), whatever the inputs do or the clock (sim time) says.
        self._rate_mark, self._rates = (time.monotonic(), (0, 0)), (0.0, 0.0)
        self._publish_diagnostics()
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._periodic_diagnostics,
                                                    clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- soil map -----------------------------------------------------------------------------

    def _init_soil_map(self, p: Mapping[str, Any]) -> None:
        self.soil_map: SoilMap | None = None
        self.soil_map_source = "none"
        self.soil_map_error = ""  # the last rejection, while it left the node without a map
        self.soil_map_counts = {"soil_maps_received": 0, "soil_maps_rejected": 0, "soil_map_outside": 0}
        self._outside = False
        self.soil_class_table: ClassTable | None = None
        table_failed = False
        if p["soil_classes_yaml"]:
            try:
                self.soil_class_table = load_class_table(p["soil_classes_yaml"])
            except MapError as exc:
                self._reject_map(str(exc))
                table_failed = True  # never read the map with another table than the one asked for
        if p["soil_map_yaml"] and not table_failed:
            try:
                self._use_map(load_soil_map(p["soil_map_yaml"], self.soil_class_table), f"file {p['soil_map_yaml']}")
            except MapError as exc:
                self._reject_map(str(exc))
        # As nav2 map_server publishes: reliable, transient-local, the last map only.
        map_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(OccupancyGrid, SOIL_MAP_TOPIC, self._on_soil_map, map_qos)

    def _use_map(self, soil_map: SoilMap, source: str) -> None:
        x, y = self.initial_pose[0], self.initial_pose[1]
        if not soil_map.contains(x, y):
            x0, x1, y0, y1 = soil_map.extent
            raise MapError(f"{soil_map.source} does not cover the initial pose ({x:g}, {y:g}) m: it spans "
                           f"x {x0:g}..{x1:g} m, y {y0:g}..{y1:g} m")
        if self.soil_class_table is None:  # a map file's own table also reads later maps on the topic
            self.soil_class_table = soil_map.table()
        self.soil_map, self.soil_map_source, self.soil_map_error = soil_map, source, ""
        ny, nx = soil_map.shape
        self.get_logger().info(f"soil map from {source}: {nx} x {ny} cells of {soil_map.resolution:g} m, "
                               f"soils {', '.join(soil_map.soils)}")

    def _reject_map(self, text: str) -> None:
        self.soil_map_counts["soil_maps_rejected"] += 1
        keeping = f"keeping the map from {self.soil_map_source}" if self.soil_map is not None else f"using the single soil {self.soil.name}"
        if self.soil_map is None:
            self.soil_map_error = text
        self.get_logger().warning(f"soil map rejected: {text}; {keeping}")

    def _on_soil_map(self, msg: OccupancyGrid) -> None:
        self.soil_map_counts["soil_maps_received"] += 1
        source = f"topic {self.resolve_topic_name(SOIL_MAP_TOPIC)}"
        try:
            if self.soil_class_table is None:
                raise MapError(f"a map on {source} needs a class table: set soil_classes_yaml (or soil_map_yaml)")
            self._use_map(soil_map_from_occupancy_grid(msg, self.soil_class_table, source=f"soil map on {source}"), source)
        except MapError as exc:
            self._reject_map(str(exc))
        self._publish_diagnostics()

    def soil_probabilities(self, x: float, y: float) -> dict[str, float]:
        """The soil prior at ``(x, y)`` [m] (the estimate's frame): the active map's
        :meth:`SoilMap.soil_probabilities` inside it, ``{assumed soil: 1.0}`` without a map or
        outside it (:func:`~rover_slip_loc.maps.soil_map.soil_prior`). Sums to 1."""
        return soil_prior(self.soil_map, x, y, self.soil.name)

    def _check_soil_map_coverage(self, estimate: Estimate) -> None:
        if self.soil_map is None:
            return
        outside = not self.soil_map.contains(float(estimate.x), float(estimate.y))
        if outside:
            self.soil_map_counts["soil_map_outside"] += 1
            if not self._outside:
                self._warn("soil_map_outside", f"estimate ({float(estimate.x):.1f}, {float(estimate.y):.1f}) m is outside "
                                               f"the soil map from {self.soil_map_source}: the single soil {self.soil.name} there")
        self._outside = outside

    def _declare(self, spec: ParameterSpec) -> Any:
        try:
            return self.declare_parameter(spec.name, spec.default, descriptor(spec)).value
        except ParameterException as exc:  # a value our validation let through but rclpy refused
            raise ConfigError(f"{NODE_NAME}: {spec.name}: {exc.args[0]}; allowed is {spec.allowed}") from None

    @property
    def counts(self) -> dict[str, int]:
        """The stream's input counters (:attr:`MeasurementStream.counts`, updated in place)."""
        return self.stream.counts

    # -- input --------------------------------------------------------------------------------

    def _warn(self, kind: str, text: str) -> None:
        # rclpy throttles per logging call site: all input warnings share this one throttle
        # (the counts in /diagnostics stay exact).
        self.get_logger().warning(f"[{kind}] {text}", throttle_duration_sec=self.warn_throttle_s)

    def _on_event(self, event: Event) -> None:
        if event.kind == "reset":
            self.get_logger().warning(f"estimators reset to the initial pose: {event.text}")
            return  # the message goes on: its outputs carry the WARN
        elif event.kind in ("rejected", "timeout", "refused"):
            self._warn(event.reason, f"skipped: {event.text}" if event.kind == "rejected" else event.text)
        else:  # lost epochs, a held gap: the measurement's own output carries the WARN
            self._warn(event.reason, event.text)
            return
        self._publish_diagnostics()

    def _on_joint_state(self, msg: JointState) -> None:
        outputs = self.stream.add_joint_state(msg, arrival_s=time.monotonic()).outputs
        self._publish(outputs)
        rate = self.params["publish_rate_hz"]
        # At most one output per 1 / publish_rate_hz slot of message time: the slot checked on the
        # message's stamp first (the propagated estimate is stamped with the newest wheel sample).
        if not outputs and rate > 0.0 and math.floor(seconds_from_time(msg.header.stamp) * rate) > self._last_slot:
            self._publish_propagated()

    def _publish_propagated(self) -> None:
        """Between period closes: the propagated estimate (REP 105: odom -> base_link continuous
        at control rate)."""
        estimate = self.stream.propagated()
        if estimate is None:
            return
        slot = math.floor(estimate.stamp * self.params["publish_rate_hz"])
        if slot <= self._last_slot:
            return
        try:
            self.slip_odom_pub.publish(odometry_from_estimate(estimate, None, self.odom_frame, self.base_frame))
            if self.tf_broadcaster is not None:
                self.tf_broadcaster.sendTransform(self.transform(estimate))
        except Exception as exc:  # noqa: BLE001 - the node never dies on input
            self.stream.reject("estimator_failure", f"{type(exc).__name__}: {exc}")
            return
        self._last_slot = slot
        self.propagated_published += 1

    def _on_imu(self, msg: Imu) -> None:
        self._publish(self.stream.add_imu(msg, arrival_s=time.monotonic()).outputs)

    # -- output -------------------------------------------------------------------------------

    def _publish(self, outputs: Sequence[tuple[Estimate, Estimate]]) -> None:
        for estimates in outputs:  # two where a message confirmed a jump
            try:
                self._publish_estimates(*estimates)
            except Exception as exc:  # noqa: BLE001 - the node never dies on input
                self.stream.reject("estimator_failure", f"{type(exc).__name__}: {exc}")

    def _publish_estimates(self, slip: Estimate, dr: Estimate) -> None:
        # Pose and twist covariances are the filters' own (REP 105 rows; unestimated rows large).
        self._last_slot = math.floor(slip.stamp * self.params["publish_rate_hz"])
        self._check_soil_map_coverage(slip)
        for pub, estimate in ((self.slip_odom_pub, slip), (self.dr_odom_pub, dr)):
            pub.publish(odometry_from_estimate(estimate, None, self.odom_frame, self.base_frame))
        self.slip_pub.publish(slip_message(slip, drive_joints=self.params["drive_joints"]))
        if self.tf_broadcaster is not None:
            self.tf_broadcaster.sendTransform(self.transform(slip))
        self._publish_diagnostics()

    def transform(self, estimate: Estimate) -> TransformStamped:
        """``odom_frame -> base_frame`` of an estimate, stamped with its stamp (REP 105)."""
        t = TransformStamped()
        t.header.stamp = time_from_seconds(estimate.stamp)
        t.header.frame_id = self.odom_frame
        t.child_frame_id = self.base_frame
        t.transform.translation.x = float(estimate.x)
        t.transform.translation.y = float(estimate.y)
        t.transform.rotation = quaternion_from_euler(0.0, 0.0, float(estimate.psi))
        return t

    def _periodic_diagnostics(self) -> None:
        """Every DIAGNOSTICS_PERIOD_S of wall time: the input rates since the last tick, then
        the diagnostics."""
        now = time.monotonic()
        counts = (self.stream.counts["joint_states_received"], self.stream.counts["imu_received"])
        last_t, last_counts = self._rate_mark
        self._rate_mark = (now, counts)
        self._rates = tuple((c - c0) / (now - last_t) for c, c0 in zip(counts, last_counts))
        self._publish_diagnostics()

    def _input_rates(self) -> dict[str, str]:
        """Messages per second of wall time per input topic over the last diagnostics period."""
        return {"joint_states_rate_hz": f"{self._rates[0]:.1f}", "imu_rate_hz": f"{self._rates[1]:.1f}"}

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: localization"
        status.hardware_id = "rover"
        stream = self.stream
        mean_slip = float(np.mean(stream.last_estimate.slip)) if stream.last_estimate is not None else 0.0
        status.level = DiagnosticStatus.OK if stream.ok and not self.soil_map_error else DiagnosticStatus.WARN
        status.message = stream.last_event[:200]
        values: dict[str, Any] = dict(stream.counts)
        values["odometry_propagated"] = self.propagated_published
        values["pending"] = stream.pending
        values["rejected_total"] = sum(stream.rejected.values())
        values.update({f"rejected_{reason}": n for reason, n in stream.rejected.items()})
        values["mean_slip"] = f"{mean_slip:.6f}"
        values["last_stamp_s"] = "none" if stream.last_used is None else f"{stream.last_used:.3f}"
        values["assumed_soil"] = self.soil.name
        values["joint_states_qos"], values["imu_qos"] = self.params["joint_states_qos"], self.params["imu_qos"]
        values.update(self._input_rates())
        values["soil_map"] = self.soil_map_source
        m = self.soil_map
        values["soil_map_cells"] = "none" if m is None else f"{m.shape[1]}x{m.shape[0]}@{m.resolution:g}m"
        values.update(self.soil_map_counts)
        values["soil_map_error"] = self.soil_map_error[:200] or "none"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self.diag_pub.publish(array)


def help_text() -> str:
    """``slip_estimator --help``: usage and every parameter, from the schema."""
    lines = [
        f"usage: {NODE_NAME} [--ros-args [--params-file FILE] [-p NAME:=VALUE ...]]",
        "",
        "Wheel odometry + IMU localization with model-based slip correction: subscribes",
        f"{JOINT_TOPIC}, {IMU_TOPIC} (and a soil map on {SOIL_MAP_TOPIC}); publishes {SLIP_ODOM_TOPIC}, {DR_ODOM_TOPIC}, {SLIP_TOPIC}, {DIAGNOSTICS_TOPIC} (and TF).",
        "Values as ROS reads them (8.2e5 is a float; 0 for a float parameter is 0.0). A wrong value, params file",
        "or -p: one line naming it, exit code 2. SIGINT/SIGTERM at any moment: exit code 0.",
        "Parameters (all read-only; config/slip_estimator.yaml documents each):",
    ]
    for spec in SCHEMA:
        default = list(spec.default) if spec.length else spec.default
        lines.append(f"  {spec.name:<26} default {default!r}; {spec.allowed}")
    return "\n".join(lines) + "\n"


def main(args: list[str] | None = None) -> int:
    """Run ``slip_estimator`` until SIGINT/SIGTERM (exit 0); exit 2 on a bad parameter."""
    argv = sys.argv if args is None else args
    return run_node(NODE_NAME, lambda: SlipEstimatorNode(ros_args=argv), args, errors=(ConfigError,),
                    own_signals=True, help_text=help_text())


if __name__ == "__main__":
    sys.exit(main())
