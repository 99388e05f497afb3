"""rosbag2 directories in MCAP storage: writing, reading and repair after a crash.

Pure Python (``rosbags`` and ``mcap``; no rclpy, no rosbag2_py), so that bags can be written
and analysed without a ROS installation, yet are read by Jazzy's ``ros2 bag``:

* storage ``mcap``, ``metadata.yaml`` version :data:`METADATA_VERSION` (9, Jazzy's own: the
  ``offered_qos_profiles`` of each topic are a YAML list of dictionaries);
* messages are CDR bytes, types and definitions come from the rosbags ROS 2 Jazzy type store
  (:func:`jazzy_typestore`).

Durability policy (what survives a SIGKILL)
-------------------------------------------
The MCAP file is only indexed and summarised, and ``metadata.yaml`` only written, when the
writer is closed. Until then messages go into *chunks*; a chunk is written out and flushed to
the operating system (so that it survives the death of the process, not a power cut unless
``fsync=True``) when

* a message arrives whose timestamp is ``chunk_interval_ns`` (default 1 s) or more away from
  the first message of the pending chunk -- with the rover's 60 s sensor cadence every epoch
  gets its own chunk, and the next epoch closes the previous one;
* :meth:`BagWriter.flush` is called (the ``bag_recorder`` node does so on a wall-clock timer);
* the pending chunk exceeds 1 MiB (rosbags' own limit).

So a killed writer loses at most the messages of the pending chunk: the last sensor epoch,
or what arrived since the last :meth:`BagWriter.flush`. Topics that never had a message
flushed are lost too. A killed bag has no ``metadata.yaml`` and an MCAP file without summary;
:func:`recover` rewrites it into a complete bag from the chunks that reached the file
(read with the ``mcap`` library's sequential, non-seeking stream reader).
"""
from __future__ import annotations

import argparse
import os
import shutil
import struct
import sys
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from rover_slip_loc.errors import BagError, BagIncompleteError, UnknownTopicError

METADATA_VERSION = 9
"""rosbag2 metadata version written (the one of ROS 2 Jazzy's rosbag2)."""
STORAGE_IDENTIFIER = "mcap"
METADATA_FILE = "metadata.yaml"
DEFAULT_CHUNK_INTERVAL_NS = 1_000_000_000
"""Bag-time span after which the pending chunk is written out (see the module docstring)."""

QosProfiles = str | Sequence[Mapping[str, Any]]
"""Offered QoS profiles as rosbag2 stores them: a YAML string (metadata <= 8) or a list of
dictionaries (metadata 9) with the keys of :data:`QOS_KEYS`."""

QOS_KEYS = (
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
)
_QOS_ENUMS: dict[str, type[QosHistory | QosReliability | QosDurability | QosLiveliness]] = {
    "history": QosHistory,
    "reliability": QosReliability,
    "durability": QosDurability,
    "liveliness": QosLiveliness,
}
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """The rosbags type store of ROS 2 Jazzy (message definitions and type hashes)."""
    return get_typestore(Stores.ROS2_JAZZY)


def absolute_topic(name: str) -> str:
    """``name`` with a leading slash, as rosbag2 stores topic names."""
    if not isinstance(name, str) or not name.strip("/"):
        raise BagError(f"invalid topic name {name!r}")
    return name if name.startswith("/") else f"/{name}"


# --------------------------------------------------------------------------------------------
# QoS profiles
# --------------------------------------------------------------------------------------------


def _enum_value(key: str, value: Any) -> Any:
    enum = _QOS_ENUMS[key]
    try:
        if isinstance(value, bool):
            raise KeyError(value)
        if isinstance(value, int):
            return enum(value)
        return enum.__members__[str(value).upper()]
    except (KeyError, ValueError):
        allowed = ", ".join(name.lower() for name in enum.__members__)
        raise BagError(f"QoS {key} {value!r} is not one of: {allowed}") from None


