"""The whole pipeline: simulator -> slip_estimator -> bag_recorder, then replay and rerun.

Checks that no message is lost in the recording, that the bag reads back with rosbags and
mcap_ros2, that the offline rerun of the estimator from the bag equals what the node
published to 1e-9, and that the node fed by bag_player gives the offline rerun's numbers.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from rover_slip_loc import bags as bagio
from rover_slip_loc.evaluation import rerun
from rover_slip_loc.ros.bag_player import BagPlayer
from rover_slip_loc.ros.slip_estimator import SlipEstimatorNode
from rover_sim.apps.demo import main as demo_main
from rover_sim.apps.demo import run_pipeline

EPOCHS = 40
SOIL_ERROR = 0.1


@pytest.fixture
def demo_bag(tmp_path, ros_context) -> Path:
    out = tmp_path / "demo"
    run_pipeline(out, seed=3, soil_error=SOIL_ERROR, max_epochs=EPOCHS, context=ros_context)
    return out


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _recorded(path: Path, topic: str) -> list[tuple[float, float, float, float]]:
    return [(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.pose.pose.position.x, m.pose.pose.position.y, _yaw(m.pose.pose.orientation))
            for _, _, m in bagio.read_messages(path, [topic])]


def _max_diff(estimates, rows) -> float:
    assert len(estimates) == len(rows)
    worst = 0.0
    for e, (stamp, x, y, yaw) in zip(estimates, rows):
        assert e.stamp == pytest.approx(stamp, abs=1e-9)
        dyaw = math.atan2(math.sin(e.psi - yaw), math.cos(e.psi - yaw))
        worst = max(worst, abs(e.x - x), abs(e.y - y), abs(dyaw))
    return worst


def test_recording_loses_nothing_and_reads_back(demo_bag):
    counts = bagio.message_counts(demo_bag)
    for topic in ("/joint_states", "/imu/data", "/ground_truth/odom", "/odometry/slip_corrected", "/odometry/wheel_imu", "/wheel_slip", "/clock"):
        assert counts[topic] == EPOCHS, topic
    assert counts["/diagnostics"] >= EPOCHS  # one per measurement, and one a second of wall time
    (mcap_file,) = demo_bag.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [msg for _, _, _, msg in reader.iter_decoded_messages(topics=["/odometry/slip_corrected"])]
    assert len(decoded) == EPOCHS
    assert decoded[-1].child_frame_id == "base_link"
    for _, _, msg in bagio.read_messages(demo_bag, ["/odometry/slip_corrected"]):
        assert all(math.isfinite(v) for v in msg.pose.covariance) and msg.pose.covariance[0] > 0.0


def test_offline_rerun_equals_the_node(demo_bag):
    reruns = rerun(demo_bag, soil_error=SOIL_ERROR)
    for topic in ("odometry/slip_corrected", "odometry/wheel_imu"):
        assert _max_diff(reruns[topic], _recorded(demo_bag, "/" + topic)) < 1e-9


def test_node_on_replayed_bag_equals_offline_rerun(demo_bag, ros_context, spin_until):
    estimator = SlipEstimatorNode(context=ros_context, parameter_overrides=[Parameter("soil_error", value=SOIL_ERROR)])
    received: list[Odometry] = []
    estimator.create_subscription(Odometry, "odometry/slip_corrected", received.append, 100)  # its own output
    player_node = Node("replay", context=ros_context)
    player = BagPlayer(player_node, demo_bag, topics=["/joint_states", "/imu/data"], wait_for_subscribers=1)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(estimator)
    executor.add_node(player_node)
    try:
        spin_until(executor, lambda: len(received) >= EPOCHS, timeout_s=30.0, what="the replayed estimates")
    finally:
        player.close()
        executor.shutdown()
        estimator.destroy_node()
        player_node.destroy_node()
    rows = [(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.pose.pose.position.x, m.pose.pose.position.y, _yaw(m.pose.pose.orientation)) for m in received]
    assert _max_diff(rerun(demo_bag, soil_error=SOIL_ERROR)["odometry/slip_corrected"], rows) < 1e-9


def test_demo_command_prints_the_summary(tmp_path, capsys):
    assert demo_main(["--out", str(tmp_path / "demo"), "--max-epochs", "15"]) == 0
    out = capsys.readouterr().out
    assert "model-based slip correction" in out and "dead reckoning" in out and "stage times" in out
    assert (tmp_path / "demo_eval" / "metrics.json").is_file()
