"""Recovery of damaged or unfinished bags into a new bag; the input is only ever read.

A bag whose writer was killed has MCAP files without summary and no ``metadata.yaml``; a bag
damaged on disk has chunks that no longer match their CRC. :func:`recover` scans every MCAP
file of the bag byte-wise (read-only memory map) and keeps exactly the messages of the chunks
that prove intact:

* every record length is bounded by what is left of the file, every decompressed size by
  :data:`MAX_CHUNK_BYTES`, so a damaged length field costs nothing but the record;
* a chunk is kept when its uncompressed CRC matches (a chunk written without CRC, CRC 0, is
  kept when it parses whole and is reported as unverified);
* after a damaged record the scan resynchronises on the next byte that starts a chunk whose
  framing is consistent and whose CRC matches: nothing outside CRC-checked chunks is taken
  for a message, so no message is invented;
* channel and schema definitions come from the intact chunks, else from the CRC-checked
  summary section, else from the schema and channel records of the data section and the
  per-topic metadata records our writer repeats there (each checked against the Jazzy type
  store; two of them that disagree are both dropped).

Every topic with a definition is declared in the new bag, also one without a recovered
message: a bag closed or killed before its first message is recovered as a bag of its declared
topics with no message. Only when neither an intact chunk nor a definition is found is there
nothing to recover.

The result is written with :class:`~rover_slip_loc.bags.writer.BagWriter` into a new
directory (``out``, by default ``<bag>_recovered`` beside the input), never over an existing
path. :class:`RecoveryReport` says per topic what was recovered and dropped, with time ranges.
"""
from __future__ import annotations

import io
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
import zstandard  # a dependency of mcap (its zstd chunks)
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import CRCValidationError, breakup_chunk

from rover_slip_loc.bags.qos import METADATA_FILE, absolute_topic, jazzy_typestore, parse_qos_profiles
from rover_slip_loc.bags.reader import MCAP_MAGIC, mcap_files, summary_section
from rover_slip_loc.bags.writer import CHANNEL_METADATA_NAME, BagWriter
from rover_slip_loc.errors import BagError, BagUnrecoverableError

FRAME = 9  # opcode (1 byte) + record length (8 bytes)
CHUNK_FIXED = 8 + 8 + 8 + 4 + 4 + 8  # start, end, uncompressed size, CRC, compression, data length
CHUNK_COMPRESSIONS = frozenset({b"", b"zstd", b"lz4"})  # what an MCAP chunk may name
MAX_CHUNK_BYTES = 1 << 30
"""Largest decompressed chunk accepted (a damaged size field must not exhaust the memory)."""
_DAMAGE = (
    McapError, zstandard.ZstdError, ValueError, struct.error, EOFError, KeyError, IndexError,
    RuntimeError,
)
"""What parsing damaged bytes may raise (zstandard its ZstdError, lz4 RuntimeError, mcap its
McapError or ValueError, struct and slicing the rest)."""


@dataclass
class TimeRange:
    """Message counts and log-time range [ns] of one topic."""

    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, stamp_ns: int, count: int = 1) -> None:
        """Count ``count`` messages at ``stamp_ns``."""
        self.count += count
        self.first_ns = stamp_ns if self.first_ns is None else min(self.first_ns, stamp_ns)
        self.last_ns = stamp_ns if self.last_ns is None else max(self.last_ns, stamp_ns)

    def __str__(self) -> str:
        if self.first_ns is None or self.last_ns is None:
            return f"{self.count}"
        return f"{self.count} [{self.first_ns / 1e9:.3f} s .. {self.last_ns / 1e9:.3f} s]"


@dataclass
class DamagedRegion:
    """Bytes of one MCAP file that were skipped, and why."""

    file: str
    start: int
    end: int
    reason: str

    def __str__(self) -> str:
        return f"{self.file} bytes {self.start}..{self.end}: {self.reason}"


