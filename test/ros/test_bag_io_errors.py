"""bag_recorder on an I/O error, bag_player and evaluate on a damaged bag: as processes."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from rover_slip_loc import bags

REPO = Path(__file__).resolve().parents[2]
PROCESS_TIMEOUT_S = 30.0
FILE_SIZE_LIMIT = 1 << 20
WHEELS = 2000  # 48 kB per JointState: the limit is reached after ~20 messages

SIZE_LIMITED_RECORDER = textwrap.dedent(
    """
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # beyond the limit: EFBIG, as ENOSPC
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    sys.argv = ["bag_recorder", *sys.argv[2:]]
    from rover_slip_loc.ros.bag_recorder import main
    sys.exit(main())
    """
)


def big_joint_state(k: int) -> JointState:
    msg = JointState(name=[f"w{i}" for i in range(WHEELS)])
    msg.position = [float(k)] * WHEELS
    msg.velocity = [1.0] * WHEELS
    msg.header.stamp.sec = 60 * k
    return msg


def test_recorder_on_a_full_disk_reports_and_stops(
    ros_context: Any, spin_until: Any, tmp_path: Path
) -> None:
    """The file-size limit hit while recording: an ERROR status on /diagnostics naming the
    error and what is on disk, one error line, exit 1, and the part on disk recoverable."""
    output = tmp_path / "full"
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "log"),
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4")  # no shared-memory files under the limit
    process = subprocess.Popen(
        [sys.executable, "-c", SIZE_LIMITED_RECORDER, str(FILE_SIZE_LIMIT), "--ros-args",
         "-p", f"output:={output}", "-p", "topics:=[joint_states]", "-p", "flush_period:=0.05"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO,
    )
    statuses: list[DiagnosticStatus] = []
    try:
        executor = SingleThreadedExecutor(context=ros_context)
        node = rclpy.create_node("full_disk_source", context=ros_context)
        executor.add_node(node)
        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: statuses.extend(m.status), 10)
        publisher = node.create_publisher(
            JointState, "joint_states", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        spin_until(executor, lambda: publisher.get_subscription_count() == 1, PROCESS_TIMEOUT_S,
                   what="the recorder process")
        sent: list[JointState] = []
        for k in range(60):
            if process.poll() is not None:
                break
            message = big_joint_state(k)
            publisher.publish(message)
            sent.append(message)
            spin_until(executor, lambda: True)
            time.sleep(0.03)  # let the flush timer write chunks out
        spin_until(executor, lambda: bool(statuses) or process.poll() is not None,
                   PROCESS_TIMEOUT_S, what="the recorder's report")
        spin_until(executor, lambda: bool(statuses), 3.0, what="the /diagnostics report")
        _, err = process.communicate(timeout=PROCESS_TIMEOUT_S)
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 1, err
    errors = [line for line in err.splitlines() if "ERROR" in line]
    assert len(errors) == 1 and "File too large (EFBIG)" in errors[0], err
    assert "Traceback" not in err, err
    (status,) = [s for s in statuses if s.level == DiagnosticStatus.ERROR]
    assert "File too large" in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert values["file"] == str(output / "full_0.mcap")
    assert 0 < int(values["bytes_on_disk"]) <= FILE_SIZE_LIMIT
    on_disk = int(values["messages_on_disk"])
    report = bags.recover(output, tmp_path / "repaired")
    recovered = [deserialize_message(data, JointState)
                 for _, _, data in bags.read_raw_messages(tmp_path / "repaired")]
    assert len(recovered) == report.recovered["/joint_states"].count == on_disk > 0
    assert recovered == sent[:on_disk]


def write_damaged_bag(path: Path) -> Path:
    """A closed bag of 5 epochs of ground truth and dead-reckoning odometry whose epoch-3
    chunk has one flipped message byte (a CRC mismatch)."""
    with bags.BagWriter(path) as writer:
        for topic in ("ground_truth/odom", "odometry/wheel_imu"):
            writer.add_topic(topic, "nav_msgs/msg/Odometry")
        for k in range(5):
            for topic in ("ground_truth/odom", "odometry/wheel_imu"):
                msg = Odometry(child_frame_id="base_link")
                msg.header.frame_id, msg.header.stamp.sec = f"odom{k}", 60 * k
                msg.pose.pose.position.x = float(k)
                msg.pose.pose.orientation.w = 1.0
                writer.write_raw(topic, k * 60 * 10**9, serialize_message(msg))
    file = path / f"{path.name}_0.mcap"
    data = bytearray(file.read_bytes())
    data[data.find(b"odom3") + 1] ^= 0x20
    file.write_bytes(bytes(data))
    return path


def test_player_on_a_damaged_bag_is_one_line_exit_2(tmp_path: Path) -> None:
    bag = write_damaged_bag(tmp_path / "damaged")
    result = subprocess.run(
        [sys.executable, "-m", "rover_slip_loc.ros.bag_player", "--ros-args", "-p", f"bag:={bag}"],
        capture_output=True, text=True, timeout=PROCESS_TIMEOUT_S, cwd=REPO,
        env=dict(os.environ, ROS_LOG_DIR=str(tmp_path / "log")),
    )
    assert result.returncode == 2, result.stderr
    errors = [line for line in result.stderr.splitlines() if "ERROR" in line]
    assert len(errors) == 1 and "damaged" in errors[0] and "recover" in errors[0], result.stderr
    assert "Traceback" not in result.stderr


def test_evaluate_on_a_damaged_bag_is_one_line_exit_2(tmp_path: Path) -> None:
    bag = write_damaged_bag(tmp_path / "damaged")
    result = subprocess.run(
        [sys.executable, "-m", "rover_sim.apps.evaluate_cli", str(bag), "--out", str(tmp_path / "e"),
         "--no-figures"], capture_output=True, text=True, timeout=PROCESS_TIMEOUT_S, cwd=REPO,
    )
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "Traceback" not in result.stderr
