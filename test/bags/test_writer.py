"""rover_slip_loc.bags.writer: rosbag2 parity, CRCs, compression, splitting, I/O errors."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from rover_slip_loc import bags
from rover_slip_loc.bags import BagWriter, jazzy_typestore
from rover_slip_loc.errors import BagCorruptError, BagError

EPOCH_NS = 60 * 10**9
store = jazzy_typestore()
String = store.types["std_msgs/msg/String"]
REPO = Path(__file__).resolve().parents[2]

# Published by rosidl for Jazzy: the type_hashes of the generated type descriptions
# (share/<package>/msg/<Type>.json of ros-jazzy-common-interfaces), also printed by
# `ros2 topic info --verbose` on a Jazzy machine for /joint_states.
PUBLISHED_RIHS01 = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "sensor_msgs/msg/JointState":
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
}


def write_strings(path: Path, epochs: int, **options: object) -> list[tuple[str, int, bytes]]:
    """Two String topics, one message each per 60 s epoch; returns what was written."""
    written = []
    with BagWriter(path, **options) as writer:  # type: ignore[arg-type]
        writer.add_topic("a", "std_msgs/msg/String", [{"reliability": "reliable"}])
        writer.add_topic("b", "std_msgs/msg/String")
        for k in range(epochs):
            for topic in ("/a", "/b"):
                data = bytes(store.serialize_cdr(String(data=f"{topic}{k}" * 20), String.__msgtype__))
                writer.write_raw(topic, k * EPOCH_NS, data)
                written.append((topic, k * EPOCH_NS, data))
    return written


def mcap_messages(path: Path) -> list[tuple[str, int, bytes]]:
    """Every message of every MCAP file of ``path``, read with mcap's CRC-validating reader."""
    out = []
    for file in sorted(path.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1])):
        with file.open("rb") as stream:
            reader = make_reader(stream, validate_crcs=True)
            out += [(c.topic, m.log_time, bytes(m.data)) for _, c, m in reader.iter_messages()]
    return out


def test_type_hashes_are_the_published_rihs01() -> None:
    """The RIHS01 hashes the writer records equal the ones rosidl publishes for Jazzy."""
    for msgtype, published in PUBLISHED_RIHS01.items():
        assert store.hash_rihs01(msgtype) == published
    # and the installed rosidl type descriptions agree (when the wheel ships them)
    installed = Path(sys.prefix) / "share" / "std_msgs" / "msg" / "String.json"
    if installed.is_file():
        hashes = json.loads(installed.read_text())["type_hashes"]
        assert hashes[0]["hash_string"] == PUBLISHED_RIHS01["std_msgs/msg/String"]


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_rosbag2_parity(tmp_path: Path, compression: str) -> None:
    """<bag>_0.mcap, ros_distro jazzy, topic_type_hash = type_description_hash, CRCs on."""
    path = tmp_path / "run"
    written = write_strings(path, 5, compression=compression)
    assert sorted(p.name for p in path.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["run_0.mcap"]
    assert info["files"] == [{
        "path": "run_0.mcap", "starting_time": {"nanoseconds_since_epoch": 0},
        "duration": {"nanoseconds": 4 * EPOCH_NS}, "message_count": 10,
    }]
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert hashes == {"/a": PUBLISHED_RIHS01["std_msgs/msg/String"]} | {
        "/b": PUBLISHED_RIHS01["std_msgs/msg/String"]}
    with (path / "run_0.mcap").open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == "ros2"
        assert summary is not None
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"] == hashes[channel.topic]
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"]) == next(
                t["topic_metadata"]["offered_qos_profiles"] for t in info["topics_with_message_count"]
                if t["topic_metadata"]["name"] == channel.topic)
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert len(summary.chunk_indexes) == 5  # one chunk per epoch
        assert {c.compression for c in summary.chunk_indexes} == {"" if compression == "none" else "zstd"}
        rosbag2_records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    (record,) = rosbag2_records
    assert yaml.safe_load(record.metadata["serialized_metadata"])["ros_distro"] == "jazzy"
    # every chunk carries its CRC: recompute them
    with (path / "run_0.mcap").open("rb") as stream:
        from mcap.stream_reader import StreamReader
        chunks = [r for r in StreamReader(stream, emit_chunks=True).records
                  if type(r).__name__ == "Chunk"]
    assert len(chunks) == 5 and all(chunk.uncompressed_crc != 0 for chunk in chunks)
    assert mcap_messages(path) == written
    with Reader(path) as rosbags_reader:
        assert [(c.topic, t, bytes(d)) for c, t, d in rosbags_reader.messages()] == written


@pytest.mark.parametrize("split", [{"max_bagfile_duration_s": 150.0}, {"max_bagfile_size": 1500}],
                         ids=["by-duration", "by-size"])
