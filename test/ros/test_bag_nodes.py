"""bag_recorder and bag_player nodes: in-process record -> bag -> play, and as processes."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from rover_slip_loc import bags as bag
from rover_slip_loc.errors import BagError, UnknownTopicError
from rover_slip_loc.ros.bag_player import BagPlayerNode
from rover_slip_loc.ros.bag_recorder import BagRecorderNode

N = 20
EPOCH_NS = 60 * 10**9
PROCESS_TIMEOUT_S = 20.0  # a subprocess has to import rclpy and discover first
RELIABLE = QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE)
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def joint_state(k: int) -> JointState:
    """A distinct JointState for index ``k``."""
    msg = JointState(name=["wheel_fl", "wheel_fr"], position=[0.5 * k, -0.5 * k])
    msg.header.stamp.sec = 60 * k
    return msg


def imu(k: int) -> Imu:
    """A distinct Imu message for index ``k``."""
    msg = Imu()
    msg.header.stamp.sec = 60 * k
    msg.linear_acceleration.z = 3.711 + 0.001 * k
    return msg


def recorder_node(context: Any, output: Path, topics: list[str], **extra: Any) -> BagRecorderNode:
    """A BagRecorderNode with parameter overrides."""
    overrides = [Parameter("output", value=str(output)), Parameter("topics", value=topics)]
    overrides += [Parameter(name, value=value) for name, value in extra.items()]
    return BagRecorderNode(context=context, parameter_overrides=overrides)


def destroy(executor: SingleThreadedExecutor, *nodes: Any) -> None:
    """Remove and destroy nodes, then the executor."""
    for node in nodes:
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown(timeout_sec=1.0)


def test_record_then_play_in_process(ros_context: Any, spin_until: Any, tmp_path: Path) -> None:
    """N JointState + N Imu -> bag_recorder -> exactly N per topic -> bag_player -> a
    subscriber receives the same N messages byte for byte, and /clock at every bag stamp."""
    output = tmp_path / "recording"
    executor = SingleThreadedExecutor(context=ros_context)
    source = rclpy.create_node("source", context=ros_context)
    joint_pub = source.create_publisher(JointState, "joint_states", RELIABLE)
    imu_pub = source.create_publisher(Imu, "imu/data", RELIABLE)
    recorder = recorder_node(ros_context, output, ["joint_states", "imu/data", "never/published"])
    for node in (source, recorder):
        executor.add_node(node)
    spin_until(executor, lambda: joint_pub.get_subscription_count() == 1
               and imu_pub.get_subscription_count() == 1, what="the recorder's subscriptions")
    assert recorder.recorder is not None
    assert recorder.recorder.recorded_topics == {
        "/joint_states": "sensor_msgs/msg/JointState", "/imu/data": "sensor_msgs/msg/Imu"
    }
    assert recorder.recorder.waiting_topics == ["/never/published"]
    for k in range(N):
        joint_pub.publish(joint_state(k))
        imu_pub.publish(imu(k))
    expected = {"/joint_states": N, "/imu/data": N}
    spin_until(executor, lambda: recorder.recorder.message_counts == expected, what="N each")
    destroy(executor, recorder, source)

    assert bag.message_counts(output) == expected
    recorded = list(bag.read_raw_messages(output))
    stamps = [stamp for _, stamp, _ in recorded]
    assert stamps == sorted(stamps) and stamps[0] > 0  # receive times on the node clock
    by_topic = {name: [data for topic, _, data in recorded if topic == name] for name in expected}
    assert [deserialize_message(data, JointState) for data in by_topic["/joint_states"]] == [
        joint_state(k) for k in range(N)
    ]
    assert [deserialize_message(data, Imu) for data in by_topic["/imu/data"]] == [
        imu(k) for k in range(N)
    ]
    (offered,) = bag.topic_infos(output)["/joint_states"].offered_qos_profiles
    assert (offered["reliability"], offered["durability"]) == ("reliable", "volatile")

    # play it back
    executor = SingleThreadedExecutor(context=ros_context)
    sink = rclpy.create_node("sink", context=ros_context)
    received: dict[str, list[Any]] = {"/joint_states": [], "/imu/data": [], "/clock": []}
    sink.create_subscription(Clock, "/clock", received["/clock"].append, KEEP_ALL)
    player = BagPlayerNode(context=ros_context, parameter_overrides=[
        Parameter("bag", value=str(output)), Parameter("wait_for_subscribers", value=1),
    ])
    assert player.player is not None
    for node in (sink, player):
        executor.add_node(node)
    # /clock first: the player starts as soon as the data topics have their subscriber
    spin_until(executor, lambda: player.player.subscription_counts()["/clock"] == 1,
               what="the /clock subscription")
    assert player.player.published_counts == {"/joint_states": 0, "/imu/data": 0}
    sink.create_subscription(JointState, "joint_states", received["/joint_states"].append,
                             KEEP_ALL, raw=True)
    sink.create_subscription(Imu, "imu/data", received["/imu/data"].append, KEEP_ALL, raw=True)
    spin_until(executor, lambda: player.finished
               and all(len(received[name]) == N for name in expected), what="the replay")
    assert player.player.published_counts == expected
    assert {name: received[name] for name in expected} == by_topic
    clock_ns = [m.clock.sec * 10**9 + m.clock.nanosec for m in received["/clock"]]
    assert clock_ns == sorted(set(stamps))
    destroy(executor, player, sink)


def test_recorder_adapts_to_latched_publishers_and_sim_time(
    ros_context: Any, spin_until: Any, tmp_path: Path
) -> None:
    """Transient-local messages published before the recorder existed are recorded, with the
    sim time of /clock as their timestamp, and the offered durability is in the bag."""
    output = tmp_path / "latched"
    executor = SingleThreadedExecutor(context=ros_context)
    source = rclpy.create_node("latched_source", context=ros_context)
    latched = source.create_publisher(String, "rover/description", QoSProfile(
        depth=3, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    ))
    clock = source.create_publisher(Clock, "/clock", RELIABLE)
    for text in ("a", "b", "c"):
        latched.publish(String(data=text))
    recorder = recorder_node(ros_context, output, ["rover/description"], use_sim_time=True)
    for node in (source, recorder):
        executor.add_node(node)
    spin_until(executor, lambda: clock.get_subscription_count() >= 1, what="the time source")
    sim_time = Clock()
    sim_time.clock.sec = 86_400
    clock.publish(sim_time)
    spin_until(executor, lambda: recorder.get_clock().now().nanoseconds == 86_400 * 10**9,
               what="the recorder's sim time")
    spin_until(executor, lambda: recorder.recorder.message_counts == {"/rover/description": 3},
               what="the latched messages")
    destroy(executor, recorder, source)

    got = [(stamp, msg.data) for _, stamp, msg in bag.read_messages(output)]
    assert got == [(86_400 * 10**9, text) for text in ("a", "b", "c")]
    (offered,) = bag.topic_infos(output)["/rover/description"].offered_qos_profiles
    assert offered["durability"] == "transient_local"


def write_joint_state_bag(path: Path, epochs: int) -> None:
    """A bag of ``epochs`` JointState messages 60 s apart, serialised by rosbags (so replaying
    it also checks that rclpy subscribers decode what rosbags encodes)."""
    store = bag.jazzy_typestore()
    types = store.types
    with bag.BagWriter(path) as writer:
        writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for k in range(epochs):
            header = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=60 * k, nanosec=0), frame_id=""
            )
            writer.write("/joint_states", k * EPOCH_NS, types["sensor_msgs/msg/JointState"](
                header=header, name=["wheel_fl", "wheel_fr"],
                position=np.array([0.5 * k, -0.5 * k]), velocity=np.array([], dtype=np.float64),
                effort=np.array([], dtype=np.float64),
            ))


def test_player_paces_by_rate(ros_context: Any, spin_until: Any, tmp_path: Path) -> None:
    """rate 300: 60 s epochs come 0.2 s apart, with interpolated /clock in between."""
    epochs, rate = 5, 300.0
    write_joint_state_bag(tmp_path / "paced", epochs)
    executor = SingleThreadedExecutor(context=ros_context)
    sink = rclpy.create_node("paced_sink", context=ros_context)
    arrivals: list[float] = []
    clocks: list[int] = []
    sink.create_subscription(Clock, "/clock", lambda m: clocks.append(
        m.clock.sec * 10**9 + m.clock.nanosec), KEEP_ALL)
    decoded: list[JointState] = []

    def on_joint_state(msg: JointState) -> None:
        arrivals.append(time.monotonic())
        decoded.append(msg)

    sink.create_subscription(JointState, "joint_states", on_joint_state, KEEP_ALL)
    player = BagPlayerNode(context=ros_context, parameter_overrides=[
        Parameter("bag", value=str(tmp_path / "paced")), Parameter("rate", value=rate),
        Parameter("wait_for_subscribers", value=1),
    ])
    for node in (sink, player):
        executor.add_node(node)
    spin_until(executor, lambda: player.finished and len(arrivals) == epochs, what="the replay")
    destroy(executor, player, sink)
    assert decoded == [joint_state(k) for k in range(epochs)]
    span, paced = arrivals[-1] - arrivals[0], (epochs - 1) * 60 / rate
    assert 0.9 * paced <= span <= paced + 1.0  # never faster than the rate; late only if loaded
    assert clocks == sorted(clocks) and len(clocks) > epochs  # interpolated ticks too
    assert set(range(0, epochs * EPOCH_NS, EPOCH_NS)) <= set(clocks)


def test_player_and_recorder_refuse_bad_input(ros_context: Any, tmp_path: Path) -> None:
    """Unknown topics, a missing bag and an existing output are errors naming them."""
    write_joint_state_bag(tmp_path / "bag", 1)
    with pytest.raises(UnknownTopicError, match="no topic /odom"):
        BagPlayerNode(context=ros_context, parameter_overrides=[
            Parameter("bag", value=str(tmp_path / "bag")), Parameter("topics", value=["odom"]),
        ])
    with pytest.raises(BagError, match=f"{tmp_path / 'nothing'}"):
        BagPlayerNode(context=ros_context,
                      parameter_overrides=[Parameter("bag", value=str(tmp_path / "nothing"))])
    with pytest.raises(BagError, match="exists already"):
        recorder_node(ros_context, tmp_path / "bag", ["joint_states"])


def run_node(module: str, *parameters: str) -> subprocess.Popen[str]:
    """Start ``python -m module --ros-args -p ...`` (inheriting the test's DDS domain)."""
    args = [sys.executable, "-m", module, "--ros-args"]
    for parameter in parameters:
        args += ["-p", parameter]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(process: subprocess.Popen[str]) -> str:
    """Wait for the process (bounded); return its stderr (kill it on a timeout)."""
    try:
        _, err = process.communicate(timeout=PROCESS_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
        pytest.fail(f"process did not exit: {err}")
    return err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recorder_process_closes_the_bag_on_signal(
    ros_context: Any, spin_until: Any, tmp_path: Path, signum: int
) -> None:
    """`bag_recorder` as a process: every acknowledged message is in the closed bag."""
    output = tmp_path / "process"
    process = run_node("rover_slip_loc.ros.bag_recorder", f"output:={output}",
                       "topics:=[joint_states]")
    try:
        executor = SingleThreadedExecutor(context=ros_context)
        source = rclpy.create_node("process_source", context=ros_context)
        executor.add_node(source)
        publisher = source.create_publisher(JointState, "joint_states", RELIABLE)
        spin_until(executor, lambda: publisher.get_subscription_count() == 1,
                   PROCESS_TIMEOUT_S, what="the recorder process")
        for k in range(N):
            publisher.publish(joint_state(k))
        assert publisher.wait_for_all_acked(Duration(seconds=5))
        process.send_signal(signum)
        err = finish(process)
        destroy(executor, source)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, err
    assert "Traceback" not in err and "WARN" not in err, err
    assert bag.message_counts(output) == {"/joint_states": N}
    assert [deserialize_message(data, JointState) for _, _, data in
            bag.read_raw_messages(output)] == [joint_state(k) for k in range(N)]


def test_player_process_exits_at_the_end(tmp_path: Path) -> None:
    """`bag_player` as a process plays the whole bag and exits cleanly (told not to wait for
    subscribers: by default it waits for one)."""
    write_joint_state_bag(tmp_path / "bag", 3)
    process = run_node("rover_slip_loc.ros.bag_player", f"bag:={tmp_path / 'bag'}", "wait_for_subscribers:=0")
    err = finish(process)
    assert process.returncode == 0, err
    assert "finished" in err and "3 messages, 3 clock" in err, err
    assert "Traceback" not in err and "WARN" not in err, err


def test_recorder_splits_and_compresses_like_ros2_bag_record(
    ros_context: Any, spin_until: Any, tmp_path: Path
) -> None:
    """`max_bagfile_size` (like -b) and `compression`: several zstd files, nothing lost."""
    output = tmp_path / "split"
    executor = SingleThreadedExecutor(context=ros_context)
    source = rclpy.create_node("split_source", context=ros_context)
    publisher = source.create_publisher(JointState, "joint_states", RELIABLE)
    recorder = recorder_node(ros_context, output, ["joint_states"], max_bagfile_size=1024,
                             compression="zstd", flush_period=0.01)
    for node in (source, recorder):
        executor.add_node(node)
    spin_until(executor, lambda: publisher.get_subscription_count() == 1, what="the recorder")
    for k in range(N):
        publisher.publish(joint_state(k))
        spin_until(executor, lambda k=k: recorder.recorder.message_counts["/joint_states"] > k)
        time.sleep(0.02)  # the flush timer writes each message's chunk out
        executor.spin_once(timeout_sec=0.01)
    destroy(executor, recorder, source)
    files = sorted(output.glob("*.mcap"))
    assert len(files) >= 3 and files[0].name == "split_0.mcap"
    assert bag.message_counts(output) == {"/joint_states": N}
    assert [deserialize_message(data, JointState) for _, _, data in
            bag.read_raw_messages(output)] == [joint_state(k) for k in range(N)]
    with pytest.raises(BagError, match="none, zstd"):
        recorder_node(ros_context, tmp_path / "bad", ["joint_states"], compression="lz5")
