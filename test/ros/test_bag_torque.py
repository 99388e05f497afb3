"""Drive torques survive a recording: the simulator's joint_states with torques in effort ->
bag_recorder (raw CDR) -> the bag, read back by rclpy and by rosbags (the path of
``evaluate --rerun``), effort intact and read by the estimator's contract."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from rover_slip_loc import bags as bag
from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.inputs import measurement_from_messages
from rover_slip_loc.ros.bag_recorder import BagRecorderNode
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement

N = 5


def measurement(k: int) -> Measurement:
    return Measurement(stamp=60.0 * k, wheel_rates=np.full(6, 0.07 + 0.001 * k), steer=np.zeros(6), yaw_rate=0.0,
                       heading=None, specific_force=np.array([0.0, 0.0, 3.711]),
                       wheel_torques=np.array([2.2, 2.3, 2.1, 2.0, 2.4, -0.5]) + 0.01 * k)


def test_effort_with_torques_is_recorded_and_read_back(ros_context: Any, spin_until: Any, tmp_path: Path) -> None:
    output = tmp_path / "torques"
    executor = SingleThreadedExecutor(context=ros_context)
    source = rclpy.create_node("torque_source", context=ros_context)
    publisher = source.create_publisher(JointState, "joint_states", QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE))
    recorder = BagRecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(output)), Parameter("topics", value=["joint_states"])])
    for node in (source, recorder):
        executor.add_node(node)
    try:
        spin_until(executor, lambda: publisher.get_subscription_count() == 1, what="the recorder's subscription")
        for k in range(N):
            publisher.publish(joint_state_from_measurement(measurement(k)))
        spin_until(executor, lambda: recorder.recorder.message_counts == {"/joint_states": N}, what="N recorded")
    finally:
        for node in (recorder, source):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)

    raw = [data for _, _, data in bag.read_raw_messages(output)]
    decoded = [msg for _, _, msg in bag.read_messages(output)]  # rosbags, as evaluate --rerun reads it
    assert len(raw) == len(decoded) == N
    for k, (data, msg) in enumerate(zip(raw, decoded)):
        torques = measurement(k).wheel_torques
        for effort in (deserialize_message(data, JointState).effort, msg.effort):
            assert list(effort[:6]) == list(torques) and all(math.isnan(e) for e in effort[6:])
        back = measurement_from_messages(msg, imu_from_measurement(measurement(k)))
        np.testing.assert_array_equal(back.wheel_torques, torques)
