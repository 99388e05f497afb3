"""Benchmark of bag writing (issue 12): ``BagWriter.write_raw`` against the bare ``mcap`` Writer.

The CDR messages of a whole ``demo`` bag (recorded first, in a process of its own) are
written 10 times over (stamps shifted so that time runs on), by

* ``BagWriter.write_raw`` with its defaults: chunk and data CRCs, one chunk per 60 s epoch
  written out and flushed to the OS at the next epoch (the SIGKILL durability policy), no
  compression; and
* the bare ``mcap`` Writer with the same CRC options writing the same records into the same
  chunks (``flush()`` at the same epoch boundaries), as the baseline.

Each is timed 9 times, alternating; the best run of each is reported, and their ratio.

    .venv/bin/python benchmarks/bench_bags.py [--bag BAG]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rover_slip_loc import bags
from rover_slip_loc.bags.writer import MESSAGE_ENCODING, SCHEMA_ENCODING

REPLAYS = 10
RUNS = 9
Record = tuple[str, int, bytes]


def replayed(bag: Path) -> tuple[dict[str, str], list[Record]]:
    """(topic -> type, the bag's raw messages REPLAYS times, stamps shifted per replay)."""
    types = {name: info.msgtype for name, info in bags.topic_infos(bag).items()}
    once = list(bags.read_raw_messages(bag))
    span = once[-1][1] - once[0][1] + 60 * 10**9
    return types, [(t, stamp + k * span, data) for k in range(REPLAYS) for t, stamp, data in once]


def write_with_bagwriter(path: Path, types: dict[str, str], records: list[Record]) -> float:
    """Seconds to write ``records`` with BagWriter (open to close)."""
    start = time.perf_counter()
    with bags.BagWriter(path) as writer:
        for topic, msgtype in types.items():
            writer.add_topic(topic, msgtype)
        write = writer.write_raw
        for topic, stamp, data in records:
            write(topic, stamp, data)
    return time.perf_counter() - start


def write_with_bare_mcap(path: Path, types: dict[str, str], records: list[Record]) -> float:
    """Seconds to write the same records into the same chunks with the bare mcap Writer."""
    store = bags.jazzy_typestore()
    start = time.perf_counter()
    with path.open("wb") as stream:
        writer = Writer(stream, chunk_size=2**62, compression=CompressionType.NONE,
                        enable_crcs=True, enable_data_crcs=True)
        writer.start(profile="ros2")
        channels = {}
        for topic, msgtype in types.items():
            schema = writer.register_schema(
                msgtype, SCHEMA_ENCODING, store.generate_msgdef(msgtype, ros_version=2)[0].encode())
            channels[topic] = writer.register_channel(topic, MESSAGE_ENCODING, schema)
        chunk_start = None
        for topic, stamp, data in records:
            if chunk_start is not None and stamp - chunk_start >= bags.qos.DEFAULT_CHUNK_INTERVAL_NS:
                writer.flush()  # the same chunk boundaries as BagWriter's epoch policy
                chunk_start = None
            writer.add_message(channels[topic], stamp, data, stamp)
            if chunk_start is None:
                chunk_start = stamp
        writer.finish()
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bag", type=Path, help="a recorded bag (default: record the whole demo)")
    options = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        bag = options.bag
        if bag is None:
            bag = Path(tmp) / "demo"
            env = dict(os.environ, ROS_DOMAIN_ID=str(1 + os.getpid() % 100),
                       ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
            subprocess.run([sys.executable, "-m", "rover_sim.apps.demo", "--out", str(bag)],
                           env=env, check=True, capture_output=True, text=True)
        types, records = replayed(bag)
        ours, bare = [], []
        for run in range(RUNS):
            ours.append(write_with_bagwriter(Path(tmp) / f"ours{run}", types, records))
            bare.append(write_with_bare_mcap(Path(tmp) / f"bare{run}.mcap", types, records))
        written = bags.message_counts(Path(tmp) / "ours0")
        assert sum(written.values()) == len(records)
    n = len(records)
    print(f"{n} messages ({REPLAYS} x the demo bag, {len(types)} topics), best of {RUNS}:")
    print(f"  BagWriter.write_raw (CRCs, per-epoch chunks): {n / min(ours):,.0f} messages/s")
    print(f"  bare mcap Writer, same records and chunks:    {n / min(bare):,.0f} messages/s")
    print(f"  ratio (BagWriter time / bare time): {min(ours) / min(bare):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
