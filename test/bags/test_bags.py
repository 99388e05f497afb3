"""rover_slip_loc.bags: rosbag2 (MCAP) writing, reading with rosbags and mcap_ros2, recovery."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from rover_slip_loc import bags as bag
from rover_slip_loc.bags import BagWriter, jazzy_typestore
from rover_slip_loc.bags.__main__ import main as bags_main
from rover_slip_loc.bags.qos import QOS_KEYS
from rover_slip_loc.errors import BagError, BagIncompleteError, UnknownTopicError

N = 20
EPOCH_NS = 60 * 10**9
RELIABLE_VOLATILE = [{"reliability": "reliable", "durability": "volatile", "history": "unknown"}]
LATCHED_V8_STRING = "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"

store = jazzy_typestore()
Time = store.types["builtin_interfaces/msg/Time"]
Header = store.types["std_msgs/msg/Header"]
JointState = store.types["sensor_msgs/msg/JointState"]
Imu = store.types["sensor_msgs/msg/Imu"]
Quaternion = store.types["geometry_msgs/msg/Quaternion"]
Vector3 = store.types["geometry_msgs/msg/Vector3"]
String = store.types["std_msgs/msg/String"]


def joint_state(k: int) -> Any:
    """A distinct JointState for epoch ``k``."""
    return JointState(
        header=Header(stamp=Time(sec=60 * k, nanosec=k), frame_id="base_link"),
        name=["wheel_fl", "wheel_fr"],
        position=np.array([0.5 * k, -0.25 * k]),
        velocity=np.array([1.0 + k, 2.0 + k]),
        effort=np.array([], dtype=np.float64),
    )


def imu(k: int) -> Any:
    """A distinct Imu message for epoch ``k``."""
    return Imu(
        header=Header(stamp=Time(sec=60 * k, nanosec=0), frame_id="imu_link"),
        orientation=Quaternion(x=0.0, y=0.0, z=np.sin(0.01 * k), w=np.cos(0.01 * k)),
        orientation_covariance=np.full(9, 0.01),
        angular_velocity=Vector3(x=0.0, y=0.0, z=0.001 * k),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=Vector3(x=0.01 * k, y=0.0, z=3.711),
        linear_acceleration_covariance=np.zeros(9),
    )


def write_sample_bag(path: Path, epochs: int = N) -> None:
    """``epochs`` JointState and Imu messages, one of each per 60 s epoch, plus a latched
    String topic declared with the metadata-v8 QoS string form."""
    with BagWriter(path) as writer:
        writer.add_topic("joint_states", "sensor_msgs/msg/JointState", RELIABLE_VOLATILE)
        writer.add_topic("/imu/data", "sensor_msgs/msg/Imu", RELIABLE_VOLATILE)
        writer.add_topic("/rover/description", "std_msgs/msg/String", LATCHED_V8_STRING)
        writer.write("/rover/description", 0, String(data="exomars"))
        for k in range(epochs):
            writer.write("/joint_states", k * EPOCH_NS, joint_state(k))
            writer.write("imu/data", k * EPOCH_NS, imu(k))


@pytest.fixture
def sample_bag(tmp_path: Path) -> Path:
    """A closed bag of :func:`write_sample_bag`."""
    path = tmp_path / "sample"
    write_sample_bag(path)
    return path


def test_round_trip_through_rosbags(sample_bag: Path) -> None:
    """Messages come back equal, in order, with their timestamps and counts."""
    assert bag.message_counts(sample_bag) == {
        "/joint_states": N, "/imu/data": N, "/rover/description": 1
    }
    got = list(bag.read_messages(sample_bag, topics=["joint_states", "/imu/data"]))
    assert [(topic, stamp) for topic, stamp, _ in got] == [
        (topic, k * EPOCH_NS) for k in range(N) for topic in ("/joint_states", "/imu/data")
    ]
    for k in range(N):
        js, im = got[2 * k][2], got[2 * k + 1][2]
        assert js.name == ["wheel_fl", "wheel_fr"] and js.header.stamp.nanosec == k
        np.testing.assert_array_equal(js.position, joint_state(k).position)
        np.testing.assert_array_equal(js.velocity, joint_state(k).velocity)
        assert im.linear_acceleration.x == 0.01 * k
        np.testing.assert_array_equal(im.orientation_covariance, np.full(9, 0.01))
    # the plain rosbags reader agrees byte for byte with what the type store serialises
    with Reader(sample_bag) as reader:
        raw = [(c.topic, t, bytes(d)) for c, t, d in reader.messages() if c.topic == "/imu/data"]
    assert [data for _, _, data in raw] == [
        bytes(store.serialize_cdr(imu(k), "sensor_msgs/msg/Imu")) for k in range(N)
    ]


def test_round_trip_through_mcap_ros2(sample_bag: Path) -> None:
    """mcap's own ROS 2 decoder reads the same messages (schemas are complete)."""
    (mcap_file,) = sample_bag.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        decoded = [
            (channel.topic, message.log_time, ros_msg)
            for _, channel, message, ros_msg in reader.iter_decoded_messages()
        ]
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 2 * N + 1
    joint_states = [(t, m) for topic, t, m in decoded if topic == "/joint_states"]
    imus = [m for topic, _, m in decoded if topic == "/imu/data"]
    assert [t for t, _ in joint_states] == [k * EPOCH_NS for k in range(N)]
    for k, (_, msg) in enumerate(joint_states):
        assert list(msg.position) == list(joint_state(k).position)
        assert msg.header.frame_id == "base_link"
    assert [m.linear_acceleration.z for m in imus] == [3.711] * N
    # the durability policy: one chunk per 60 s epoch
    assert len(summary.chunk_indexes) == N