def _duration_value(key: str, value: Any) -> QosTime:
    if not isinstance(value, Mapping):
        raise BagError(f"QoS {key} must be a mapping with sec and nsec, not {value!r}")
    sec, nsec = value.get("sec", 0), value.get("nsec", 0)
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (sec, nsec)):
        raise BagError(f"QoS {key} must have non-negative integer sec and nsec, not {value!r}")
    return QosTime(sec, nsec)


def parse_qos_profiles(profiles: QosProfiles | None) -> list[Qos]:
    """Offered QoS profiles in rosbag2 metadata form -> rosbags :class:`Qos` tuples.

    Accepts the YAML string of metadata version <= 8 or the list of dictionaries of version 9,
    with enum values given as names (``reliable``, ``keep_last``, ...) or as the rmw integers.
    Missing keys take rmw's ``system_default`` / zero values.
    """
    if profiles is None:
        return []
    if isinstance(profiles, str):
        if not profiles.strip():
            return []
        try:
            loaded = yaml.safe_load(profiles)
        except yaml.YAMLError as exc:
            raise BagError(f"offered_qos_profiles is not valid YAML: {exc}") from None
        profiles = loaded if loaded is not None else []
    if not isinstance(profiles, Sequence) or isinstance(profiles, str | bytes):
        raise BagError(f"offered_qos_profiles must be a list of mappings, not {profiles!r}")
    parsed = []
    for profile in profiles:
        if not isinstance(profile, Mapping):
            raise BagError(f"an offered QoS profile must be a mapping, not {profile!r}")
        unknown = set(profile) - set(QOS_KEYS)
        if unknown:
            raise BagError(f"unknown QoS keys {sorted(unknown)}; allowed: {', '.join(QOS_KEYS)}")
        depth = profile.get("depth", 0)
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
            raise BagError(f"QoS depth must be a non-negative integer, not {depth!r}")
        avoid = profile.get("avoid_ros_namespace_conventions", False)
        if not isinstance(avoid, bool):
            raise BagError(f"QoS avoid_ros_namespace_conventions must be a bool, not {avoid!r}")
        enums = {key: _enum_value(key, profile.get(key, 0)) for key in _QOS_ENUMS}
        times = {key: _duration_value(key, profile.get(key, {})) for key in _QOS_DURATIONS}
        parsed.append(Qos(depth=depth, avoid_ros_namespace_conventions=avoid, **enums, **times))
    return parsed


def qos_profiles_as_dicts(profiles: Iterable[Qos]) -> list[dict[str, Any]]:
    """rosbags :class:`Qos` tuples -> the list of dictionaries of metadata version 9."""
    return [{key: _qos_value(qos, key) for key in QOS_KEYS} for qos in profiles]


def _qos_value(qos: Qos, key: str) -> Any:
    value = getattr(qos, key)
    if key in _QOS_ENUMS:
        return value.name.lower()
    if key in _QOS_DURATIONS:
        return {"sec": value.sec, "nsec": value.nsec}
    return value


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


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