@dataclass
class RecoveryReport:
    """What :func:`recover` kept and dropped."""

    source: Path
    output: Path | None
    recovered: dict[str, TimeRange] = field(default_factory=dict)
    dropped: dict[str, TimeRange] = field(default_factory=dict)
    """Per topic, messages known to be lost: from the message indexes beside damaged chunks
    and, for a closed bag, from the counts in its ``metadata.yaml``."""
    damaged: list[DamagedRegion] = field(default_factory=list)
    chunks_kept: int = 0
    chunks_unverified: int = 0
    unknown_channel_messages: int = 0

    @property
    def message_count(self) -> int:
        """Messages written to the recovered bag."""
        return sum(r.count for r in self.recovered.values())

    def lines(self) -> list[str]:
        """The report as printed by ``python -m rover_slip_loc.bags recover``."""
        out = [
            f"recovered {self.message_count} messages from {self.source} into {self.output} "
            f"({self.chunks_kept} chunks kept, {self.chunks_unverified} of them without CRC; "
            f"{len(self.damaged)} damaged regions skipped)"
        ]
        for topic in sorted(set(self.recovered) | set(self.dropped)):
            kept = self.recovered.get(topic, TimeRange())
            lost = self.dropped.get(topic)
            out.append(f"  {topic}: recovered {kept}" + (f", dropped {lost}" if lost else ""))
        if self.unknown_channel_messages:
            out.append(
                f"  {self.unknown_channel_messages} intact messages dropped: no intact definition "
                "of their channel (or a log time beyond 2**63 ns)"
            )
        out.extend(f"  skipped {region}" for region in self.damaged)
        return out


@dataclass(frozen=True)
class _Definition:
    topic: str
    msgtype: str
    qos: str
    type_hash: str | None


@dataclass
class _FileScan:
    """What one MCAP file holds that can be trusted."""

    name: str
    messages: list[Message] = field(default_factory=list)
    chunk_channels: dict[int, _Definition] = field(default_factory=dict)
    fallback_channels: dict[int, _Definition] = field(default_factory=dict)
    lost_indexes: list[MessageIndex] = field(default_factory=list)
    data_schemas: dict[int, Schema] = field(default_factory=dict)
    """Schema records of the data section outside chunks."""
    declared: dict[int, list[_Definition]] = field(default_factory=dict)
    """Channel id -> the definitions its data-section channel and metadata records give."""

    @property
    def channels(self) -> dict[int, _Definition]:
        """Channel id -> definition: those inside intact chunks win over the summary's."""
        return {**self.fallback_channels, **self.chunk_channels}


def default_output(bag: Path) -> Path:
    """``<bag>_recovered`` beside ``bag``."""
    return bag.parent / f"{bag.name}_recovered"


def _split_index(path: Path) -> tuple[int, str]:
    match = re.search(r"_(\d+)\.mcap$", path.name)
    return (int(match.group(1)) if match else -1, path.name)


def recover(path: str | Path, out: str | Path | None = None) -> RecoveryReport:
    """Write what can be trusted of the bag at ``path`` into a new bag at ``out``.

    ``path`` is a bag directory (or one ``.mcap`` file); it is never modified. ``out`` must not
    exist (default :func:`default_output`). Raises :class:`~rover_slip_loc.errors.BagError` for
    an unusable path and :class:`~rover_slip_loc.errors.BagUnrecoverableError` when neither an
    intact chunk nor a channel definition is found (nothing is written then). Topics declared
    but without a recovered message are kept, with no message."""
    source = Path(path)
    if source.is_dir():
        files = sorted(mcap_files(source), key=_split_index)
    elif source.is_file() and source.suffix == ".mcap":
        files = [source]
    else:
        raise BagError(f"{source} is not a bag directory or an .mcap file")
    if not files:
        raise BagUnrecoverableError(f"{source} holds no .mcap file: nothing to recover")
    if out is not None:
        target = Path(out)
    else:
        target = default_output(source.with_suffix("") if source.is_file() else source)
    if target.exists() or target.is_symlink():
        raise BagError(f"{target} exists; recover writes a new bag and overwrites nothing")
    if source.is_dir() and target.resolve().is_relative_to(source.resolve()):
        raise BagError(f"{target} is inside {source}; recover writes nothing into its input")
    report = RecoveryReport(source=source, output=None)
    scans = [_scan_file(file, report) for file in files]
    if not report.chunks_kept and not any(scan.channels for scan in scans):
        raise BagUnrecoverableError(
            f"{source}: no intact chunk and no channel definition in "
            f"{', '.join(f.name for f in files)}; nothing to recover"
        )
    _write(target, scans, report)
    report.output = target
    _count_dropped(source, scans, report)
    return report


def _write(target: Path, scans: list[_FileScan], report: RecoveryReport) -> None:
    """Declare every defined topic (in the order of the files and their channel ids), then
    write the intact messages. A definition giving a declared topic another type is not used."""
    types: dict[str, str] = {}
    with BagWriter(target) as writer:
        for scan in scans:
            for _, definition in sorted(scan.channels.items()):
                if definition.topic not in types:
                    writer.add_topic(definition.topic, definition.msgtype, definition.qos or ())
                    types[definition.topic] = definition.msgtype
                    report.recovered.setdefault(definition.topic, TimeRange())
        for scan in scans:
            channels = scan.channels
            for message in scan.messages:
                definition = channels.get(message.channel_id)
                if (
                    definition is None
                    or types.get(definition.topic) != definition.msgtype
                    or message.log_time >= 2**63  # no rosbag2 time
                ):
                    report.unknown_channel_messages += 1
                    continue
                writer.write_raw(definition.topic, message.log_time, message.data)
                report.recovered[definition.topic].add(message.log_time)


