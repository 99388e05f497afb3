"""Reading rosbag2 directories in MCAP storage: topics, counts, raw CDR and deserialised messages."""
from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader, ReaderError
from rover_slip_loc.bags.qos import (
    METADATA_FILE,
    absolute_topic,
    jazzy_typestore,
    qos_profiles_as_dicts,
)
from rover_slip_loc.errors import BagError, BagIncompleteError, UnknownTopicError



@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag, as ``metadata.yaml`` describes it."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    """The publishers' offered QoS, in metadata version 9 form (see :data:`QOS_KEYS`)."""


def mcap_files(path: Path) -> list[Path]:
    return sorted(path.glob("*.mcap"))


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
        hint = (
            "; if its writer was killed, repair it with rover_slip_loc.bags.recover()"
            if "magic" in str(exc).lower() or "footer" in str(exc).lower()
            else ""
        )
        raise BagIncompleteError(f"cannot read bag {bag}: {exc}{hint}") from exc
    except (OSError, KeyError, ValueError) as exc:
        raise BagError(f"cannot read bag {bag}: {exc}") from exc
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


