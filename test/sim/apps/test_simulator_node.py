"""The simulator node in-process: the three topics and /clock at the 60 s cadence."""
from __future__ import annotations

import math

import numpy as np
import pytest

from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.estimation.inputs import ALL_JOINTS, measurement_from_messages, seconds_from_time
from rover_sim.apps.simulator_node import SimulatorNode

QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
TOPICS = (("clock", Clock, "/clock"), ("js", JointState, "joint_states"), ("imu", Imu, "imu/data"), ("truth", Odometry, "ground_truth/odom"))


def listener(context):
    node = Node("simulator_test_listener", context=context)
    got = {key: [] for key, _, _ in TOPICS}
    for key, cls, topic in TOPICS:
        node.create_subscription(cls, topic, lambda m, key=key: got[key].append(m), QOS)
    return node, got


def stamp_of(key, msg):
    return seconds_from_time(msg.clock if key == "clock" else msg.header.stamp)


def test_stepped_epochs(ros_context, spin_until):
    sim = SimulatorNode(context=ros_context, autostart=False, parameter_overrides=[Parameter("seed", value=3)])
    peer, got = listener(ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(peer)
    try:
        pubs = (sim.clock_pub, sim.joint_pub, sim.imu_pub, sim.truth_pub)
        spin_until(executor, lambda: all(p.get_subscription_count() >= 1 for p in pubs), what="discovery")
        assert sim.epochs == len(sim.trajectory.t) > 100
        for _ in range(4):
            assert sim.publish_next()
        spin_until(executor, lambda: all(len(v) == 4 for v in got.values()), what="4 epochs")
        for key, _, _ in TOPICS:
            assert [stamp_of(key, m) for m in got[key]] == [0.0, 60.0, 120.0, 180.0], key
        js, imu, truth = got["js"][-1], got["imu"][-1], got["truth"][-1]
        assert sorted(js.name) == sorted(ALL_JOINTS)
        assert all(c > 0 for c in (imu.angular_velocity_covariance[8], imu.linear_acceleration_covariance[0]))
        assert imu.orientation_covariance[0] == -1.0  # the paper sensor set: no heading sensor (REP 145)
        assert (truth.header.frame_id, truth.child_frame_id) == ("odom", "base_link")
        assert truth.pose.pose.position.x == pytest.approx(float(sim.trajectory.x[3]))
        m = measurement_from_messages(js, imu)  # the contract of the estimator node
        assert m.stamp == 180.0 and m.wheel_rates == pytest.approx(sim.measurements[3].wheel_rates, abs=0)
        # wheel angles: the rates integrated over the periods
        assert js.position[0] == pytest.approx(sum(60.0 * sim.measurements[k].wheel_rates[0] for k in (1, 2, 3)))
        # the end: the last epochs, then nothing more
        sim.index = sim.epochs - 2
        assert sim.publish_next() and sim.publish_next()
        assert sim.finished and not sim.publish_next()
        spin_until(executor, lambda: len(got["clock"]) == 6, what="last epochs")
        assert stamp_of("clock", got["clock"][-1]) == pytest.approx(float(sim.trajectory.t[-1]))
        assert all(math.isfinite(v) for v in got["imu"][-1].orientation_covariance)
    finally:
        executor.shutdown()
        sim.destroy_node()
        peer.destroy_node()


def test_timer_mode_waits_for_subscribers(ros_context, spin_until):
    sim = SimulatorNode(context=ros_context, parameter_overrides=[Parameter("wait_for_subscribers", value=1)])
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    try:
        for _ in range(5):
            executor.spin_once(timeout_sec=0.05)
        assert sim.index == 0  # nobody listens yet
        peer, got = listener(ros_context)
        executor.add_node(peer)
        spin_until(executor, lambda: len(got["truth"]) >= 10, what="10 timed epochs")
        stamps = [stamp_of("truth", m) for m in got["truth"]]
        assert stamps[:10] == [60.0 * k for k in range(10)]
        peer.destroy_node()
    finally:
        executor.shutdown()
        sim.destroy_node()


def test_truth_model_parameter(ros_context):
    """truth_model picks the world's vehicle model (default paper); a bad one is refused with
    the parameter's name and the allowed values."""
    from rover_slip_loc.errors import ConfigError

    paper = SimulatorNode(context=ros_context, autostart=False)
    per_wheel = SimulatorNode(node_name="simulator_pw", context=ros_context, autostart=False,
                              parameter_overrides=[Parameter("truth_model", value="per_wheel")])
    try:
        assert paper.run.config.vehicle_model == "paper" and per_wheel.run.config.vehicle_model == "per_wheel"
        assert per_wheel.trajectory.x[-1] != paper.trajectory.x[-1]
        rates = per_wheel.trajectory.wheel_rates[100]
        assert rates[0] != rates[1]  # the differential: inner and outer wheels at different rates
        np.testing.assert_array_equal(paper.trajectory.wheel_rates[100], paper.trajectory.wheel_rates[100, 0])  # one rate
    finally:
        paper.destroy_node()
        per_wheel.destroy_node()
    with pytest.raises(ConfigError, match="truth_model = 'rigid': allowed values are paper, per_wheel"):
        SimulatorNode(node_name="simulator_bad", context=ros_context, autostart=False, parameter_overrides=[Parameter("truth_model", value="rigid")])


def test_parameters_are_read_only_and_all_in_the_help(ros_context):
    """Read once at start-up, so `ros2 param set` is refused rather than 'successful' and
    ignored; --help lists every declared parameter (it is built from the same table)."""
    from rover_sim.apps.simulator_node import HELP, PARAMETERS

    sim = SimulatorNode(context=ros_context, autostart=False)
    names = [name for name, *_ in PARAMETERS]
    assert len(names) >= 10 and all(sim.has_parameter(name) for name in names)
    assert all(d.read_only for d in sim.describe_parameters(names))
    result = sim.set_parameters([Parameter("seed", value=5)])[0]
    assert not result.successful and sim.get_parameter("seed").value == 1
    assert all(f"  {name} " in HELP for name in names)
    sim.destroy_node()
