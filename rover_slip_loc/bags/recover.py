"""Repair of a bag whose writer was killed (no metadata.yaml, MCAP file without summary)."""
from __future__ import annotations

import os
import shutil
import struct
from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rover_slip_loc.bags.qos import absolute_topic
from rover_slip_loc.bags.reader import mcap_files, message_counts, open_reader
from rover_slip_loc.bags.writer import BagWriter
from rover_slip_loc.errors import BagError



def is_complete(path: str | os.PathLike[str]) -> bool:
    """Whether the bag at ``path`` has its ``metadata.yaml`` and a readable MCAP summary."""
    try:
        open_reader(path).close()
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
    files = mcap_files(bag)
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


