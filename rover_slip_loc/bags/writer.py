"""Writing rosbag2 directories in MCAP storage, on the public API of the ``mcap`` library.

What is written (the fields, and how each was checked against rosbag2, are in docs/bags.md):

* one MCAP file per split, ``<bag>_0.mcap``, ``<bag>_1.mcap``, ... (profile ``ros2``, schemas in
  ``ros2msg`` encoding from the rosbags ROS 2 Jazzy type store, CDR messages, channel metadata
  ``offered_qos_profiles`` and ``topic_type_hash``, a ``rosbag2`` metadata record);
* every schema and channel record once in the data section, outside the chunks, written out as
  soon as its topic is added: a bag closed (or killed) before its first message still has its
  channels in the data section, as ``mcap doctor`` requires of the summary's channels;
* chunk CRCs and the data-section CRC, optional zstd chunk compression;
* ``metadata.yaml`` (version :data:`~rover_slip_loc.bags.qos.METADATA_VERSION`, ``ros_distro:
  jazzy``) when the writer is closed.

Splitting, like ``ros2 bag record -b/-d``: before a message is written, a new file is started
when the current file holds ``max_bagfile_size`` bytes or more, or when the message is more than
``max_bagfile_duration_s`` after the first message of the current file.

Durability policy (what survives a SIGKILL)
-------------------------------------------
The MCAP summary and ``metadata.yaml`` are written on close. Until then messages are collected
in a *chunk* in memory; the chunk is written to the file and flushed to the operating system
(so that it survives the death of the process; a power cut only with ``fsync=True``) when

* a message arrives whose timestamp is ``chunk_interval_ns`` (default 1 s) or more away from the
  first message of the pending chunk -- with the rover's 60 s sensor cadence every epoch gets its
  own chunk, and the next epoch writes the previous one out;
* :meth:`BagWriter.flush` is called (the ``bag_recorder`` node does so on a wall-clock timer);
* the pending chunk holds ``chunk_size`` bytes of messages (default 1 MiB).

So a killed writer loses at most the pending chunk: the last sensor epoch, or what arrived since
the last :meth:`BagWriter.flush`. Each topic's definition is written, outside any chunk, when
it is added, twice: as its MCAP schema and channel records and as an MCAP metadata record
(``rover_slip_loc.channel``), so that :func:`~rover_slip_loc.bags.recover.recover` can decode
the chunks of a killed writer and tell a damaged definition from an intact one.

The MCAP records are written with the record classes of the ``mcap`` library
(``mcap.records``), the file layout (data section with its CRC, summary, summary offsets,
footer with its CRC) by :class:`_McapFile` after the MCAP specification: the ``mcap`` library's
``Writer`` keeps schema and channel records in its pending chunk and drops them when no message
follows.

An I/O error (disk full, file size limit, ...) raises :class:`~rover_slip_loc.errors.BagWriteError`
naming the file, the error and how much reached the disk; the writer then refuses further
writes, and what reached the disk is recoverable.
"""
from __future__ import annotations

import errno
import os
import shutil
import struct
import threading
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import yaml
import zstandard  # a dependency of mcap (its zstd chunks)
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Header,
    McapRecord,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from rover_slip_loc.bags.qos import (
    DEFAULT_CHUNK_INTERVAL_NS,
    METADATA_FILE,
    METADATA_VERSION,
    STORAGE_IDENTIFIER,
    QosProfiles,
    absolute_topic,
    jazzy_typestore,
    parse_qos_profiles,
    qos_profiles_as_dicts,
)
from rover_slip_loc.errors import BagError, BagWriteError, UnknownTopicError

ROS_DISTRO = "jazzy"
"""The ``ros_distro`` written: the type store is Jazzy's, so the bag is a Jazzy bag."""
MCAP_PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
CHANNEL_METADATA_NAME = "rover_slip_loc.channel"
"""Name of the MCAP metadata record that repeats a channel's definition outside the chunks."""
ROSBAG2_METADATA_NAME = "rosbag2"
"""Name of the MCAP metadata record holding the serialised bag metadata, as rosbag2 writes it."""
DEFAULT_CHUNK_SIZE = 1024 * 1024
MIN_SPLIT_SIZE = 1024
"""Smallest ``max_bagfile_size`` (rosbag2's MCAP storage refuses smaller ones too)."""
COMPRESSIONS = {"none": "", "zstd": "zstd"}
"""``compression`` option -> the chunk records' compression field."""
MCAP_MAGIC = b"\x89MCAP0\r\n"
MCAP_LIBRARY = "rover_slip_loc (mcap-python records)"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length; channel id, sequence, log and publish time
_MESSAGE_OVERHEAD = _MESSAGE_HEAD.size
_FOOTER_HEAD = struct.Struct("<BQQQ")  # opcode, record length; summary start, summary offset start


