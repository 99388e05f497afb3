"""Reading rosbag2 directories in MCAP storage: topics, counts, raw CDR and deserialised messages.

Reading is rosbags' (split bags included); it checks every chunk's CRC. Damage found while
opening or reading -- a CRC mismatch, a record that does not parse -- raises
:class:`~rover_slip_loc.errors.BagCorruptError` naming the bag and the way to repair it, a bag
whose writer was killed :class:`~rover_slip_loc.errors.BagIncompleteError`; nothing else
escapes from a damaged file.
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
import struct
import zlib
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from rosbags.rosbag2 import Reader, ReaderError
from rover_slip_loc.bags.qos import (
    METADATA_FILE,
    absolute_topic,
    jazzy_typestore,
    qos_profiles_as_dicts,
)
from rover_slip_loc.errors import BagCorruptError, BagError, BagIncompleteError, UnknownTopicError



@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag, as ``metadata.yaml`` describes it."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    """The publishers' offered QoS, in metadata version 9 form (see :data:`QOS_KEYS`)."""


_DAMAGE = Exception
"""What reading damaged bytes may raise. rosbags reports a CRC mismatch as ReaderError, but
other damage surfaces as its decompressors' own errors (backports.zstd's ZstdError, lz4's
RuntimeError), as struct/index errors, or as MemoryError/OSError from a damaged size or
offset (seen in a campaign of bit flips on zstd bags): at this boundary every one of them
means a damaged file."""


MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD = 9 + 8 + 8 + 4  # opcode, length; summary start, summary offset start, CRC


def summary_section(
    read: Callable[[int, int], bytes], size: int, *, require_crc: bool = False
) -> tuple[int, int] | str:
    """The byte range (start, end) of an MCAP file's summary section, checked against the CRC
    in its footer; or why it cannot be trusted. ``read(offset, length)`` reads the file of
    ``size`` bytes. A summary written without CRC (0) is returned unchecked unless
    ``require_crc``; (0, 0) means the file has no summary."""
    footer = size - len(MCAP_MAGIC) - _FOOTER_RECORD
    if footer < len(MCAP_MAGIC) or read(size - len(MCAP_MAGIC), len(MCAP_MAGIC)) != MCAP_MAGIC:
        return "no footer (the file ends without the closing magic)"
    record = read(footer, _FOOTER_RECORD)
    if record[0] != Opcode.FOOTER:
        return "no footer record before the closing magic"
    start, _, crc = struct.unpack_from("<QQI", record, 9)
    covered_from = start or footer  # no summary: the CRC covers the footer's fields only
    if not len(MCAP_MAGIC) <= covered_from <= footer:
        return f"summary start {start} outside the file"
    if not crc and require_crc:
        return "summary written without CRC"
    if crc and zlib.crc32(read(covered_from, footer + _FOOTER_RECORD - 4 - covered_from)) != crc:
        return "summary CRC mismatch"
    return (start, footer) if start else (0, 0)


def _check_summaries(bag: Path) -> None:
    """Raise BagCorruptError if an MCAP file's summary (the index rosbags reads by) is damaged."""
    for file in mcap_files(bag):
        with file.open("rb") as stream:

            def read(offset: int, length: int) -> bytes:
                stream.seek(offset)
                return stream.read(length)

            found = summary_section(read, file.stat().st_size)
        if isinstance(found, str):
            raise BagCorruptError(f"bag {bag} is damaged: {file.name}: {found}; {_repair_hint(bag)}")


def mcap_files(path: Path) -> list[Path]:
    """The MCAP files of a bag directory, by name."""
    return sorted(path.glob("*.mcap"))


def _repair_hint(bag: Path) -> str:
    return f"repair it into a new bag with `python -m rover_slip_loc.bags recover {bag}`"


def open_reader(path: str | os.PathLike[str]) -> Reader:
    bag = Path(path)
    if not bag.is_dir():
        raise BagError(f"{bag} is not a rosbag2 directory (no such directory)")
    if not (bag / METADATA_FILE).is_file():
        if mcap_files(bag):
            raise BagIncompleteError(
                f"{bag} has an MCAP file but no {METADATA_FILE}: its writer was not closed "
                "(killed?); repair it with rover_slip_loc.bags.recover() or "
                f"`python -m rover_slip_loc.bags recover {bag}`"
            )
        raise BagError(f"{bag} is not a rosbag2 directory (no {METADATA_FILE})")
    reader = Reader(bag)
    try:
        reader.open()
    except ReaderError as exc:
        if "magic" in str(exc).lower() or "footer" in str(exc).lower():
            raise BagIncompleteError(
                f"cannot read bag {bag}: {exc} (its writer was killed?); {_repair_hint(bag)}"
            ) from None
        raise BagCorruptError(f"bag {bag} is damaged: {exc}; {_repair_hint(bag)}") from None
    except (FileNotFoundError, PermissionError) as exc:
        raise BagError(f"cannot read bag {bag}: {exc}") from None
    except _DAMAGE as exc:
        raise BagCorruptError(
            f"bag {bag} is damaged: {type(exc).__name__}: {exc}; {_repair_hint(bag)}"
        ) from None
    try:
        _check_summaries(bag)
    except BagError:
        reader.close()
        raise
    return reader


def topic_infos(path: str | os.PathLike[str]) -> dict[str, TopicInfo]:
    """Topic name -> :class:`TopicInfo` of every topic in the bag at ``path``."""
    reader = open_reader(path)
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
    reader = open_reader(bag)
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
    reader = open_reader(bag)
    try:
        connections = [c for c in reader.connections if c.topic in wanted]
        expected = Counter[str]()
        for connection in connections:
            expected[connection.topic] += connection.msgcount
        read = Counter[str]()
        for connection, timestamp, data in reader.messages(connections=connections):
            read[connection.topic] += 1
            yield connection.topic, timestamp, bytes(data)
    except _DAMAGE as exc:
        raise BagCorruptError(
            f"bag {bag} is damaged: {type(exc).__name__}: {exc}; {_repair_hint(bag)}"
        ) from None
    finally:
        reader.close()
    if read != expected:  # what the indexes led to is not what metadata.yaml counts
        short = ", ".join(f"{t}: {read[t]} of {n}" for t, n in sorted(expected.items()) if read[t] != n)
        raise BagCorruptError(f"bag {bag} is damaged: read {short} messages; {_repair_hint(bag)}")


def read_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, object]]:
    """Yield ``(topic, timestamp_ns, message)``, deserialised with the Jazzy type store; as
    :func:`read_raw_messages`, and any topic of a type the store lacks raises at once."""
    bag, types, wanted = _plan_reading(path, topics, known_types=True)
    return _deserialise(bag, types, _iterate_raw(bag, wanted))


def _deserialise(
    bag: Path, types: dict[str, str], raw: Iterator[tuple[str, int, bytes]]
) -> Iterator[tuple[str, int, object]]:
    store = jazzy_typestore()
    for topic, stamp, data in raw:
        try:
            msg = store.deserialize_cdr(data, types[topic])
        except _DAMAGE as exc:  # a chunk written without CRC can hide damaged bytes
            raise BagCorruptError(
                f"bag {bag}: a {types[topic]} message of {topic} at {stamp} ns does not "
                f"deserialise ({type(exc).__name__}: {exc}); {_repair_hint(bag)}"
            ) from None
        yield topic, stamp, msg


def is_complete(path: str | os.PathLike[str]) -> bool:
    """Whether the bag at ``path`` has its ``metadata.yaml`` and a readable MCAP summary."""
    try:
        open_reader(path).close()
    except BagError:
        return False
    return True
