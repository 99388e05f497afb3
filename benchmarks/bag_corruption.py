"""Corruption campaign of ``rover_slip_loc.bags.recover`` (issue 12, acceptance 1).

Damages a closed bag over and over -- one byte flipped, or the file cut -- and recovers each
damaged copy into a new bag. Every trial checks that recover

* never raises anything but ``BagUnrecoverableError`` (nothing intact at all),
* never touches its input (same files, same bytes),
* never invents a message: every recovered (topic, log time, CDR bytes) is an original one,
  at most as often as in the original,
* recovers every message of every chunk the damage did not touch (the chunk's bytes lie
  wholly before the cut, or do not contain the flipped byte).

    .venv/bin/python benchmarks/bag_corruption.py            # the full campaign (minutes)
    .venv/bin/python benchmarks/bag_corruption.py --quick    # what CI runs, in seconds

The full campaign flips every byte of a small bag in turn (:func:`write_small_bag`), then
applies 1,000 seeded random bit flips and truncations to the bag of a 40-epoch ``demo`` run.
test/bags/test_recover.py runs a seeded sample of it.
"""
from __future__ import annotations

import argparse
import hashlib
import io
import random
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from rover_slip_loc import bags
from rover_slip_loc.errors import BagUnrecoverableError

SEED = 20261215
RANDOM_TRIALS = 1000
TRUNCATION_SHARE = 0.3
MessageKey = tuple[str, int, bytes]


@dataclass(frozen=True)
class Damage:
    """One damage: flip ``mask`` into the byte at ``offset``, or (``mask`` 0) cut the file there."""

    offset: int
    mask: int

    @property
    def is_truncation(self) -> bool:
        """Whether the file is cut at ``offset`` (instead of a byte flipped)."""
        return self.mask == 0

    def apply(self, data: bytes) -> bytes:
        """The damaged copy of ``data``."""
        if self.is_truncation:
            return data[: self.offset]
        damaged = bytearray(data)
        damaged[self.offset] ^= self.mask
        return bytes(damaged)

    def touches(self, start: int, end: int) -> bool:
        """Whether the damage reaches the bytes ``[start, end)``."""
        return end > self.offset if self.is_truncation else start <= self.offset < end


@dataclass
class CampaignResult:
    """Figures of a campaign (the ones docs/bags.md reports)."""

    trials: int = 0
    flips: int = 0
    truncations: int = 0
    exceptions: list[str] = field(default_factory=list)
    input_modified: int = 0
    invented: int = 0
    missed_intact: int = 0
    unrecoverable: int = 0
    messages_recovered: int = 0
    messages_intact: int = 0
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """Whether every trial kept every promise."""
        return not (self.exceptions or self.input_modified or self.invented or self.missed_intact)

    def summary(self) -> str:
        """One line of figures."""
        return (
            f"{self.trials} trials ({self.flips} flips, {self.truncations} truncations): "
            f"exceptions {len(self.exceptions)}, input modified {self.input_modified}, "
            f"invented messages {self.invented}, intact chunks missed {self.missed_intact}, "
            f"nothing recoverable {self.unrecoverable}; messages recovered "
            f"{self.messages_recovered} vs in untouched chunks {self.messages_intact} "
            f"({self.seconds:.0f} s)"
        )


def chunks_of(mcap_file: Path) -> list[tuple[int, int, list[MessageKey]]]:
    """(start, end, messages) of every chunk of an intact MCAP file, from its chunk index."""
    data = mcap_file.read_bytes()
    with mcap_file.open("rb") as stream:
        summary = make_reader(stream, validate_crcs=True).get_summary()
    assert summary is not None, f"{mcap_file} has no summary: the campaign needs a closed bag"
    topics = {channel.id: channel.topic for channel in summary.channels.values()}
    out = []
    for index in summary.chunk_indexes:
        start, end = index.chunk_start_offset, index.chunk_start_offset + index.chunk_length
        chunk = Chunk.read(ReadDataStream(io.BytesIO(data[start + 9 : end])))
        messages = [(topics[r.channel_id], r.log_time, bytes(r.data))
                    for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]
        out.append((start, end, messages))
    return out


def _fingerprint(path: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(path.iterdir())}