def mcap_file_name(bag: Path, index: int) -> str:
    """The name rosbag2 gives the ``index``-th file of the bag directory ``bag``."""
    return f"{bag.name}_{index}.mcap"


def _remove_existing_bag(path: Path) -> None:
    """Delete ``path`` if it holds only what a rosbag2 directory holds, else refuse."""
    if not path.is_dir() or not all(
        entry.is_file() and (entry.name == METADATA_FILE or entry.suffix in {".mcap", ".db3"})
        for entry in path.iterdir()
    ):
        raise BagError(
            f"{path} exists and is not a rosbag2 directory (only metadata.yaml and .mcap/.db3 "
            "files); refusing to delete it"
        )
    shutil.rmtree(path)


@dataclass
class _Topic:
    """A declared topic and its counts."""

    name: str
    msgtype: str
    qos_yaml: str
    type_hash: str
    channel_id: int = 0
    count: int = 0


@dataclass
class _File:
    """One MCAP file of the bag."""

    path: Path
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0


def _encoded(record: McapRecord) -> bytes:
    """One MCAP record as bytes (opcode, length, content)."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class _McapFile:
    """One MCAP file written record by record (mcap.dev/spec), on a binary stream.

    The data section is the magic, the header, then schema, channel and metadata records as
    they are added and chunks (each followed by its message indexes) as they are written out;
    :meth:`finish` adds the data-end record with the CRC of the data section, the summary
    (schemas, channels, statistics, chunk and metadata indexes), the summary offsets and the
    footer with the summary CRC. Every chunk carries the CRC of its uncompressed records."""

    def __init__(self, stream: BinaryIO, compression: str) -> None:
        self._stream = stream
        self._compression = compression
        self._size = 0
        self._data_crc = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_ns = 0
        self._end_ns = 0
        self._chunk = bytearray()
        self._chunk_records: dict[int, list[tuple[int, int]]] = {}
        self._chunk_start_ns = 0
        self._chunk_end_ns = 0

    @property
    def size(self) -> int:
        """Bytes handed to the stream so far."""
        return self._size

    def _emit(self, data: bytes) -> None:
        """Write bytes of the data section (covered by its CRC)."""
        self._stream.write(data)
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._size += len(data)

    def start(self, profile: str, library: str) -> None:
        """The magic and the header."""
        self._emit(MCAP_MAGIC + _encoded(Header(profile=profile, library=library)))

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Write a schema record to the data section; returns its id."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._emit(_encoded(schema))
        self._schemas.append(schema)
        return schema.id

    def add_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        """Write a channel record to the data section; returns its id."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata))
        self._emit(_encoded(channel))
        self._channels.append(channel)
        self._channel_counts[channel.id] = 0
        return channel.id

    def add_metadata(self, name: str, fields: dict[str, str]) -> None:
        """Write a metadata record to the data section (indexed in the summary)."""
        offset, data = self._size, _encoded(Metadata(name=name, metadata=dict(fields)))
        self._emit(data)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(data), name=name))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        """Add a message to the pending chunk (written by :meth:`write_chunk`)."""
        if self._chunk_records:
            self._chunk_start_ns = min(self._chunk_start_ns, log_time)
            self._chunk_end_ns = max(self._chunk_end_ns, log_time)
        else:
            self._chunk_start_ns = self._chunk_end_ns = log_time
        self._chunk_records.setdefault(channel_id, []).append((log_time, len(self._chunk)))
        self._chunk += _MESSAGE_HEAD.pack(
            Opcode.MESSAGE, _MESSAGE_OVERHEAD - 9 + len(data), channel_id, 0, log_time, publish_time
        )
        self._chunk += data
        if self._message_count:
            self._start_ns = min(self._start_ns, log_time)
            self._end_ns = max(self._end_ns, log_time)
        else:
            self._start_ns = self._end_ns = log_time
        self._message_count += 1
        self._channel_counts[channel_id] += 1

    def write_chunk(self) -> None:
        """Write the pending chunk and its message indexes (nothing if it has no message)."""
        if not self._chunk_records:
            return
        records = bytes(self._chunk)
        data = zstandard.compress(records) if self._compression == "zstd" else records
        chunk = _encoded(Chunk(
            compression=self._compression, data=data,
            message_start_time=self._chunk_start_ns, message_end_time=self._chunk_end_ns,
            uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records),
        ))
        chunk_start = self._size
        indexes = bytearray()
        offsets: dict[int, int] = {}
        for channel_id, entries in self._chunk_records.items():
            offsets[channel_id] = chunk_start + len(chunk) + len(indexes)
            indexes += _encoded(MessageIndex(channel_id=channel_id, records=entries))
        self._emit(chunk + bytes(indexes))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start_ns, message_end_time=self._chunk_end_ns,
            chunk_start_offset=chunk_start, chunk_length=len(chunk),
            message_index_offsets=offsets, message_index_length=len(indexes),
            compression=self._compression, compressed_size=len(data),
            uncompressed_size=len(records),
        ))
        self._chunk = bytearray()
        self._chunk_records = {}

    def finish(self) -> None:
        """Write the pending chunk, the data end, the summary and the footer."""
        self.write_chunk()
        self._emit(_encoded(DataEnd(data_section_crc=self._data_crc)))
        statistics = Statistics(
            message_count=self._message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0,
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_ns, message_end_time=self._end_ns,
            channel_message_counts=dict(self._channel_counts),
        )
        summary_start = self._size
        summary, offsets = bytearray(), bytearray()
        groups: list[tuple[int, list[Any]]] = [
            (Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [statistics]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        for opcode, records in groups:
            if not records:
                continue
            group_start = summary_start + len(summary)
            for record in records:
                summary += _encoded(record)
            offsets += _encoded(SummaryOffset(
                group_opcode=opcode, group_start=group_start,
                group_length=summary_start + len(summary) - group_start,
            ))
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        summary += _FOOTER_HEAD.pack(Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary += struct.pack("<I", zlib.crc32(summary)) + MCAP_MAGIC
        self._stream.write(bytes(summary))
        self._size += len(summary)


class BagWriter:
    """Writes one rosbag2 directory (MCAP storage, metadata version 9).

    Use as a context manager, ``with BagWriter(path) as bag: ...``, or call :meth:`open` and
    :meth:`close`. Thread-safe: callbacks of a multi-threaded executor may write concurrently.
    See the module docstring for splitting and for what survives a SIGKILL.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        chunk_interval_ns: int = DEFAULT_CHUNK_INTERVAL_NS,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: str = "none",
        max_bagfile_size: int = 0,
        max_bagfile_duration_s: float = 0.0,
        fsync: bool = False,
    ) -> None:
        """Prepare a writer (nothing is created before :meth:`open`).

        Args:
            path: the bag directory to create.
            overwrite: replace an existing bag directory at ``path``.
            chunk_interval_ns: bag-time span of a chunk before it is written out (>= 0; 0 writes
                every message out at once).
            chunk_size: bytes of messages in a chunk before it is written out (> 0).
            compression: chunk compression, ``none`` or ``zstd``.
            max_bagfile_size: start a new file once the current one has this many bytes
                (``ros2 bag record -b``); 0 = never, else >= :data:`MIN_SPLIT_SIZE`.
            max_bagfile_duration_s: start a new file for a message more than this many seconds
                (bag time) after the first message of the current file (``-d``); 0 = never.
            fsync: also ``fsync`` each written chunk (survives a power cut; slower).
        """
        if not isinstance(chunk_interval_ns, int) or chunk_interval_ns < 0:
            raise BagError(f"chunk_interval_ns must be an integer >= 0, not {chunk_interval_ns!r}")
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise BagError(f"chunk_size must be an integer > 0, not {chunk_size!r}")
        if compression not in COMPRESSIONS:
            raise BagError(f"compression {compression!r} is not one of: {', '.join(COMPRESSIONS)}")
        if not isinstance(max_bagfile_size, int) or not (
            max_bagfile_size == 0 or max_bagfile_size >= MIN_SPLIT_SIZE
        ):
            raise BagError(
                f"max_bagfile_size must be 0 (no split) or an integer >= {MIN_SPLIT_SIZE} bytes, "
                f"not {max_bagfile_size!r}"
            )
        if not max_bagfile_duration_s >= 0.0:  # also refuses NaN
            raise BagError(
                f"max_bagfile_duration_s must be >= 0 (0: no split), not {max_bagfile_duration_s!r}"
            )
        self._path = Path(path)
        self._overwrite = overwrite
        self._chunk_interval_ns = chunk_interval_ns
        self._chunk_size = chunk_size
        self._compression = compression
        self._max_size = max_bagfile_size
        self._max_duration_ns = round(max_bagfile_duration_s * 1e9)
        self._fsync = fsync
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._files: list[_File] = []
        self._stream: BinaryIO | None = None
        self._mcap: _McapFile | None = None
        self._failure: BagWriteError | None = None
        self._chunk_start_ns: int | None = None
        self._pending_bytes = 0
        self._pending_messages = 0

    # -- state --------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._path

    @property
    def is_open(self) -> bool:
        """Whether messages can be written (open and no I/O error so far)."""
        return self._mcap is not None and self._failure is None

    @property
    def failure(self) -> BagWriteError | None:
        """The I/O error that stopped the writer, if any."""
        return self._failure

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of the topics added so far."""
        with self._lock:
            return {name: topic.msgtype for name, topic in self._topics.items()}

    @property
    def message_counts(self) -> dict[str, int]:
        """Topic name -> number of messages accepted so far (pending ones included)."""
        with self._lock:
            return {name: topic.count for name, topic in self._topics.items()}


    # -- life cycle ---------------------------------------------------------------------------

    def open(self) -> BagWriter:
        """Create the bag directory and its first MCAP file; returns ``self``."""
        with self._lock:
            bag = self._path
            if self._mcap is not None:
                raise BagError(f"bag {bag} is already open")
            if bag.exists() or bag.is_symlink():
                if not self._overwrite:
                    raise BagError(f"{bag} exists already; choose another path or overwrite it")
                _remove_existing_bag(bag)
            try:
                bag.mkdir(parents=True)
            except OSError as exc:
                raise BagError(f"cannot create bag {bag}: {exc.strerror or exc}") from None
            self._topics.clear()
            self._files.clear()
            self._failure = None
            self._guarded(self._start_file)
            return self

    def close(self) -> None:
        """Write the MCAP summary and ``metadata.yaml``. Idempotent.

        After an I/O error nothing more is written (the file is only closed): the bag is left
        as a killed writer leaves it, for :func:`~rover_slip_loc.bags.recover.recover`."""
        with self._lock:
            if self._mcap is None:
                return
            if self._failure is not None:
                self._abandon()
                return
            self._guarded(self._finish_file)
            self._guarded(self._write_metadata_yaml)

    def __enter__(self) -> BagWriter:
        """Open (if not open yet) on entering the context."""
        if self._mcap is None:
            self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        """Close on leaving the context, also on an error: what was written is kept."""
        self.close()

    # -- topics and messages ------------------------------------------------------------------

    def add_topic(
        self,
        name: str,
        msgtype: str,
        offered_qos_profiles: QosProfiles | None = (),
        *,
        type_hash: str | None = None,
    ) -> None:
        """Declare a topic before writing to it.

        Args:
            name: topic name (a leading ``/`` is added if missing).
            msgtype: ROS 2 type, e.g. ``sensor_msgs/msg/JointState``; must be in the Jazzy store.
            offered_qos_profiles: the publishers' offered QoS, as rosbag2 records them (YAML
                string or list of dictionaries, see
                :func:`~rover_slip_loc.bags.qos.parse_qos_profiles`).
            type_hash: the publishers' ``RIHS01_...`` type hash, if known; a hash that differs
                from the Jazzy store's means another definition of the type and is refused.

        Adding a topic again with the same type is a no-op.
        """
        topic = absolute_topic(name)
        store = jazzy_typestore()
        if msgtype not in store.fielddefs:
            raise BagError(
                f"type {msgtype!r} of topic {topic} is not in the ROS 2 Jazzy type store "
                "(expected e.g. 'sensor_msgs/msg/JointState')"
            )
        qos_yaml = yaml.safe_dump(
            qos_profiles_as_dicts(parse_qos_profiles(offered_qos_profiles)), sort_keys=False
        )
        expected_hash = store.hash_rihs01(msgtype)
        if type_hash and type_hash not in {"INVALID", expected_hash}:
            raise BagError(
                f"topic {topic}: type hash {type_hash} of {msgtype} differs from the Jazzy "
                f"definition's {expected_hash}; the publisher uses another definition"
            )
        with self._lock:
            self._require_open()
            existing = self._topics.get(topic)
            if existing is not None:
                if existing.msgtype != msgtype:
                    raise BagError(
                        f"topic {topic} is already in bag {self._path} with type "
                        f"{existing.msgtype}, not {msgtype}"
                    )
                return
            entry = _Topic(topic, msgtype, qos_yaml, expected_hash)
            self._guarded(self._register, entry)
            self._topics[topic] = entry

    def write_raw(self, topic: str, timestamp_ns: int, cdr_bytes: bytes | memoryview) -> None:
        """Write one serialised (CDR) message of a declared topic at ``timestamp_ns``
        (the log time, and the publish time as rosbag2 has no other)."""
        if type(timestamp_ns) is not int or not 0 <= timestamp_ns < 2**63:  # bool is no int here
            raise BagError(f"timestamp_ns must be an integer in [0, 2**63), not {timestamp_ns!r}")
        with self._lock:
            entry = self._topics.get(topic)
            if entry is None or self._failure is not None or self._mcap is None:
                entry = self._topic(topic)  # the checks, with their errors
            try:
                self._write(entry, timestamp_ns, bytes(cdr_bytes))
            except OSError as exc:
                self._fail(exc)

    def write(self, topic: str, timestamp_ns: int, msg: object) -> None:
        """Serialise a rosbags message object of the topic's type and write it."""
        with self._lock:
            entry = self._topic(topic)
            msgtype = getattr(msg, "__msgtype__", None)
            if msgtype != entry.msgtype:
                raise BagError(
                    f"topic {entry.name} carries {entry.msgtype}, not {msgtype or type(msg)!r}"
                )
            self.write_raw(topic, timestamp_ns, jazzy_typestore().serialize_cdr(msg, msgtype))

    def flush(self) -> None:
        """Write the pending chunk out now (a no-op without pending messages or when closed)."""
        with self._lock:
            if self.is_open:
                self._guarded(self._write_out_chunk)

    # -- internals (called with the lock held) ------------------------------------------------

    def _require_open(self) -> _McapFile:
        if self._failure is not None:
            raise self._failure
        if self._mcap is None:
            raise BagError(f"bag {self._path} is not open")
        return self._mcap

    def _topic(self, topic: str) -> _Topic:
        name = absolute_topic(topic)
        self._require_open()
        entry = self._topics.get(name)
        if entry is None:
            raise UnknownTopicError(
                f"topic {name} was not added to bag {self._path}; "
                f"known: {', '.join(sorted(self._topics)) or 'none'}"
            )
        return entry

    def _guarded(self, action: Any, *args: Any) -> None:
        """Run ``action``; an ``OSError`` becomes the writer's :class:`BagWriteError`."""
        try:
            action(*args)
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        """Record the I/O error, close the file without writing more, raise the error."""
        self._failure = self._write_error(exc)
        self._abandon()
        raise self._failure from None

    def _write_error(self, exc: OSError) -> BagWriteError:
        what = errno.errorcode.get(exc.errno or 0, "EIO")
        file = self._files[-1].path if self._files else self._path
        on_disk = sum(f.path.stat().st_size for f in self._files if f.path.exists())
        pending = self._pending_messages
        written = sum(t.count for t in self._topics.values()) - pending
        reason = f"{exc.strerror or exc} ({what})"
        return BagWriteError(
            f"cannot write bag {self._path}: {reason} writing {file}; {on_disk} bytes with "
            f"{written} messages are on disk, {pending} pending messages are lost; repair it "
            f"with `python -m rover_slip_loc.bags recover {self._path}`",
            {
                "bag": str(self._path), "file": str(file), "error": reason,
                "bytes_on_disk": str(on_disk), "messages_on_disk": str(written),
                "messages_lost": str(pending),
            },
        )

    def _abandon(self) -> None:
        """Close the file without writing anything more (after an I/O error)."""
        stream, self._stream, self._mcap = self._stream, None, None
        if stream is not None:
            try:
                stream.close()
            except OSError:
                pass  # what the buffer held is lost, as the error message says

    def _start_file(self) -> None:
        path = self._path / mcap_file_name(self._path, len(self._files))
        self._files.append(_File(path))
        self._stream = path.open("xb")
        self._mcap = _McapFile(self._stream, COMPRESSIONS[self._compression])
        self._mcap.start(profile=MCAP_PROFILE, library=MCAP_LIBRARY)
        for entry in self._topics.values():
            self._register(entry, sync=False)
        self._sync()  # the header and the definitions: even an empty killed bag has its topics

    def _register(self, entry: _Topic, *, sync: bool = True) -> None:
        """Write the topic's schema, channel and ``rover_slip_loc.channel`` records to the data
        section (outside any chunk) and, with ``sync``, out to the operating system."""
        assert self._mcap is not None
        definition, _ = jazzy_typestore().generate_msgdef(entry.msgtype, ros_version=2)
        schema_id = self._mcap.add_schema(entry.msgtype, SCHEMA_ENCODING, definition.encode())
        metadata = {"offered_qos_profiles": entry.qos_yaml, "topic_type_hash": entry.type_hash}
        entry.channel_id = self._mcap.add_channel(
            entry.name, MESSAGE_ENCODING, schema_id, metadata
        )
        self._mcap.add_metadata(
            CHANNEL_METADATA_NAME,
            {"channel_id": str(entry.channel_id), "topic": entry.name, "type": entry.msgtype,
             **metadata},
        )
        if sync:
            self._sync()

    def _write(self, entry: _Topic, timestamp_ns: int, data: bytes) -> None:
        """Write one message and apply the split and chunk policies of the module docstring."""
        file = self._files[-1]
        if (self._max_size or self._max_duration_ns) and self._should_split(file, timestamp_ns):
            self._finish_file()
            self._start_file()
            file = self._files[-1]
        elif self._chunk_start_ns is not None and (
            abs(timestamp_ns - self._chunk_start_ns) >= self._chunk_interval_ns
        ):
            self._write_out_chunk()
        self._mcap.add_message(entry.channel_id, timestamp_ns, data, timestamp_ns)  # type: ignore[union-attr]
        entry.count += 1
        self._pending_messages += 1
        file.count += 1
        if file.start_ns is None or timestamp_ns < file.start_ns:
            file.start_ns = timestamp_ns
        if file.end_ns is None or timestamp_ns > file.end_ns:
            file.end_ns = timestamp_ns
        self._pending_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._chunk_interval_ns == 0 or self._pending_bytes >= self._chunk_size:
            self._write_out_chunk()
        elif self._chunk_start_ns is None:
            self._chunk_start_ns = timestamp_ns

    def _should_split(self, file: _File, timestamp_ns: int) -> bool:
        assert self._mcap is not None
        return file.start_ns is not None and bool(
            (self._max_size and self._mcap.size >= self._max_size)
            or (self._max_duration_ns and timestamp_ns - file.start_ns > self._max_duration_ns)
        )

    def _write_out_chunk(self) -> None:
        if self._pending_messages:
            assert self._mcap is not None
            self._mcap.write_chunk()  # the chunk and its message indexes
            self._sync()  # out to the operating system
            self._pending_messages = 0
            self._pending_bytes = 0
        self._chunk_start_ns = None

    def _sync(self) -> None:
        assert self._stream is not None
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())

    def _finish_file(self) -> None:
        """Write the pending chunk, the ``rosbag2`` metadata record and the summary; close."""
        assert self._mcap is not None and self._stream is not None
        self._write_out_chunk()
        self._mcap.add_metadata(
            ROSBAG2_METADATA_NAME, {"serialized_metadata": yaml.safe_dump(self._metadata())}
        )
        self._mcap.finish()
        self._sync()
        stream, self._stream, self._mcap = self._stream, None, None
        stream.close()

    def _write_metadata_yaml(self) -> None:
        """``metadata.yaml``, written to a temporary file first so that it is whole or absent."""
        target = self._path / METADATA_FILE
        temporary = target.with_suffix(".yaml.part")
        temporary.write_text(
            yaml.safe_dump({"rosbag2_bagfile_information": self._metadata()}, sort_keys=False)
        )
        os.replace(temporary, target)

    def _metadata(self) -> dict[str, Any]:
        """The bag's metadata in rosbag2's version 9 layout (see docs/bags.md)."""
        starts = [f.start_ns for f in self._files if f.start_ns is not None]
        ends = [f.end_ns for f in self._files if f.end_ns is not None]
        start = min(starts) if starts else 0
        return {
            "version": METADATA_VERSION,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": max(ends) - start if ends else 0},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(t.count for t in self._topics.values()),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": MESSAGE_ENCODING,
                        "offered_qos_profiles": yaml.safe_load(t.qos_yaml) or [],
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path.name for f in self._files],
            "files": [_file_metadata(f) for f in self._files],
            "custom_data": {},
            "ros_distro": ROS_DISTRO,
        }


def _file_metadata(file: _File) -> Mapping[str, Any]:
    start = file.start_ns or 0
    return {
        "path": file.path.name,
        "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": (file.end_ns or 0) - start},
        "message_count": file.count,
    }