def test_metadata_yaml_is_what_jazzy_ros2_bag_reads(sample_bag: Path) -> None:
    """Version 9, mcap storage, per-topic counts, offered QoS as lists of dictionaries."""
    info = yaml.safe_load((sample_bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == 2 * N + 1
    assert all((sample_bag / name).is_file() for name in info["relative_file_paths"])
    assert info["duration"]["nanoseconds"] == (N - 1) * EPOCH_NS
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == {
        "/joint_states": N, "/imu/data": N, "/rover/description": 1
    }
    joint = topics["/joint_states"]["topic_metadata"]
    assert joint["type"] == "sensor_msgs/msg/JointState"
    assert joint["serialization_format"] == "cdr"
    assert joint["type_description_hash"] == store.hash_rihs01("sensor_msgs/msg/JointState")
    (profile,) = joint["offered_qos_profiles"]
    assert profile["reliability"] == "reliable" and profile["durability"] == "volatile"
    assert set(profile) == set(QOS_KEYS)
    (latched,) = topics["/rover/description"]["topic_metadata"]["offered_qos_profiles"]
    assert (latched["durability"], latched["history"], latched["depth"]) == (
        "transient_local", "keep_last", 1
    )
    assert bag.topic_infos(sample_bag)["/rover/description"].offered_qos_profiles == [latched]


def test_qos_profiles_are_validated() -> None:
    """Names or rmw integers are accepted; anything else is refused with the allowed values."""
    (qos,) = bag.parse_qos_profiles([{"reliability": 2, "durability": "TRANSIENT_LOCAL"}])
    assert (qos.reliability.name, qos.durability.name) == ("BEST_EFFORT", "TRANSIENT_LOCAL")
    assert bag.parse_qos_profiles("") == [] and bag.parse_qos_profiles(None) == []
    with pytest.raises(BagError, match="reliable, best_effort"):
        bag.parse_qos_profiles([{"reliability": "sometimes"}])
    with pytest.raises(BagError, match="unknown QoS keys"):
        bag.parse_qos_profiles([{"relability": "reliable"}])
    with pytest.raises(BagError, match="depth"):
        bag.parse_qos_profiles([{"depth": -1}])
    with pytest.raises(BagError, match="YAML"):
        bag.parse_qos_profiles("- [unclosed")


def test_reading_errors_name_the_path_and_topic(tmp_path: Path, sample_bag: Path) -> None:
    """Not a directory, not a bag, unknown topic."""
    with pytest.raises(BagError, match="no such directory"):
        bag.message_counts(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=f"{tmp_path / 'empty'} is not a rosbag2 directory"):
        list(bag.read_messages(tmp_path / "empty"))
    with pytest.raises(UnknownTopicError, match=r"no topic /odom.*it has: .*/imu/data") as info:
        bag.read_raw_messages(sample_bag, topics=["odom"])
    assert str(sample_bag) in str(info.value)


def test_writing_errors(tmp_path: Path, sample_bag: Path) -> None:
    """Existing output, unknown types and topics, wrong message types, hash mismatch."""
    with pytest.raises(BagError, match="exists already"):
        BagWriter(sample_bag).open()
    other = tmp_path / "not_a_bag"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(BagError, match="refusing to delete"):
        BagWriter(other, overwrite=True).open()
    assert (other / "notes.txt").is_file()
    with BagWriter(sample_bag, overwrite=True) as writer:
        with pytest.raises(BagError, match="not in the ROS 2 Jazzy type store"):
            writer.add_topic("x", "rover_msgs/msg/Slip")
        with pytest.raises(BagError, match="differs from the Jazzy"):
            writer.add_topic("x", "std_msgs/msg/String", type_hash="RIHS01_" + "0" * 64)
        writer.add_topic("x", "std_msgs/msg/String")
        writer.add_topic("/x", "std_msgs/msg/String")  # same again: fine
        with pytest.raises(BagError, match="already in bag"):
            writer.add_topic("x", "std_msgs/msg/Header")
        with pytest.raises(UnknownTopicError, match="not added"):
            writer.write_raw("/y", 0, b"")
        with pytest.raises(BagError, match="carries std_msgs/msg/String"):
            writer.write("x", 0, joint_state(0))
        with pytest.raises(BagError, match="timestamp_ns"):
            writer.write("x", -1, String(data="a"))
        writer.write("x", 5, String(data="a"))
    assert bag.message_counts(sample_bag) == {"/x": 1}  # overwritten
    with pytest.raises(BagError, match="not open"):
        writer.write("x", 6, String(data="b"))


KILLED_WRITER = textwrap.dedent(
    """
    import sys
    from rover_slip_loc.bags import BagWriter, jazzy_typestore
    String = jazzy_typestore().types["std_msgs/msg/String"]
    path, epochs, flush = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "flush"
    writer = BagWriter(path).open()
    writer.add_topic("a", "std_msgs/msg/String", [{"reliability": "reliable"}])
    writer.add_topic("b", "std_msgs/msg/String")
    for k in range(epochs):
        for topic in "ab":
            writer.write(topic, k * 60 * 10**9, String(data=f"{topic}{k}"))
    if flush:
        writer.flush()
    print("written", flush=True)
    sys.stdin.read()  # wait for SIGKILL
    """
)


@pytest.mark.parametrize("flush", [False, True], ids=["killed-mid-epoch", "killed-after-flush"])
def test_sigkill_leaves_a_recoverable_bag(tmp_path: Path, flush: bool) -> None:
    """A SIGKILLed writer loses at most its pending (last) epoch; recover() repairs the bag."""
    path, epochs = tmp_path / "killed", 6
    child = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(path), str(epochs), "flush" if flush else "-"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "written"
    finally:
        child.kill()
        child.communicate(timeout=10)
    assert child.returncode == -9
    assert not (path / "metadata.yaml").exists()
    assert not bag.is_complete(path)
    with pytest.raises(BagIncompleteError, match="recover"):
        bag.message_counts(path)

    kept = epochs if flush else epochs - 1
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    out = tmp_path / "repaired"
    report = bag.recover(path, out)
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before  # input untouched
    assert {t: r.count for t, r in report.recovered.items()} == {"/a": kept, "/b": kept}
    assert report.recovered["/a"].last_ns == (kept - 1) * EPOCH_NS
    assert bag.is_complete(out) and not bag.is_complete(path)
    assert bag.message_counts(out) == {"/a": kept, "/b": kept}
    got = [(topic, stamp, msg.data) for topic, stamp, msg in bag.read_messages(out)]
    assert got == [
        (f"/{topic}", k * EPOCH_NS, f"{topic}{k}") for k in range(kept) for topic in "ab"
    ]
    assert bag.topic_infos(out)["/a"].offered_qos_profiles[0]["reliability"] == "reliable"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["killed", "repaired"]
    with pytest.raises(BagError, match="overwrites nothing"):
        bag.recover(path, out)


def test_command_line_info_and_recover(tmp_path: Path, sample_bag: Path, capsys: Any) -> None:
    """``python -m rover_slip_loc.bags info|recover PATH``."""
    assert bags_main(["info", str(sample_bag)]) == 0
    assert "/joint_states  sensor_msgs/msg/JointState  20" in capsys.readouterr().out
    assert bags_main(["info", str(tmp_path / "missing")]) == 2
    assert "no such directory" in capsys.readouterr().err
