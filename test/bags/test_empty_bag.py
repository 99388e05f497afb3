"""A bag closed (or killed) before its first message: a valid MCAP file whose schemas and
channels are in the data section, a consistent summary and metadata.yaml, and `recover` keeps
its declared topics.

Validity is checked independently of our reader: the records are walked by hand (opcodes,
lengths, both CRCs), and read with the ``mcap`` library (its stream reader validating the
data-section CRC, its seeking and non-seeking readers) and with rosbags.
"""
from __future__ import annotations

import io
import signal
import struct
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, DataEnd, Footer, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import Reader

from rover_slip_loc import bags
from rover_slip_loc.bags import BagWriter, jazzy_typestore
from rover_slip_loc.bags.__main__ import main as bags_main
from rover_slip_loc.errors import BagUnrecoverableError

REPO = Path(__file__).resolve().parents[2]
MAGIC = b"\x89MCAP0\r\n"
FRAME = 9
TOPICS = {"/joint_states": "sensor_msgs/msg/JointState", "/notes": "std_msgs/msg/String"}
String = jazzy_typestore().types["std_msgs/msg/String"]


def records(data: bytes) -> tuple[list[tuple[int, int, bytes]], int]:
    """(offset, opcode, content) of the records after the leading magic, walked by their
    lengths up to the footer (or the end of the data), and the offset after the last one."""
    assert data[: len(MAGIC)] == MAGIC
    out, pos = [], len(MAGIC)
    while pos + FRAME <= len(data):
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        assert pos + FRAME + length <= len(data), f"record at {pos} runs past the end"
        out.append((pos, opcode, data[pos + FRAME : pos + FRAME + length]))
        pos += FRAME + length
        if opcode == Opcode.FOOTER:
            break
    return out, pos


def parse(kind: Any, content: bytes) -> Any:
    from mcap.data_stream import ReadDataStream

    return kind.read(ReadDataStream(io.BytesIO(content)))


def definitions(section: list[tuple[int, int, bytes]]) -> tuple[dict[int, Schema], dict[int, Channel]]:
    """The schema and channel records among ``section`` (each id once: `mcap doctor` warns of
    duplicates in the data section; every channel's schema comes first)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for _, opcode, content in section:
        if opcode == Opcode.SCHEMA:
            schema = parse(Schema, content)
            assert schema.id not in schemas and schema.id != 0
            schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = parse(Channel, content)
            assert channel.id not in channels
            assert channel.schema_id in schemas, "a channel before its schema"
            channels[channel.id] = channel
    return schemas, channels


def check_closed_mcap(file: Path, counts: dict[str, int]) -> None:
    """``file`` is a valid, closed MCAP file with the topics of ``counts`` (topic -> messages):
    schemas and channels in the data section, the same ones in the summary, both CRCs right,
    and the mcap library's readers agree."""
    data = file.read_bytes()
    found, end = records(data)
    assert data[end:] == MAGIC, "the file does not end with the footer and the magic"
    opcodes = [opcode for _, opcode, _ in found]
    assert opcodes[0] == Opcode.HEADER and opcodes[-1] == Opcode.FOOTER
    assert opcodes.count(Opcode.DATA_END) == 1
    data_end = opcodes.index(Opcode.DATA_END)
    data_section, summary = found[1:data_end], found[data_end + 1 : -1]
    # the data section: every schema and channel, outside the chunks, before the data end
    schemas, channels = definitions(data_section)
    assert Opcode.SCHEMA in opcodes[:data_end] and Opcode.CHANNEL in opcodes[:data_end]
    assert {c.topic: schemas[c.schema_id].name for c in channels.values()} == {
        t: TOPICS[t] for t in counts}
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in channels.values()} == {"cdr"}
    # its CRC, and the summary's
    offset, _, content = found[data_end]
    assert parse(DataEnd, content).data_section_crc == zlib.crc32(data[:offset]) != 0
    footer_offset, _, footer_content = found[-1]
    footer = parse(Footer, footer_content)
    assert footer.summary_start == found[data_end + 1][0]
    assert footer.summary_crc == zlib.crc32(data[footer.summary_start : footer_offset + FRAME + 16])
    # the summary repeats exactly the data section's definitions
    summary_schemas, summary_channels = definitions(summary)
    assert summary_schemas == schemas and summary_channels == channels
    # the mcap library: the stream reader validates the chunk and data-section CRCs
    kinds = [type(r).__name__ for r in StreamReader(io.BytesIO(data), validate_crcs=True).records]
    assert kinds[0] == "Header" and kinds[-1] == "Footer"
    assert kinds[: kinds.index("DataEnd")].count("Channel") == len(counts)
    with file.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        mcap_summary = reader.get_summary()
        assert mcap_summary is not None and mcap_summary.statistics is not None
        assert mcap_summary.channels == channels and mcap_summary.schemas == schemas
        statistics = mcap_summary.statistics
        assert statistics.message_count == sum(counts.values())
        assert (statistics.channel_count, statistics.schema_count) == (len(counts), len(counts))
        by_topic = {c.topic: statistics.channel_message_counts.get(i, 0) for i, c in channels.items()}
        assert by_topic == counts
        seen = [channel.topic for _, channel, _ in reader.iter_messages()]
    assert {t: seen.count(t) for t in counts} == counts
    streamed = NonSeekingReader(io.BytesIO(data), validate_crcs=True)
    assert [channel.topic for _, channel, _ in streamed.iter_messages()] == seen