def _count_dropped(source: Path, scans: list[_FileScan], report: RecoveryReport) -> None:
    """Per-topic losses: the message indexes of damaged chunks, else the metadata counts."""
    for scan in scans:
        channels = scan.channels
        for index in scan.lost_indexes:
            definition = channels.get(index.channel_id)
            if definition is not None and index.records:
                lost = report.dropped.setdefault(definition.topic, TimeRange())
                for stamp, _ in index.records:
                    lost.add(stamp)
    expected = _metadata_counts(source)
    for topic, count in expected.items():
        missing = count - report.recovered.get(topic, TimeRange()).count
        known = report.dropped.get(topic, TimeRange()).count
        if missing > known:
            report.dropped.setdefault(topic, TimeRange()).count = missing


def _metadata_counts(source: Path) -> dict[str, int]:
    """Topic -> message count of the bag's ``metadata.yaml`` if it is readable, else empty."""
    try:
        info = yaml.safe_load((source / METADATA_FILE).read_text())["rosbag2_bagfile_information"]
        return {
            str(t["topic_metadata"]["name"]): int(t["message_count"])
            for t in info["topics_with_message_count"]
        }
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return {}


# -- scanning ---------------------------------------------------------------------------------


def _scan_file(file: Path, report: RecoveryReport) -> _FileScan:
    scan = _FileScan(file.name)
    data = file.read_bytes()  # read only; one file's bytes at a time (the intact messages of
    # all files are held until they are written)
    if not data:
        report.damaged.append(DamagedRegion(file.name, 0, 0, "empty file"))
    else:
        _scan(memoryview(data), scan, report)
    for channel_id, candidates in scan.declared.items():
        if len(set(candidates)) == 1:  # the summary's definition, if any, wins
            scan.fallback_channels.setdefault(channel_id, candidates[0])
    return scan


_DATA_SECTION_OPCODES = frozenset(Opcode) - {Opcode.CHUNK, Opcode.FOOTER}
"""Record kinds besides chunks and the footer; in step with the file they are skipped by their
length (schema, channel and metadata records are read for channel definitions)."""


def _scan(data: memoryview, scan: _FileScan, report: RecoveryReport) -> None:
    """Walk the records of one file; keep intact chunks, resynchronise after damage.

    In step with the file, each record is skipped by its length; a record whose length or kind
    is damaged puts the walk out of step, and it continues at the next intact chunk. Since a
    damaged length may also look fine, the bytes a record claims are searched for an intact
    chunk first (an intact chunk never lies inside another record)."""
    size = len(data)
    _read_summary(data, scan)
    pos = len(MCAP_MAGIC) if bytes(data[: len(MCAP_MAGIC)]) == MCAP_MAGIC else 0
    if pos == 0:
        report.damaged.append(DamagedRegion(scan.name, 0, 0, "no MCAP magic at the start"))
    after_damaged_chunk = False
    in_summary = False  # after the data end: the summary, trusted only as a whole (its CRC)
    while pos + FRAME <= size:
        opcode = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + FRAME], "little")
        end = pos + FRAME + length
        failure = ""
        if end > size:  # every length is bounded by the file size
            failure = "record longer than the rest of the file (truncated or damaged length)"
        elif opcode == Opcode.CHUNK:
            kept, framed, failure = _take_chunk(data[pos + FRAME : end], scan, report)
            if kept:
                pos, after_damaged_chunk = end, False
                continue
            if not framed:
                end = size  # its length cannot be trusted
        elif opcode == Opcode.FOOTER:
            return  # the summary was read above; the closing magic follows
        elif opcode not in _DATA_SECTION_OPCODES:
            failure, end = f"unknown record kind 0x{opcode:02x}", size
        # Damaged (failure) or a record to skip: is there an intact chunk inside it?
        found = _find_intact_chunk(data, pos + 1, end, scan, report)
        if found is not None:
            report.damaged.append(DamagedRegion(
                scan.name, pos, found[0], failure or "record with a damaged length"))
            pos, after_damaged_chunk = found[1], False
            continue
        if failure:
            report.damaged.append(DamagedRegion(scan.name, pos, min(end, size), failure))
            if end >= size:
                return
            pos, after_damaged_chunk = end, opcode == Opcode.CHUNK
            continue
        if opcode == Opcode.METADATA:
            _take_channel_metadata(data[pos + FRAME : end], scan)
        elif opcode == Opcode.MESSAGE_INDEX and after_damaged_chunk:
            index = _parse(MessageIndex, data[pos + FRAME : end])
            if isinstance(index, MessageIndex):
                scan.lost_indexes.append(index)
        else:
            after_damaged_chunk = False
            in_summary = in_summary or opcode == Opcode.DATA_END
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL) and not in_summary:
                _take_definition(opcode, data[pos + FRAME : end], scan)
        pos = end
    if pos < size:
        report.damaged.append(DamagedRegion(scan.name, pos, size, "truncated record at the end"))