class BagWriter:
    """Writes one rosbag2 directory (MCAP storage, metadata version 9).

    Use as a context manager, ``with BagWriter(path) as bag: ...``, or call :meth:`open` and
    :meth:`close`. Thread-safe: callbacks of a multi-threaded executor may write concurrently.
    See the module docstring for what survives a SIGKILL (``chunk_interval_ns``, :meth:`flush`).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        chunk_interval_ns: int = DEFAULT_CHUNK_INTERVAL_NS,
        fsync: bool = False,
    ) -> None:
        """Prepare a writer (nothing is created before :meth:`open`).

        Args:
            path: the bag directory to create.
            overwrite: replace an existing bag directory at ``path``.
            chunk_interval_ns: bag-time span of a chunk before it is written out (>= 0; 0 writes
                every message out at once).
            fsync: also ``fsync`` each written chunk (survives a power cut; slower).
        """
        if not isinstance(chunk_interval_ns, int) or chunk_interval_ns < 0:
            raise BagError(f"chunk_interval_ns must be an integer >= 0, not {chunk_interval_ns!r}")
        self._path = Path(path)
        self._overwrite = overwrite
        self._chunk_interval_ns = chunk_interval_ns
        self._fsync = fsync
        self._lock = threading.RLock()
        self._writer: Writer | None = None
        self._connections: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        self._chunk_start_ns: int | None = None

    # -- state --------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._path

    @property
    def is_open(self) -> bool:
        """Whether messages can be written."""
        return self._writer is not None

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of the topics added so far."""
        with self._lock:
            return {name: conn.msgtype for name, conn in self._connections.items()}

    @property
    def message_counts(self) -> dict[str, int]:
        """Topic name -> number of messages written so far."""
        with self._lock:
            return dict(self._counts)

    # -- life cycle ---------------------------------------------------------------------------

    def open(self) -> BagWriter:
        """Create the bag directory and its MCAP file; returns ``self``."""
        with self._lock:
            bag = self._path
            if self._writer is not None:
                raise BagError(f"bag {bag} is already open")
            if bag.exists() or bag.is_symlink():
                if not self._overwrite:
                    raise BagError(f"{bag} exists already; choose another path or overwrite it")
                _remove_existing_bag(bag)
            bag.parent.mkdir(parents=True, exist_ok=True)
            writer = Writer(bag, version=METADATA_VERSION, storage_plugin=StoragePlugin.MCAP)
            try:
                writer.open()
            except (WriterError, OSError) as exc:
                raise BagError(f"cannot create bag {bag}: {exc}") from exc
            if not all(hasattr(writer.storage, a) for a in ("close_chunk", "chunk", "bio")):
                writer.abort()
                raise BagError(
                    "this rosbags version's MCAP writer cannot write chunks out early; "
                    "pin rosbags as requirements.txt does"
                )
            self._writer = writer
            self._connections.clear()
            self._counts.clear()
            self._chunk_start_ns = None
            self._flush_file()  # the MCAP header: even an empty killed bag is recognisable
            return self

    def close(self) -> None:
        """Write the MCAP summary and ``metadata.yaml``. Idempotent."""
        with self._lock:
            writer, self._writer = self._writer, None
            if writer is None:
                return
            try:
                writer.close()
            except BaseException as exc:
                writer.abort()
                raise BagError(f"cannot close bag {self._path}: {exc}") from exc

    def __enter__(self) -> BagWriter:
        """Open (if not open yet) on entering the context."""
        if not self.is_open:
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
                string or list of dictionaries, see :func:`parse_qos_profiles`).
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
        qos = parse_qos_profiles(offered_qos_profiles)
        expected_hash = store.hash_rihs01(msgtype)
        if type_hash and type_hash not in {"INVALID", expected_hash}:
            raise BagError(
                f"topic {topic}: type hash {type_hash} of {msgtype} differs from the Jazzy "
                f"definition's {expected_hash}; the publisher uses another definition"
            )
        with self._lock:
            writer = self._require_open()
            existing = self._connections.get(topic)
            if existing is not None:
                if existing.msgtype != msgtype:
                    raise BagError(
                        f"topic {topic} is already in bag {self._path} with type "
                        f"{existing.msgtype}, not {msgtype}"
                    )
                return
            try:
                self._connections[topic] = writer.add_connection(
                    topic, msgtype, typestore=store, offered_qos_profiles=qos
                )
            except WriterError as exc:
                raise BagError(f"cannot add topic {topic} to bag {self._path}: {exc}") from exc
            self._counts[topic] = 0

    def write_raw(self, topic: str, timestamp_ns: int, cdr_bytes: bytes | memoryview) -> None:
        """Write one serialised (CDR) message of a declared topic at ``timestamp_ns``."""
        _check_timestamp(timestamp_ns)
        with self._lock:
            self._write(self._connection(topic), timestamp_ns, bytes(cdr_bytes))

    def write(self, topic: str, timestamp_ns: int, msg: object) -> None:
        """Serialise a rosbags message object of the topic's type and write it."""
        with self._lock:
            connection = self._connection(topic)
            msgtype = getattr(msg, "__msgtype__", None)
            if msgtype != connection.msgtype:
                raise BagError(
                    f"topic {connection.topic} carries {connection.msgtype}, "
                    f"not {msgtype or type(msg)!r}"
                )
            data = jazzy_typestore().serialize_cdr(msg, msgtype)
            _check_timestamp(timestamp_ns)
            self._write(connection, timestamp_ns, bytes(data))

    def flush(self) -> None:
        """Write the pending chunk out now (a no-op without pending messages or when closed)."""
        with self._lock:
            if self._writer is not None:
                self._write_out_chunk()

    # -- internals (called with the lock held) ------------------------------------------------

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise BagError(f"bag {self._path} is not open")
        return self._writer

    def _connection(self, topic: str) -> Any:
        name = absolute_topic(topic)
        self._require_open()
        connection = self._connections.get(name)
        if connection is None:
            raise UnknownTopicError(
                f"topic {name} was not added to bag {self._path}; "
                f"known: {', '.join(sorted(self._connections)) or 'none'}"
            )
        return connection

    def _write(self, connection: Any, timestamp_ns: int, data: bytes) -> None:
        """Write one message and apply the chunk policy of the module docstring."""
        if self._chunk_start_ns is not None and (
            abs(timestamp_ns - self._chunk_start_ns) >= self._chunk_interval_ns
        ):
            self._write_out_chunk()
        self._require_open().write(connection, timestamp_ns, data)
        self._counts[connection.topic] += 1
        if not self._pending_messages():  # rosbags wrote the chunk out on its size limit
            self._chunk_start_ns = None
            self._flush_file()
        elif self._chunk_interval_ns == 0:
            self._write_out_chunk()
        elif self._chunk_start_ns is None:
            self._chunk_start_ns = timestamp_ns

    def _pending_messages(self) -> bool:
        return bool(self._require_open().storage.chunk.msgs)  # type: ignore[union-attr]

    def _write_out_chunk(self) -> None:
        if self._pending_messages():
            self._require_open().storage.close_chunk()  # type: ignore[union-attr]
            self._flush_file()
        self._chunk_start_ns = None

    def _flush_file(self) -> None:
        bio = self._require_open().storage.bio  # type: ignore[union-attr]
        bio.flush()
        if self._fsync:
            os.fsync(bio.fileno())


