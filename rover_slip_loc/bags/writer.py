"""Writing rosbag2 directories in MCAP storage.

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

import os
import shutil
import threading
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rover_slip_loc.bags.qos import (
    DEFAULT_CHUNK_INTERVAL_NS,
    METADATA_FILE,
    METADATA_VERSION,
    QosProfiles,
    absolute_topic,
    jazzy_typestore,
    parse_qos_profiles,
)
from rover_slip_loc.errors import BagError, UnknownTopicError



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