def _find_intact_chunk(
    data: memoryview, start: int, stop: int, scan: _FileScan, report: RecoveryReport
) -> tuple[int, int] | None:
    """Take the first intact chunk that starts in ``[start, stop)``; its (start, end)."""
    pos = _next_chunk_candidate(data, start, stop)
    while pos < stop:
        length = int.from_bytes(data[pos + 1 : pos + FRAME], "little")
        end = pos + FRAME + length
        kept, _, _ = _take_chunk(data[pos + FRAME : end], scan, report)
        if kept:
            return pos, end
        pos = _next_chunk_candidate(data, pos + 1, stop)
    return None


_CHUNK_OPCODE = bytes((Opcode.CHUNK,))


def _next_chunk_candidate(data: memoryview, start: int, stop: int) -> int:
    """The first offset in ``[start, stop)`` whose bytes frame a chunk consistently: record
    length within the file, a compression name of at most 4 bytes, and a data length that
    agrees with the record length (``stop`` if there is none)."""
    size = len(data)
    pos = start
    while True:
        pos = data.obj.find(_CHUNK_OPCODE, pos, stop)  # type: ignore[union-attr]
        if pos < 0 or pos + FRAME + CHUNK_FIXED > size:
            return stop
        length = int.from_bytes(data[pos + 1 : pos + FRAME], "little")
        head = pos + FRAME
        if CHUNK_FIXED <= length <= size - head:
            name_length = int.from_bytes(data[head + 28 : head + 32], "little")
            if name_length <= 4 and CHUNK_FIXED + name_length <= length:
                body = head + 32 + name_length
                data_length = int.from_bytes(data[body : body + 8], "little")
                if data_length == length - CHUNK_FIXED - name_length:
                    return pos
        pos += 1


def _take_chunk(
    record: memoryview, scan: _FileScan, report: RecoveryReport
) -> tuple[bool, bool, str]:
    """Check one chunk record's content; keep its messages if it is intact.

    Returns (kept, framed, why not): ``framed`` when the record's lengths agree with each
    other, so that the damage lies inside it."""
    if len(record) < CHUNK_FIXED:
        return False, False, "chunk shorter than its fixed fields"
    uncompressed_size, crc, name_length = struct.unpack_from("<QII", record, 16)
    if name_length > 4 or CHUNK_FIXED + name_length > len(record):
        return False, False, "chunk with a damaged compression field"
    (data_length,) = struct.unpack_from("<Q", record, 32 + name_length)
    if data_length != len(record) - CHUNK_FIXED - name_length:
        return False, False, "chunk whose data length disagrees with its record length"
    compression = bytes(record[32 : 32 + name_length])
    if compression not in CHUNK_COMPRESSIONS:
        return False, True, f"chunk with unknown compression {compression!r}"
    if uncompressed_size > MAX_CHUNK_BYTES or (
        not compression and uncompressed_size != data_length
    ):
        return False, True, "chunk with a damaged uncompressed size"
    if compression == b"zstd" and not _zstd_size_matches(
        record[CHUNK_FIXED + name_length :], uncompressed_size
    ):
        return False, True, "chunk whose zstd frame disagrees with its uncompressed size"
    chunk = _parse(Chunk, record)
    if not isinstance(chunk, Chunk):
        return False, True, "chunk that does not parse"
    try:
        records = breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError:
        return False, True, "chunk CRC mismatch"
    except _DAMAGE as exc:
        return False, True, f"chunk content that does not parse ({type(exc).__name__})"
    channels: dict[int, _Definition] = {}
    schemas: dict[int, Schema] = {}
    messages = []
    for item in records:
        if isinstance(item, Schema):
            schemas[item.id] = item
        elif isinstance(item, Channel):
            definition = _definition(item, schemas)
            if definition is not None:
                channels[item.id] = definition
        elif isinstance(item, Message):
            if not chunk.message_start_time <= item.log_time <= chunk.message_end_time:
                return False, True, "chunk with a message outside its time range"
            messages.append(item)
    scan.chunk_channels.update(channels)
    scan.messages.extend(messages)
    report.chunks_kept += 1
    report.chunks_unverified += crc == 0
    return True, True, ""


