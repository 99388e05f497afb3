"""The demo's bag: rosbag2 parity, simulation-time log times, and a replay in sim time."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rover_slip_loc import bags
from rover_sim.apps.demo import run_pipeline

EPOCHS = 3
EPOCH_NS = 60 * 10**9
REPO = Path(__file__).resolve().parents[3]
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def demo_bag(tmp_path: Path, ros_context: Any) -> Path:
    out = tmp_path / "demo"
    run_pipeline(out, seed=3, max_epochs=EPOCHS, context=ros_context)
    return out


def _stamp_ns(msg: Any) -> int | None:
    """The simulation time a message carries (its header stamp, or a /clock's clock)."""
    stamp = getattr(getattr(msg, "header", None), "stamp", None) or getattr(msg, "clock", None)
    return None if stamp is None else stamp.sec * 10**9 + stamp.nanosec


def test_demo_bag_is_a_jazzy_bag_in_sim_time(demo_bag: Path) -> None:
    """<bag>_0.mcap, ros_distro jazzy, topic_type_hash on every channel, and every log time is
    the simulation time the message carries; read whole by rosbags, mcap (CRCs) and mcap_ros2."""
    assert sorted(p.name for p in demo_bag.iterdir()) == ["demo_0.mcap", "metadata.yaml"]
    info = yaml.safe_load((demo_bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == "jazzy"
    counts = bags.message_counts(demo_bag)
    total = sum(counts.values())
    assert info["message_count"] == total and counts["/clock"] == EPOCHS
    stamped = 0
    for topic, log_time, msg in bags.read_messages(demo_bag):
        carried = _stamp_ns(msg)
        # /diagnostics also goes out on a wall-time timer (every second, and at start-up before the
        # first /clock): its stamp is the estimator's clock then, not the recorder's at receipt.
        if carried is not None and topic != "/diagnostics":
            assert log_time == carried, topic
            stamped += 1
    assert stamped == total - counts["/diagnostics"]
    assert info["duration"]["nanoseconds"] == (EPOCHS - 1) * EPOCH_NS
    with Reader(demo_bag) as reader:
        assert sum(1 for _ in reader.messages()) == total
    with (demo_bag / "demo_0.mcap").open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        assert all(c.metadata["topic_type_hash"].startswith("RIHS01_") for c in summary.channels.values())
        assert sum(1 for _ in reader.iter_decoded_messages()) == total


def _play(bag: Path, rate: float, wall_s: float | None, executor: Any, clocks: list[tuple[float, int]],
          spin_until: Any, tmp_path: Path) -> None:
    """Run bag_player as a process at ``rate``; stop it with SIGINT after ``wall_s`` seconds of
    playing (None: let it finish). ``clocks`` receives (wall time, /clock ns)."""
    process = subprocess.Popen(
        [sys.executable, "-m", "rover_slip_loc.ros.bag_player", "--ros-args", "-p", f"bag:={bag}",
         "-p", f"rate:={rate}", "-p", "topics:=[joint_states]", "-p", "wait_for_subscribers:=1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        env=dict(os.environ, ROS_LOG_DIR=str(tmp_path / "log")),
    )
    try:
        spin_until(executor, lambda: bool(clocks), 30.0, what="the first /clock")
        if wall_s is None:
            spin_until(executor, lambda: process.poll() is not None, 30.0, what="the end of the bag")
        else:
            end = time.monotonic() + wall_s
            spin_until(executor, lambda: time.monotonic() > end, wall_s + 5.0)
            process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=30)
        assert process.returncode == 0, err
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()


def test_replay_at_rate_one_runs_in_simulation_time(
    demo_bag: Path, ros_context: Any, spin_until: Any, tmp_path: Path
) -> None:
    """bag_player at rate 1: /clock advances like the wall clock from the first epoch (so the
    second epoch, 60 s later, is not reached in 3 s); at rate 60 the three epochs take ~2 s of
    wall time and /clock passes each epoch's stamp. A wall-time bag would replay in a blink."""
    executor = SingleThreadedExecutor(context=ros_context)
    node = rclpy.create_node("replay_clock_sink", context=ros_context)
    executor.add_node(node)
    clocks: list[tuple[float, int]] = []
    joints: list[float] = []
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(
        (time.monotonic(), m.clock.sec * 10**9 + m.clock.nanosec)), KEEP_ALL)
    node.create_subscription(JointState, "joint_states", lambda m: joints.append(time.monotonic()),
                             KEEP_ALL)
    try:
        _play(demo_bag, 1.0, 3.0, executor, clocks, spin_until, tmp_path)
        (wall0, sim0), (wall1, sim1) = clocks[0], clocks[-1]
        assert sim0 == 0 and len(joints) == 1  # only the first epoch is due
        assert sim1 - sim0 == pytest.approx((wall1 - wall0) * 1e9, abs=0.35e9)
        assert wall1 - wall0 > 2.0
        assert [s for _, s in clocks] == sorted(s for _, s in clocks)

        settle = time.monotonic() + 1.0  # the first player's last messages may still arrive
        spin_until(executor, lambda: time.monotonic() > settle, 3.0)
        clocks.clear()
        joints.clear()
        _play(demo_bag, 60.0, None, executor, clocks, spin_until, tmp_path)
        sims = [s for _, s in clocks]
        assert sims == sorted(sims) and {k * EPOCH_NS for k in range(EPOCHS)} <= set(sims)
        assert len(joints) == EPOCHS
        span = joints[-1] - joints[0]
        assert 0.9 * (EPOCHS - 1) <= span <= (EPOCHS - 1) + 1.5  # 60 s of sim time per second
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