def _check_timestamp(timestamp_ns: Any) -> None:
    if not isinstance(timestamp_ns, int) or isinstance(timestamp_ns, bool) or not (
        0 <= timestamp_ns < 2**63
    ):
        raise BagError(f"timestamp_ns must be an integer in [0, 2**63), not {timestamp_ns!r}")


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag, as ``metadata.yaml`` describes it."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    """The publishers' offered QoS, in metadata version 9 form (see :data:`QOS_KEYS`)."""


def _mcap_files(path: Path) -> list[Path]:
    return sorted(path.glob("*.mcap"))


def _open_reader(path: str | os.PathLike[str]) -> Reader:
    bag = Path(path)
    if not bag.is_dir():
        raise BagError(f"{bag} is not a rosbag2 directory (no such directory)")
    if not (bag / METADATA_FILE).is_file():
        if _mcap_files(bag):
            raise BagIncompleteError(
                f"{bag} has an MCAP file but no {METADATA_FILE}: its writer was not closed "
                "(killed?); repair it with rover_slip_loc.bag.recover() or "
                f"`python -m rover_slip_loc.bag recover {bag}`"
            )
        raise BagError(f"{bag} is not a rosbag2 directory (no {METADATA_FILE})")
    reader = Reader(bag)
    try:
        reader.open()
    except ReaderError as exc:
        hint = (
            "; if its writer was killed, repair it with rover_slip_loc.bag.recover()"
            if "magic" in str(exc).lower() or "footer" in str(exc).lower()
            else ""
        )
        raise BagIncompleteError(f"cannot read bag {bag}: {exc}{hint}") from exc
    except (OSError, KeyError, ValueError) as exc:
        raise BagError(f"cannot read bag {bag}: {exc}") from exc
    return reader