def test_split_bags_read_back_whole(tmp_path: Path, split: dict[str, float]) -> None:
    """Like `ros2 bag record -d/-b`: <bag>_0.mcap, <bag>_1.mcap, ... all in metadata.yaml; read
    back whole with rosbags, mcap (CRCs validated), mcap_ros2 and our reader."""
    path = tmp_path / "split"
    written = write_strings(path, 12, **split)
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    names = info["relative_file_paths"]
    assert len(names) >= 3 and names == [f"split_{i}.mcap" for i in range(len(names))]
    assert sorted(p.name for p in path.glob("*.mcap")) == sorted(names)
    assert [f["path"] for f in info["files"]] == names
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 24
    if "max_bagfile_duration_s" in split:  # a new file once a message is > 150 s after its first
        assert [f["message_count"] for f in info["files"]] == [6, 6, 6, 6]
        assert all(f["duration"]["nanoseconds"] <= 150 * 10**9 for f in info["files"])
    with Reader(path) as reader:
        assert [(c.topic, t, bytes(d)) for c, t, d in reader.messages()] == written
    assert mcap_messages(path) == written
    assert list(bags.read_raw_messages(path)) == written
    decoded = []
    for name in names:
        with (path / name).open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            decoded += [m.data for _, _, _, m in reader.iter_decoded_messages()]
    assert decoded == [f"{topic}{k}" * 20 for k in range(12) for topic in ("/a", "/b")]


def test_writer_options_are_checked(tmp_path: Path) -> None:
    """Bad options are refused with the allowed values."""
    with pytest.raises(BagError, match="none, zstd"):
        BagWriter(tmp_path / "x", compression="lz5")
    with pytest.raises(BagError, match=">= 1024"):
        BagWriter(tmp_path / "x", max_bagfile_size=10)
    with pytest.raises(BagError, match="max_bagfile_duration_s"):
        BagWriter(tmp_path / "x", max_bagfile_duration_s=float("nan"))
    with pytest.raises(BagError, match="chunk_size"):
        BagWriter(tmp_path / "x", chunk_size=0)


def test_reader_reports_a_crc_mismatch(tmp_path: Path) -> None:
    """One flipped byte inside a chunk's messages: reading raises BagCorruptError, never
    returns the damaged message."""
    path = tmp_path / "flip"
    write_strings(path, 5)
    file = path / "flip_0.mcap"
    data = bytearray(file.read_bytes())
    offset = data.find(b"/a2/a2/a2")  # the message of /a at epoch 2, inside its chunk
    assert offset > 0
    data[offset] ^= 0x01
    file.write_bytes(bytes(data))
    with pytest.raises(BagCorruptError, match="checksum mismatch.*recover"):
        list(bags.read_raw_messages(path))
    with pytest.raises(BagCorruptError):
        list(bags.read_messages(path))


SIZE_LIMITED_WRITER = textwrap.dedent(
    """
    import resource, signal, sys
    from rover_slip_loc.bags import BagWriter, jazzy_typestore
    from rover_slip_loc.errors import BagWriteError
    String = jazzy_typestore().types["std_msgs/msg/String"]
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # exceeding the limit: EFBIG, not a kill
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
    writer = BagWriter(sys.argv[1]).open()
    writer.add_topic("a", "std_msgs/msg/String")
    try:
        for k in range(1000):
            writer.write("a", k * 60 * 10**9, String(data=f"a{k}" * 100))
    except BagWriteError as exc:
        print(exc, file=sys.stderr)
        writer.close()  # closes the file, writes nothing more
        sys.exit(1)
    """
)


def test_file_size_limit_is_one_clear_error_and_recoverable(tmp_path: Path) -> None:
    """A write beyond RLIMIT_FSIZE (as a full disk): one line naming the bag, the file, the
    error and what is on disk; the part on disk is recovered."""
    path, limit = tmp_path / "limited", 40_000
    result = subprocess.run([sys.executable, "-c", SIZE_LIMITED_WRITER, str(path), str(limit)],
                            capture_output=True, text=True, timeout=60, cwd=REPO)
    assert result.returncode == 1, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "File too large (EFBIG)" in line and str(path / "limited_0.mcap") in line
    assert "recover" in line and "messages are on disk" in line
    on_disk = int(line.split("; ")[1].split(" bytes")[0])
    assert 0 < on_disk <= limit
    kept = int(line.split(" with ")[1].split(" messages")[0])
    report = bags.recover(path, tmp_path / "repaired")
    assert report.recovered["/a"].count == kept > 0
    got = [msg.data for _, _, msg in bags.read_messages(tmp_path / "repaired")]
    assert got == [f"a{k}" * 100 for k in range(kept)]
