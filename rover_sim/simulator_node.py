"""``simulator``: publishes the reference traverse (or a traverse scenario) as sensor topics.

At construction the truth is computed up front (:func:`run_traverse`) and the noisy sensor
samples drawn (:func:`sample_measurements`, ``seed``). Then one epoch per 60 s of sim time,
each stamped with the sim time ``t_k``:

* ``/clock`` (rosgraph_msgs/Clock) = ``t_k`` first — the simulator owns the clock (it does not
  itself use sim time: its timers run on the steady clock);
* ``joint_states`` (sensor_msgs/JointState, contract of :mod:`rover_slip_loc.ros.conversions`;
  wheel angles integrated from the sampled rates; ``effort`` = the drive wheels' torques [N m]
  when the sensor set has a torque sensor, e.g. ``paper_torque``, else empty);
* ``imu/data`` (sensor_msgs/Imu, covariances from :class:`SensorNoise`);
* ``ground_truth/odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, zero covariance).

Pacing (nothing is lost, by default): publishing starts once joint_states and imu/data have
``wait_for_subscribers`` matched subscriptions (default 1; and ground_truth/odom one); then
an epoch goes out only while fewer than ``max_in_flight`` (default 10) are unanswered by the
estimator's ``odometry/slip_corrected`` (:class:`~rover_slip_loc.ros.pacing.InFlightWindow`;
no estimator running: no window). Publishers are reliable keep-all. ``real_time_factor`` > 0
also spaces the epochs 60 / factor wall seconds apart; 0 (default) goes as fast as the
estimator answers. ``max_in_flight: 0`` with ``real_time_factor: 0`` is the explicit "as fast
as possible" mode (a burst: the estimator's input depth must hold it). At the end the node
waits (at most 5 s) for the reliable acknowledgements, then sets ``finished``: ``main`` exits
with ``exit_at_end`` and idles otherwise. SIGINT/SIGTERM end it cleanly (exit 0).

In-process: construct with ``autostart=False`` and call :meth:`publish_next` to step.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.physics.config import load_rover
from rover_slip_loc.errors import RoverSlipLocError
from rover_slip_loc.ros.pacing import DEFAULT_ACK_TOPIC, DEFAULT_MAX_IN_FLIGHT, InFlightWindow
from rover_slip_loc.ros.run import declare_read_only, run_node
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement, quaternion_from_euler, time_from_seconds
from rover_slip_loc.physics.rover_model import VEHICLE_MODELS
from rover_slip_loc.physics.config import check_choice
from rover_sim.sensors import DEFAULT_SENSOR_SET, SensorNoise, load_sensor_set, sample_measurements
from rover_sim.traverse import TraverseConfig, run_traverse

NODE_NAME = "simulator"
QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
FAST_PAUSE_S = 0.005  # wall pause per epoch with real_time_factor 0
WAIT_TICK_S = 0.05
ACK_TIMEOUT_S = 5.0


def imu_covariances(noise: SensorNoise, gravity: float) -> dict[str, list[float]]:
    """Imu covariances (row-major 3x3) from the sensor noise: roll/pitch from the tilt error
    (white noise plus the sinusoidal drift's variance), yaw from the heading noise; the yaw-rate
    noise on all three rates; the specific force's error from the tilt error times g. Epochs
    without a heading (no heading sensor, or between fixes) get ``orientation_covariance[0] = -1``
    from :func:`imu_from_measurement` instead ("not provided", REP 145)."""
    tilt_var = math.radians(noise.tilt_noise_deg) ** 2 + 0.5 * math.radians(noise.tilt_drift_deg) ** 2
    heading_var = math.radians(noise.heading_sigma_deg or 0.0) ** 2  # unused without a heading sensor
    rate_var = math.radians(noise.yaw_rate_sigma_degps) ** 2
    accel_var = gravity**2 * tilt_var
    return {
        "orientation_covariance": np.diag([tilt_var, tilt_var, heading_var]).ravel().tolist(),
        "angular_velocity_covariance": np.diag([rate_var] * 3).ravel().tolist(),
        "linear_acceleration_covariance": np.diag([accel_var] * 3).ravel().tolist(),
    }


def _int_range(low: int, high: int) -> dict:
    return {"integer_range": [IntegerRange(from_value=low, to_value=high, step=1)]}


PARAMETERS = (  # name, default, description, descriptor ranges; all read once at start-up (read-only)
    ("scenario", "", "traverse scenario file (kind: traverse); empty = config/scenarios/reference_traverse.yaml", {}),
    ("seed", 1, "seed of the sensor noise", _int_range(0, 2**31 - 1)),
    ("real_time_factor", 0.0, "sim seconds per wall second; 0 = as fast as the subscribers take them",
     {"floating_point_range": [FloatingPointRange(from_value=0.0, to_value=1e6, step=0.0)]}),
    ("wait_for_subscribers", 1, "publish only once joint_states and imu/data have this many matched subscriptions "
     "(and ground_truth/odom one)", _int_range(0, 100)),
    ("max_in_flight", DEFAULT_MAX_IN_FLIGHT, f"at most this many epochs unanswered on {DEFAULT_ACK_TOPIC} "
     "(the estimator's output); 0 = as fast as possible", _int_range(0, 1_000_000)),
    ("max_epochs", 0, "publish at most this many epochs (0 = the whole traverse), for short runs", _int_range(0, 1_000_000)),
    ("sensor_set", DEFAULT_SENSOR_SET, "sensor set of config/sensor_sets.yaml (paper: no heading sensor, "
     "Imu.orientation_covariance[0] = -1, no torques, empty JointState.effort; paper_torque: drive torques in effort)", {}),
    ("exit_at_end", True, "exit when the traverse is published (else idle)", {}),
    ("truth_model", "paper", "vehicle model of the simulated world: paper (one wheel rate, slip against the rover's "
     "speed) or per_wheel (per-wheel slip, electronic differential); the slip estimator assumes paper", {}),
    ("odom_frame", "odom", "frame_id of ground_truth/odom", {}),
    ("base_frame", "base_link", "child_frame_id of ground_truth/odom and frame_id of the sensors", {}),
)


class SimulatorNode(Node):
    """The ``simulator`` node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME, *, autostart: bool = True, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        for name, default, description, ranges in PARAMETERS:
            declare_read_only(self, name, default, description, **ranges)
        p = self.get_parameter
        scenario = str(p("scenario").value)
        self.seed = int(p("seed").value)
        self.real_time_factor = float(p("real_time_factor").value)
        self.wait_for_subscribers = int(p("wait_for_subscribers").value)
        self.exit_at_end = bool(p("exit_at_end").value)
        self.odom_frame = str(p("odom_frame").value)
        self.base_frame = str(p("base_frame").value)

        rover = load_rover()
        cfg = TraverseConfig.load(scenario or None)
        truth_model = check_choice("truth_model", p("truth_model").value, VEHICLE_MODELS)
        self.run = run_traverse(rover, cfg, vehicle_model=truth_model)
        self.trajectory = self.run.trajectory
        noise = load_sensor_set(str(p("sensor_set").value))
        self.measurements = sample_measurements(self.trajectory, noise, self.seed, rover.wheel_radius, rover.gravity)
        max_epochs = int(p("max_epochs").value)
        if max_epochs:
            self.measurements = self.measurements[:max_epochs]
        self._imu_cov = imu_covariances(noise, rover.gravity)
        t = self.trajectory.t[: len(self.measurements)]
        rates = np.array([m.wheel_rates for m in self.measurements])
        dt = np.concatenate([[0.0], np.diff(t)])
        self.wheel_angles = np.cumsum(rates * dt[:, None], axis=0)
        self.index = 0
        self.finished = False
        self.get_logger().info(
            f"traverse {scenario or 'reference_traverse'}: {len(t)} epochs over {t[-1] / 3600.0:.2f} h, "
            f"sensor set {noise.name}, sensor noise seed {self.seed}, real_time_factor {self.real_time_factor:g}"
        )

        self.window = InFlightWindow(self, int(p("max_in_flight").value))
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", QOS)
        self.joint_pub = self.create_publisher(JointState, "joint_states", QOS)
        self.imu_pub = self.create_publisher(Imu, "imu/data", QOS)
        self.truth_pub = self.create_publisher(Odometry, "ground_truth/odom", QOS)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = 60.0 / self.real_time_factor if self.real_time_factor > 0.0 else FAST_PAUSE_S
        self._timer = self.create_timer(period, self._tick, clock=self._steady, autostart=False)
        self._wait_timer = self.create_timer(WAIT_TICK_S, self._wait_tick, clock=self._steady, autostart=autostart)

    @property
    def epochs(self) -> int:
        return len(self.measurements)

    def subscribers_ready(self) -> bool:
        n = self.wait_for_subscribers
        sensors = all(pub.get_subscription_count() >= n for pub in (self.joint_pub, self.imu_pub))
        return sensors and self.truth_pub.get_subscription_count() >= min(n, 1)  # the truth has one reader, a recorder

    def _wait_tick(self) -> None:
        if self.subscribers_ready():
            self._wait_timer.cancel()
            self._timer.reset()
            self._tick()

    def _tick(self) -> None:
        if not self.window.open():
            return  # the estimator has not answered enough of the epochs out
        if not self.publish_next():
            self._timer.cancel()

    def publish_next(self) -> bool:
        """Publish the next epoch (/clock first); False (and nothing published) at the end."""
        if self.index >= self.epochs:
            self._finish()
            return False
        k = self.index
        m = self.measurements[k]
        stamp = time_from_seconds(m.stamp)
        self.clock_pub.publish(ClockMsg(clock=stamp))
        js = joint_state_from_measurement(m, self.wheel_angles[k], stamp)
        js.header.frame_id = self.base_frame
        self.joint_pub.publish(js)
        self.imu_pub.publish(imu_from_measurement(m, stamp, self.base_frame, **self._imu_cov))
        self.truth_pub.publish(self.truth(k, stamp))
        self.window.note_published()
        self.index += 1
        if self.index >= self.epochs:
            self._finish()
        return True

    def truth(self, k: int, stamp=None) -> Odometry:
        """The true pose and body velocity at epoch ``k``."""
        tr = self.trajectory
        msg = Odometry()
        msg.header.stamp = stamp if stamp is not None else time_from_seconds(float(tr.t[k]))
        msg.header.frame_id = self.odom_frame
        msg.child_frame_id = self.base_frame
        msg.pose.pose.position.x = float(tr.x[k])
        msg.pose.pose.position.y = float(tr.y[k])
        msg.pose.pose.orientation = quaternion_from_euler(0.0, 0.0, float(tr.psi[k]))
        msg.twist.twist.linear.x = float(tr.u[k])
        msg.twist.twist.linear.y = float(tr.v[k])
        msg.twist.twist.angular.z = float(tr.r[k])
        return msg

    def _finish(self) -> None:
        if self.finished:
            return
        for pub in (self.clock_pub, self.joint_pub, self.imu_pub, self.truth_pub):
            if pub.get_subscription_count() and not pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S)):
                self.get_logger().warning(f"{pub.topic_name}: not every subscriber acknowledged within {ACK_TIMEOUT_S:g} s")
        self.finished = True
        self.get_logger().info(f"traverse published: {self.epochs} epochs" + ("" if self.exit_at_end else "; idling"))


HELP = """usage: simulator [--ros-args -p NAME:=VALUE ...]

Publish a simulated traverse (default config/scenarios/reference_traverse.yaml) as /clock,
joint_states, imu/data and ground_truth/odom, one epoch per 60 s of sim time, paced so that
the estimator loses nothing; exits at the end (exit_at_end).

parameters (read-only):
""" + "".join(f"  {name:<21} {description} (default {default!r})\n" for name, default, description, _ in PARAMETERS)


def main(args: list[str] | None = None) -> int:
    """Run ``simulator``: publish the traverse, then exit (``exit_at_end``) or idle; SIGINT and
    SIGTERM end it with exit code 0."""
    return run_node(NODE_NAME, SimulatorNode, args, until=lambda node: node.finished and node.exit_at_end,
                    errors=(RoverSlipLocError,), own_signals=True, help_text=HELP)


if __name__ == "__main__":
    sys.exit(main())
