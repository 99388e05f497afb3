"""slip_estimator as its own process on a rover's own streams: joint_states at 50 Hz (reliable, as
joint_state_broadcaster publishes) and imu/data at 200 Hz (SensorDataQoS), independent jittered
stamps. Its period outputs equal the library's on the same messages to 1e-9; between the closes it
publishes odometry at control rate; /diagnostics accounts for every message; SIGINT ends it."""
from __future__ import annotations

import copy
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.estimation.inputs import seconds_from_time
from rover_slip_loc.estimation.measurement_stream import MeasurementStream
from rover_slip_loc.estimation.parameters import validate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimation"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from sensor_rate_messages import Drive, messages  # noqa: E402
from test_multiprocess import start, stop  # noqa: E402

PARAMS = {"sample_period_s": 2.0, "sensor_timeout_s": 0.5}  # short periods: many closes in a short test
TIMEOUT_S = 120.0


class Rover:
    """The test's node: publishes the sensor streams, collects odometry and diagnostics."""

    def __init__(self, context, imu_qos: QoSProfile) -> None:
        self.node = Node("sensor_stream_publisher", context=context)
        self.js_pub = self.node.create_publisher(JointState, "joint_states", QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.imu_pub = self.node.create_publisher(Imu, "imu/data", imu_qos)
        latched = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.odometry: list[Odometry] = []
        self.diagnostics: list[dict[str, str]] = []
        self.node.create_subscription(Odometry, "odometry/slip_corrected", self.odometry.append, latched)
        self.node.create_subscription(DiagnosticArray, "/diagnostics",
                                      lambda m: self.diagnostics.append({kv.key: kv.value for kv in m.status[0].values}), latched)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def last(self) -> dict[str, str]:
        return self.diagnostics[-1] if self.diagnostics else {}

    def received(self) -> int:
        d = self.last()
        return int(d.get("joint_states_received", 0)) + int(d.get("imu_received", 0))

    def spin_until(self, condition, what: str, estimator, timeout_s: float = TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline or estimator.poll() is not None:
                pytest.fail(f"{what}: {self.received()} received; estimator exit {estimator.poll()}; last diagnostics "
                            f"{ {k: v for k, v in self.last().items() if v != '0'} }")
            self.executor.spin_once(timeout_sec=0.02)

    def publish(self, msgs, estimator, batch: int = 100, wait: bool = True) -> None:
        """``msgs`` in order, ``batch`` at a time; ``wait``: until the node has received each batch."""
        for i in range(0, len(msgs), batch):
            for topic, msg in msgs[i:i + batch]:
                (self.js_pub if topic == "js" else self.imu_pub).publish(msg)
            target = min(i + batch, len(msgs))
            if wait:
                self.spin_until(lambda: self.received() >= target, "the estimator's diagnostics", estimator)
            else:
                for _ in range(5):
                    self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def covariance_ok(values) -> bool:
    c = np.asarray(values, dtype=float).reshape(6, 6)
    planar = [0, 1, 5]
    return bool(np.all(np.isfinite(c)) and np.array_equal(c, c.T) and np.linalg.eigvalsh(c[np.ix_(planar, planar)])[0] >= 0.0)


def through_the_node(ros_context, msgs, *, until_all_diagnosed: bool = False) -> Rover:
    """``msgs`` through a slip_estimator process (imu_qos reliable: every message counted), then
    the node stopped by SIGINT, without a traceback; the rover side, closed, with what it got.
    ``until_all_diagnosed``: wait for a /diagnostics that counts every message before stopping."""
    rover = Rover(ros_context, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    estimator = start("rover_slip_loc.ros.slip_estimator", {**PARAMS, "imu_qos": "reliable"})
    try:
        rover.spin_until(lambda: rover.js_pub.get_subscription_count() > 0 and rover.imu_pub.get_subscription_count() > 0
                         and rover.diagnostics, "discovery", estimator)
        rover.publish(msgs, estimator)
        if until_all_diagnosed:
            rover.spin_until(lambda: rover.last().get("pending") is not None and rover.received() == len(msgs),
                             "the last diagnostics", estimator)
        for _ in range(20):
            rover.executor.spin_once(timeout_sec=0.02)
        err = stop(estimator)
    finally:
        rover.close()
        if estimator.poll() is None:
            estimator.kill()
            estimator.communicate()
    assert "Traceback" not in err
    return rover


def test_sensor_rate_streams_through_the_node_process(ros_context):
    drive = Drive.random(10, PARAMS["sample_period_s"], seed=51)
    msgs = messages(drive, seed=52)
    rover = through_the_node(ros_context, msgs, until_all_diagnosed=True)
    d = rover.last()
    assert int(d["samples_used"]) + int(d["rejected_total"]) + int(d["pending"]) == len(msgs)
    assert d["rejected_total"] == "0" and int(d["odometry_propagated"]) > 0
    # the library on the same messages: its period outputs are the node's
    stream = MeasurementStream.from_parameters(validate(PARAMS)[0])
    reference = [slip for topic, msg in msgs for slip, _ in (stream.add_joint_state(msg) if topic == "js" else stream.add_imu(msg)).outputs]
    stamps = [seconds_from_time(o.header.stamp) for o in rover.odometry]
    periods = [o for o, s in zip(rover.odometry, stamps) if abs(s / 2.0 - round(s / 2.0)) < 1e-9]
    assert len(periods) == len(reference) == len(drive.yaw) - 1  # the last period waits for a sample beyond its end
    for o, e in zip(periods, reference):
        p = o.pose.pose
        assert seconds_from_time(o.header.stamp) == e.stamp
        assert max(abs(p.position.x - e.x), abs(p.position.y - e.y)) < 1e-9
        assert 2.0 * math.atan2(p.orientation.z, p.orientation.w) == pytest.approx(e.psi, abs=1e-9)
    # between the closes: control rate (>= 10 Hz of message time from the third period on), in order
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    moving = [s for s in stamps if s > 2 * PARAMS["sample_period_s"]]
    assert len(moving) / (stamps[-1] - 2 * PARAMS["sample_period_s"]) >= 10.0
    assert all(covariance_ok(o.pose.covariance) for o in rover.odometry)


def test_a_sensor_data_qos_imu_and_a_reliable_joint_state_publisher_connect_with_the_defaults(ros_context):
    """Default QoS parameters: a best-effort IMU driver and a reliable joint_state_broadcaster both
    reach the node, which accounts for every message it received (best effort may drop some on the way)."""
    drive = Drive.random(6, PARAMS["sample_period_s"], seed=53)
    msgs = messages(drive, seed=54)
    rover = Rover(ros_context, qos_profile_sensor_data)
    estimator = start("rover_slip_loc.ros.slip_estimator", PARAMS)
    try:
        rover.spin_until(lambda: rover.js_pub.get_subscription_count() > 0 and rover.imu_pub.get_subscription_count() > 0
                         and rover.diagnostics, "discovery", estimator)
        time.sleep(0.5)  # the reader matches after the writer: what is sent before is gone (best effort)
        rover.publish(msgs, estimator, batch=20, wait=False)
        rover.spin_until(lambda: int(rover.last().get("measurements_used", 0)) >= 2, "the estimates", estimator)
        for _ in range(60):
            rover.executor.spin_once(timeout_sec=0.02)
        stop(estimator)
    finally:
        rover.close()
        if estimator.poll() is None:
            estimator.kill()
            estimator.communicate()
    d = rover.last()
    # best effort: a loaded machine may drop some on the way; most arrive
    assert int(d["imu_received"]) > 0.5 * sum(t == "imu" for t, _ in msgs)
    assert int(d["samples_used"]) + int(d["rejected_total"]) + int(d["pending"]) == rover.received()
    assert d["imu_qos"] == "best_effort" and d["joint_states_qos"] == "reliable"


def _hostile(rng: np.random.Generator, topic: str, msg):
    """A copy of ``msg`` with one hostile change (values, names, frames, stamps)."""
    bad = copy.deepcopy(msg)
    kind = int(rng.integers(8))
    if kind == 0:
        bad.header.stamp.sec = -1
    elif kind == 1:
        bad.header.stamp.sec += 10**6  # far ahead: a stray
    elif kind == 2 and topic == "js":
        bad.velocity = [math.inf] + list(bad.velocity[1:])
    elif kind == 2:
        bad.linear_acceleration.z = math.nan
    elif kind == 3 and topic == "js":
        bad.name = list(bad.name[:-1])
        bad.position, bad.velocity = list(bad.position[:-1]), list(bad.velocity[:-1])
    elif kind == 3:
        bad.header.frame_id = "imu_link"
    elif kind == 4 and topic == "js":
        bad.position = list(bad.position[:6]) + [1e300] + list(bad.position[7:])  # a steering angle
    elif kind == 4:
        bad.angular_velocity.z = 1e300
    elif kind == 5:
        bad.header.stamp.sec = max(0, bad.header.stamp.sec - 3)  # behind: late
    elif kind == 6 and topic == "js":
        bad.position = [5e-324] + list(bad.position[1:])  # a subnormal angle: read as 0 (one sample)
    else:
        pass  # an exact repeat: repeated_stamp
    return bad


def test_hostile_messages_among_sensor_rate_streams_through_the_node_process(ros_context):
    """Sensor-rate streams with ~5 % hostile messages mixed in (bad stamps, strays, non-finite and
    absurd values, a missing joint, another frame, late and repeated stamps): every output finite
    with a symmetric PSD covariance, every message used, counted by reason or pending."""
    drive = Drive.random(8, PARAMS["sample_period_s"], seed=55)
    rng = np.random.default_rng(56)
    msgs = []
    for topic, msg in messages(drive, seed=57):
        msgs.append((topic, msg))
        if rng.random() < 0.05:
            msgs.append((topic, _hostile(rng, topic, msg)))
    rover = through_the_node(ros_context, msgs)
    d = rover.last()
    assert rover.received() == len(msgs)
    assert int(d["samples_used"]) + int(d["rejected_total"]) + int(d["pending"]) == len(msgs)
    assert int(d["rejected_total"]) > 0 and d["rejected_estimator_failure"] == "0" and int(d["measurements_used"]) >= 5
    assert rover.odometry
    for o in rover.odometry:
        p = o.pose.pose
        assert all(math.isfinite(v) for v in (p.position.x, p.position.y, p.orientation.z, p.orientation.w))
        assert covariance_ok(o.pose.covariance) and covariance_ok(o.twist.covariance)