def check_bag(path: Path, counts: dict[str, int]) -> None:
    """A closed bag of one file whose MCAP file, metadata.yaml, rosbags and our reader agree."""
    (file,) = path.glob("*.mcap")
    check_closed_mcap(file, counts)
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(counts.values())
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in info["topics_with_message_count"]} == counts
    assert {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
            for t in info["topics_with_message_count"]} == {t: TOPICS[t] for t in counts}
    assert [f["message_count"] for f in info["files"]] == [sum(counts.values())]
    assert bags.message_counts(path) == counts
    assert {name: i.msgtype for name, i in bags.topic_infos(path).items()} == {
        t: TOPICS[t] for t in counts}
    assert len(list(bags.read_raw_messages(path))) == sum(counts.values())
    with Reader(path) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        assert len(list(reader.messages())) == sum(counts.values())


def declare(writer: BagWriter) -> None:
    writer.add_topic("joint_states", TOPICS["/joint_states"], [{"reliability": "reliable"}])
    writer.add_topic("notes", TOPICS["/notes"])


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_writer_closed_before_the_first_message(tmp_path: Path, compression: str) -> None:
    """Declared topics, no message: valid MCAP, channels in the data section, summary and
    metadata.yaml with 0 messages per topic, read back by every reader as empty topics."""
    path = tmp_path / "empty"
    with BagWriter(path, compression=compression) as writer:
        declare(writer)
    check_bag(path, {"/joint_states": 0, "/notes": 0})
    assert bags.topic_infos(path)["/joint_states"].offered_qos_profiles[0]["reliability"] == "reliable"


def test_a_topic_without_messages_beside_one_with(tmp_path: Path) -> None:
    """Each schema and channel once in the data section, also in a bag with messages; the
    declared-only topic counts 0 in the statistics and metadata.yaml."""
    path = tmp_path / "mixed"
    with BagWriter(path) as writer:
        declare(writer)
        for k in range(3):
            writer.write("notes", k * 60 * 10**9, String(data=f"note {k}"))
    check_bag(path, {"/joint_states": 0, "/notes": 3})


def test_no_topic_at_all_is_a_valid_empty_bag(tmp_path: Path) -> None:
    """Closed before any topic was added: a valid MCAP file without channels; nothing to
    recover from it."""
    path = tmp_path / "bare"
    BagWriter(path).open().close()
    (file,) = path.glob("*.mcap")
    found, end = records(file.read_bytes())
    assert [op for _, op, _ in found][0] == Opcode.HEADER and file.read_bytes()[end:] == MAGIC
    with file.open("rb") as stream:
        summary = make_reader(stream, validate_crcs=True).get_summary()
    assert summary is not None and summary.channels == {}
    assert bags.message_counts(path) == {}
    with pytest.raises(BagUnrecoverableError, match="nothing to recover"):
        bags.recover(path, tmp_path / "out")


def test_recorder_closed_before_the_first_message(
    ros_context: Any, spin_until: Any, tmp_path: Path
) -> None:
    """bag_recorder subscribed to a publisher that never published, then destroyed: the bag
    holds the topic with its offered QoS and no message."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from rover_slip_loc.ros.bag_recorder import BagRecorderNode

    output = tmp_path / "recording"
    executor = SingleThreadedExecutor(context=ros_context)
    source = rclpy.create_node("silent_source", context=ros_context)
    publisher = source.create_publisher(
        JointState, "joint_states", QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
    recorder = BagRecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(output)),
        Parameter("topics", value=["joint_states", "never/published"]),
    ])
    try:
        for node in (source, recorder):
            executor.add_node(node)
        spin_until(executor, lambda: publisher.get_subscription_count() == 1,
                   what="the recorder's subscription")
        (file,) = output.glob("*.mcap")  # before closing: the definition is on disk already
        found, _ = records(file.read_bytes())
        assert [op for _, op, _ in found][:3] == [Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL]
    finally:
        for node in (recorder, source):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
    check_bag(output, {"/joint_states": 0})
    assert bags.topic_infos(output)["/joint_states"].offered_qos_profiles[0]["reliability"] == "reliable"


KILLED_WRITER = textwrap.dedent(
    """
    import os, signal, sys
    from rover_slip_loc.bags import BagWriter
    writer = BagWriter(sys.argv[1]).open()
    writer.add_topic("joint_states", "sensor_msgs/msg/JointState", [{"reliability": "reliable"}])
    writer.add_topic("notes", "std_msgs/msg/String")
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


