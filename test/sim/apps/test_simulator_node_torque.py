"""The simulator node publishes the wheels' drive torques in ``joint_states``' effort when its
sensor set has a torque sensor (``paper_torque``), and an empty effort otherwise (``paper``)."""
from __future__ import annotations

import math

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.estimation.inputs import DRIVE_JOINTS, measurement_from_messages
from rover_sim.apps.simulator_node import SimulatorNode

QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def _published(ros_context, spin_until, sensor_set: str, epochs: int = 3):
    sim = SimulatorNode(node_name=f"simulator_{sensor_set}", context=ros_context, autostart=False,
                        parameter_overrides=[Parameter("seed", value=4), Parameter("sensor_set", value=sensor_set)])
    peer = Node(f"torque_listener_{sensor_set}", context=ros_context)
    got = {"js": [], "imu": []}
    peer.create_subscription(JointState, "joint_states", got["js"].append, QOS)
    peer.create_subscription(Imu, "imu/data", got["imu"].append, QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(peer)
    try:
        spin_until(executor, lambda: all(p.get_subscription_count() >= 1 for p in (sim.joint_pub, sim.imu_pub)), what="discovery")
        for _ in range(epochs):
            assert sim.publish_next()
        spin_until(executor, lambda: len(got["js"]) == epochs and len(got["imu"]) == epochs, what=f"{epochs} epochs")
        return sim.measurements[:epochs], got["js"], got["imu"]
    finally:
        executor.shutdown()
        sim.destroy_node()
        peer.destroy_node()


def test_paper_torque_publishes_each_drive_wheels_torque_in_effort(ros_context, spin_until):
    sent, joint_states, imus = _published(ros_context, spin_until, "paper_torque")
    for m, js, imu in zip(sent, joint_states, imus):
        index = {name: i for i, name in enumerate(js.name)}
        effort = np.array([js.effort[index[j]] for j in DRIVE_JOINTS])
        velocity = np.array([js.velocity[index[j]] for j in DRIVE_JOINTS])
        np.testing.assert_array_equal(effort, m.wheel_torques)
        # sensor_msgs: effort in N m in the joint's positive direction; driving forwards, the
        # torque has the sign of the wheel's rate. The level traverse needs ~2.2 N m a wheel.
        assert np.all(velocity > 0.0) and np.all(effort > 0.0)
        assert np.all(np.abs(effort - 2.2) < 1.5)
        assert all(math.isnan(js.effort[i]) for name, i in index.items() if name.endswith("_steer"))
        np.testing.assert_array_equal(measurement_from_messages(js, imu).wheel_torques, m.wheel_torques)


def test_paper_publishes_an_empty_effort(ros_context, spin_until):
    sent, joint_states, imus = _published(ros_context, spin_until, "paper", epochs=2)
    assert all(m.wheel_torques is None for m in sent)
    assert all(len(js.effort) == 0 for js in joint_states)
    assert all(measurement_from_messages(js, imu).wheel_torques is None for js, imu in zip(joint_states, imus))