def _zstd_size_matches(data: memoryview, uncompressed_size: int) -> bool:
    """Whether a zstd frame header declares ``uncompressed_size`` (or no size), so that
    decompressing it cannot allocate more than a chunk may hold."""
    try:
        declared = zstandard.frame_content_size(bytes(data[:18]))
    except zstandard.ZstdError:
        return False
    return declared in (uncompressed_size, -1) and (declared != -1 or uncompressed_size <= MAX_CHUNK_BYTES)


def _parse(kind: type, content: memoryview) -> object | None:
    """``kind.read`` of one record's content (an mcap record class), or ``None`` if it does
    not parse."""
    try:
        return kind.read(ReadDataStream(io.BytesIO(bytes(content))))
    except _DAMAGE:
        return None


def _definition(channel: Channel, schemas: dict[int, Schema]) -> _Definition | None:
    schema = schemas.get(channel.schema_id)
    if schema is None or channel.message_encoding != "cdr":
        return None
    return _checked_definition(
        channel.topic, schema.name, channel.metadata.get("offered_qos_profiles", ""),
        channel.metadata.get("topic_type_hash"),
    )


def _checked_definition(topic: str, msgtype: str, qos: str, type_hash: str | None) -> _Definition | None:
    """A definition whose type is in the Jazzy store and whose hash (if given) is its hash."""
    store = jazzy_typestore()
    try:
        name = absolute_topic(topic)
    except BagError:
        return None
    if msgtype not in store.fielddefs:
        return None
    if type_hash and type_hash != store.hash_rihs01(msgtype):
        return None
    try:
        parse_qos_profiles(qos)
    except BagError:
        qos = ""  # the profiles are lost, the messages are not
    return _Definition(name, msgtype, qos, type_hash)


def _take_channel_metadata(content: memoryview, scan: _FileScan) -> None:
    record = _parse(Metadata, content)
    if not isinstance(record, Metadata) or record.name != CHANNEL_METADATA_NAME:
        return
    fields = record.metadata
    try:
        channel_id = int(fields["channel_id"])
        definition = _checked_definition(
            fields["topic"], fields["type"], fields.get("offered_qos_profiles", ""),
            fields.get("topic_type_hash"),
        )
    except (KeyError, ValueError):
        return
    if definition is not None:
        scan.declared.setdefault(channel_id, []).append(definition)


def _take_definition(opcode: int, content: memoryview, scan: _FileScan) -> None:
    """A schema or channel record of the data section, outside chunks (as our writer writes
    them when a topic is added)."""
    if opcode == Opcode.SCHEMA:
        schema = _parse(Schema, content)
        if isinstance(schema, Schema):
            scan.data_schemas.setdefault(schema.id, schema)
        return
    channel = _parse(Channel, content)
    if isinstance(channel, Channel):
        definition = _definition(channel, scan.data_schemas)
        if definition is not None:
            scan.declared.setdefault(channel.id, []).append(definition)


def _read_summary(data: memoryview, scan: _FileScan) -> None:
    """Channel definitions of the summary section, if the footer and its CRC are intact."""
    found = summary_section(lambda offset, length: bytes(data[offset : offset + length]),
                            len(data), require_crc=True)
    if isinstance(found, str) or found == (0, 0):
        return
    summary_start, footer = found
    schemas: dict[int, Schema] = {}
    for opcode, content in _records(data[summary_start:footer]):
        stream = ReadDataStream(io.BytesIO(bytes(content)))
        try:
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(stream)
                schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel = Channel.read(stream)
                definition = _definition(channel, schemas)
                if definition is not None:
                    scan.fallback_channels[channel.id] = definition
        except _DAMAGE:
            return


def _records(section: memoryview) -> Iterator[tuple[int, memoryview]]:
    pos = 0
    while pos + FRAME <= len(section):
        length = int.from_bytes(section[pos + 1 : pos + FRAME], "little")
        if pos + FRAME + length > len(section):
            return
        yield section[pos], section[pos + FRAME : pos + FRAME + length]
        pos += FRAME + length