def run_campaign(bag: Path, damages: Iterable[Damage], work: Path) -> CampaignResult:
    """Apply each damage to the (single-file) bag ``bag`` in a copy under ``work``, recover it,
    and check the promises of the module docstring."""
    (mcap_file,) = bag.glob("*.mcap")
    original = mcap_file.read_bytes()
    chunks = chunks_of(mcap_file)
    everything = Counter(m for _, _, messages in chunks for m in messages)
    result = CampaignResult()
    started = time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    damaged_bag, out = work / bag.name, work / "recovered"
    for damage in damages:
        shutil.rmtree(damaged_bag, ignore_errors=True)
        shutil.rmtree(out, ignore_errors=True)
        shutil.copytree(bag, damaged_bag)
        (damaged_bag / mcap_file.name).write_bytes(damage.apply(original))
        before = _fingerprint(damaged_bag)
        result.trials += 1
        result.truncations += damage.is_truncation
        result.flips += not damage.is_truncation
        try:
            bags.recover(damaged_bag, out)
            got = Counter(bags.read_raw_messages(out))
        except BagUnrecoverableError:
            got = Counter()
            result.unrecoverable += 1
        except Exception as exc:  # noqa: BLE001 - counting them is the point of the campaign
            result.exceptions.append(f"{damage}: {type(exc).__name__}: {exc}")
            continue
        result.input_modified += _fingerprint(damaged_bag) != before
        result.invented += bool(got - everything)
        intact = Counter(m for start, end, messages in chunks
                         if not damage.touches(start, end) for m in messages)
        result.missed_intact += bool(intact - got)
        result.messages_recovered += sum(got.values())
        result.messages_intact += sum(intact.values())
    result.seconds = time.perf_counter() - started
    return result


def every_byte(size: int) -> Iterator[Damage]:
    """Every byte flipped (all its bits) in turn."""
    return (Damage(offset, 0xFF) for offset in range(size))


def random_damages(size: int, count: int, seed: int = SEED) -> list[Damage]:
    """``count`` seeded damages: single-bit flips and, in :data:`TRUNCATION_SHARE` of them, cuts."""
    rng = random.Random(seed)
    return [
        Damage(rng.randrange(size), 0) if rng.random() < TRUNCATION_SHARE
        else Damage(rng.randrange(size), 1 << rng.randrange(8))
        for _ in range(count)
    ]


def write_small_bag(path: Path, epochs: int = 8) -> Path:
    """A small closed bag: a JointState and a String per 60 s epoch, one chunk per epoch."""
    store = bags.jazzy_typestore()
    types = store.types
    with bags.BagWriter(path) as writer:
        writer.add_topic("joint_states", "sensor_msgs/msg/JointState", [{"reliability": "reliable"}])
        writer.add_topic("notes", "std_msgs/msg/String")
        for k in range(epochs):
            stamp = types["builtin_interfaces/msg/Time"](sec=60 * k, nanosec=0)
            header = types["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link")
            writer.write("joint_states", k * 60 * 10**9, types["sensor_msgs/msg/JointState"](
                header=header, name=["wheel_fl"], position=np.array([0.1 * k]),
                velocity=np.array([1.0]), effort=np.array([], dtype=np.float64)))
            writer.write("notes", k * 60 * 10**9, types["std_msgs/msg/String"](data=f"epoch {k}"))
    return path


def write_demo_bag(path: Path, epochs: int = 40) -> Path:
    """The bag of a ``demo`` run of ``epochs`` epochs (in a process of its own)."""
    subprocess.run([sys.executable, "-m", "rover_sim.apps.demo", "--out", str(path),
                    "--max-epochs", str(epochs)], check=True, capture_output=True, text=True)
    return path


def main(argv: list[str] | None = None) -> int:
    """Run the campaign; print its figures; exit 1 if any promise was broken."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the CI sample only")
    options = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        small = write_small_bag(work / "small")
        size = next(small.glob("*.mcap")).stat().st_size
        plans = [("small bag, 150 random flips and cuts", small, random_damages(size, 150))
                 if options.quick else ("small bag, every byte flipped", small, list(every_byte(size)))]
        if not options.quick:
            demo = write_demo_bag(work / "demo")
            demo_size = next(demo.glob("*.mcap")).stat().st_size
            plans.append(("40-epoch demo bag, random flips and cuts", demo,
                          random_damages(demo_size, RANDOM_TRIALS)))
        ok = True
        for title, bag, damages in plans:
            size = next(bag.glob("*.mcap")).stat().st_size
            result = run_campaign(bag, damages, work / "trials")
            print(f"{title} ({size} bytes, seed {SEED}): {result.summary()}", flush=True)
            for line in result.exceptions[:5]:
                print(f"  {line}")
            ok = ok and result.ok
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