def topic_infos(path: str | os.PathLike[str]) -> dict[str, TopicInfo]:
    """Topic name -> :class:`TopicInfo` of every topic in the bag at ``path``."""
    reader = _open_reader(path)
    try:
        infos: dict[str, TopicInfo] = {}
        for connection in reader.connections:
            previous = infos.get(connection.topic)
            count = connection.msgcount + (previous.message_count if previous else 0)
            infos[connection.topic] = TopicInfo(
                name=connection.topic,
                msgtype=connection.msgtype,
                message_count=count,
                offered_qos_profiles=qos_profiles_as_dicts(
                    connection.ext.offered_qos_profiles  # type: ignore[union-attr]
                ),
            )
        return infos
    finally:
        reader.close()


def message_counts(path: str | os.PathLike[str]) -> dict[str, int]:
    """Topic name -> number of messages, from the bag's ``metadata.yaml``."""
    return {name: info.message_count for name, info in topic_infos(path).items()}


def select_topics(
    bag: str | os.PathLike[str], available: Iterable[str], topics: Iterable[str] | None
) -> list[str]:
    """The topics of ``available`` (a bag's topic names) that ``topics`` asks for, in the order
    of ``available``; all of them if ``topics`` is ``None``. Names may lack the leading ``/``;
    one that the bag does not have raises :class:`~rover_slip_loc.errors.UnknownTopicError`."""
    available = list(available)
    if topics is None:
        return available
    wanted = {absolute_topic(name) for name in ([topics] if isinstance(topics, str) else topics)}
    missing = wanted.difference(available)
    if missing:
        raise UnknownTopicError(
            f"bag {bag} has no topic {', '.join(sorted(missing))}; "
            f"it has: {', '.join(sorted(available)) or 'none'}"
        )
    return [name for name in available if name in wanted]


def _plan_reading(
    path: str | os.PathLike[str], topics: Iterable[str] | None, *, known_types: bool = False
) -> tuple[Path, dict[str, str], set[str]]:
    """Open the bag once to check it: ``(bag, topic -> type of every topic, wanted topics)``.

    Raises for a path that is not a readable bag, for ``topics`` the bag does not have and,
    with ``known_types``, for types that are not in the Jazzy type store."""
    bag = Path(path)
    reader = _open_reader(bag)
    try:
        types = {connection.topic: connection.msgtype for connection in reader.connections}
    finally:
        reader.close()
    if known_types:
        store = jazzy_typestore()
        unknown = sorted(f"{n} ({t})" for n, t in types.items() if t not in store.fielddefs)
        if unknown:
            raise BagError(f"bag {bag}: types not in the Jazzy type store: {', '.join(unknown)}")
    return bag, types, set(select_topics(bag, types, topics))


def read_raw_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, bytes]]:
    """Yield ``(topic, timestamp_ns, cdr_bytes)`` in bag (timestamp, then file) order.

    ``topics`` restricts the topics (names with or without the leading ``/``); a topic that the
    bag does not have raises :class:`~rover_slip_loc.errors.UnknownTopicError` at once, as does
    a path that is not a readable bag. The bag file is open only while iterating.
    """
    bag, _, wanted = _plan_reading(path, topics)
    return _iterate_raw(bag, wanted)


def _iterate_raw(bag: Path, wanted: set[str]) -> Iterator[tuple[str, int, bytes]]:
    if not wanted:
        return
    reader = _open_reader(bag)
    try:
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, timestamp, data in reader.messages(connections=connections):
            yield connection.topic, timestamp, bytes(data)
    except ReaderError as exc:
        raise BagError(f"cannot read messages of bag {bag}: {exc}") from exc
    finally:
        reader.close()


def read_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, object]]:
    """Yield ``(topic, timestamp_ns, message)``, deserialised with the Jazzy type store; as
    :func:`read_raw_messages`, and any topic of a type the store lacks raises at once."""
    bag, types, wanted = _plan_reading(path, topics, known_types=True)
    store = jazzy_typestore()
    return (
        (topic, stamp, store.deserialize_cdr(data, types[topic]))
        for topic, stamp, data in _iterate_raw(bag, wanted)
    )