@pytest.fixture
def killed_bag(tmp_path: Path) -> Path:
    """A bag whose writer was SIGKILLed after declaring two topics, before any message."""
    path = tmp_path / "killed"
    result = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(path)],
                            capture_output=True, text=True, timeout=60, cwd=REPO)
    assert result.returncode == -signal.SIGKILL, result.stderr
    return path


def test_killed_before_the_first_message_has_its_definitions_on_disk(killed_bag: Path) -> None:
    """Header, then per topic its schema, channel and metadata record; no data end, no
    footer, no metadata.yaml."""
    assert sorted(p.name for p in killed_bag.iterdir()) == ["killed_0.mcap"]
    data = (killed_bag / "killed_0.mcap").read_bytes()
    found, end = records(data)
    assert end == len(data)
    assert [op for _, op, _ in found] == [Opcode.HEADER] + [
        Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA] * 2
    schemas, channels = definitions(found)
    assert {c.topic: schemas[c.schema_id].name for c in channels.values()} == TOPICS
    assert not bags.is_complete(killed_bag)


def test_recover_a_bag_killed_before_the_first_message(
    tmp_path: Path, killed_bag: Path, capsys: Any
) -> None:
    """recover writes a valid bag of the declared topics (QoS kept) with no message."""
    assert bags_main(["recover", str(killed_bag), "--out", str(tmp_path / "new")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("recovered 0 messages") and "0 chunks kept" in out[0]
    assert "  /joint_states: recovered 0" in out and "  /notes: recovered 0" in out
    check_bag(tmp_path / "new", {"/joint_states": 0, "/notes": 0})
    assert bags.topic_infos(tmp_path / "new")["/joint_states"].offered_qos_profiles[0][
        "reliability"] == "reliable"


def test_recover_a_bag_killed_inside_the_second_definition(
    tmp_path: Path, killed_bag: Path
) -> None:
    """Cut inside the second topic's channel record: the first topic is recovered, the cut
    is reported; the input is left as it is."""
    file = killed_bag / "killed_0.mcap"
    data = file.read_bytes()
    found, _ = records(data)
    second_channel = [pos for pos, op, _ in found if op == Opcode.CHANNEL][1]
    file.write_bytes(data[: second_channel + 20])
    report = bags.recover(killed_bag, tmp_path / "out")
    assert file.read_bytes() == data[: second_channel + 20]
    assert report.message_count == 0 and set(report.recovered) == {"/joint_states"}
    assert [(r.start, r.end) for r in report.damaged] == [(second_channel, second_channel + 20)]
    check_bag(tmp_path / "out", {"/joint_states": 0})


def test_recover_a_closed_empty_bag(tmp_path: Path) -> None:
    """A clean bag with declared topics and no message is recovered as the same topics."""
    path = tmp_path / "empty"
    with BagWriter(path) as writer:
        declare(writer)
    report = bags.recover(path)
    assert report.output == tmp_path / "empty_recovered"
    assert report.dropped == {} and report.damaged == [] and report.message_count == 0
    check_bag(report.output, {"/joint_states": 0, "/notes": 0})


def test_split_files_each_hold_their_definitions_once(tmp_path: Path) -> None:
    """Every file of a split bag: its schemas and channels once in its data section, none in
    a chunk (no duplicate for `mcap doctor` to warn of)."""
    path = tmp_path / "split"
    with BagWriter(path, max_bagfile_duration_s=90.0) as writer:
        declare(writer)
        for k in range(5):
            writer.write("notes", k * 60 * 10**9, String(data=f"note {k}"))
    files = sorted(path.glob("*.mcap"))
    assert [f.name for f in files] == ["split_0.mcap", "split_1.mcap", "split_2.mcap"]
    for file, notes in zip(files, [2, 2, 1]):
        check_closed_mcap(file, {"/joint_states": 0, "/notes": notes})
        kinds = [type(r).__name__ for r in
                 StreamReader(io.BytesIO(file.read_bytes()), validate_crcs=True).records]
        assert kinds.count("Channel") == 2 * len(TOPICS)  # data section and summary, no chunk