# --------------------------------------------------------------------------------------------
# Recovery of a killed bag
# --------------------------------------------------------------------------------------------


def is_complete(path: str | os.PathLike[str]) -> bool:
    """Whether the bag at ``path`` has its ``metadata.yaml`` and a readable MCAP summary."""
    try:
        _open_reader(path).close()
    except BagError:
        return False
    return True


def _stream_records(mcap_file: Path) -> Iterator[Schema | Channel | Message]:
    """Schemas, channels and messages of an MCAP file, read sequentially up to its last whole
    chunk or record (a truncated tail, as a killed writer leaves it, ends the stream)."""
    with mcap_file.open("rb") as stream:
        reader = StreamReader(stream, record_size_limit=None)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (EndOfFile, struct.error, ValueError):
                return  # the writer died while writing this record
            except InvalidMagic as exc:
                if mcap_file.stat().st_size == 0:
                    return
                raise BagError(f"{mcap_file} is not an MCAP file: {exc}") from exc
            if isinstance(record, Schema | Channel | Message):
                yield record


def _rewrite(source: Path, bag: Path) -> dict[str, int]:
    """Write the readable content of the MCAP file ``source`` into a new bag at ``bag``."""
    schemas: dict[int, Schema] = {}
    topics_by_channel: dict[int, str] = {}
    with BagWriter(bag) as writer:
        for record in _stream_records(source):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                schema = schemas.get(record.schema_id)
                if schema is None:
                    raise BagError(f"{source}: channel {record.topic} refers to a missing schema")
                qos = record.metadata.get("offered_qos_profiles", "")
                writer.add_topic(record.topic, schema.name, qos)
                topics_by_channel[record.id] = absolute_topic(record.topic)
            else:
                topic = topics_by_channel.get(record.channel_id)
                if topic is None:
                    raise BagError(f"{source}: a message refers to an unknown channel")
                writer.write_raw(topic, record.log_time, record.data)
        return writer.message_counts


def recover(path: str | os.PathLike[str], *, keep_original: bool = False) -> dict[str, int]:
    """Repair a bag whose writer was killed; returns topic -> message count of the result.

    The messages of every chunk that reached the MCAP file are rewritten, in file order, into a
    complete bag at the same path (summary, index and ``metadata.yaml`` with the true message
    counts). A bag that is already complete is left alone. The damaged directory is deleted
    afterwards unless ``keep_original``, in which case it is kept beside the bag as
    ``.<name>.damaged``.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise BagError(f"{bag} is not a rosbag2 directory (no such directory)")
    if is_complete(bag):
        return message_counts(bag)
    files = _mcap_files(bag)
    if len(files) != 1:
        raise BagError(f"{bag} must hold exactly one .mcap file to recover, not {len(files)}")
    damaged = bag.with_name(f".{bag.name}.damaged")
    if damaged.exists():
        raise BagError(f"{damaged} exists (an earlier recovery?); move it away first")
    bag.rename(damaged)
    try:
        counts = _rewrite(damaged / files[0].name, bag)
    except (BagError, McapError, OSError) as exc:
        shutil.rmtree(bag, ignore_errors=True)
        damaged.rename(bag)
        raise BagError(f"cannot recover bag {bag}: {exc}") from exc
    if not keep_original:
        shutil.rmtree(damaged)
    return counts


# --------------------------------------------------------------------------------------------
# Command line: python -m rover_slip_loc.bag {info,recover} PATH
# --------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    """``info`` lists a bag's topics; ``recover`` repairs a bag whose writer was killed."""
    parser = argparse.ArgumentParser(prog="python -m rover_slip_loc.bag", description=main.__doc__)
    parser.add_argument("command", choices=("info", "recover"))
    parser.add_argument("path", type=Path, help="bag directory")
    options = parser.parse_args(argv)
    try:
        if options.command == "recover":
            counts = recover(options.path)
            print(f"{options.path}: {sum(counts.values())} messages recovered")
        infos = topic_infos(options.path)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for info in infos.values():
        print(f"{info.name}  {info.msgtype}  {info.message_count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
