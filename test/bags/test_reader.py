"""rover_slip_loc.bags.reader on damaged bags: a clear error, or exactly the original messages."""
from __future__ import annotations

import random
from pathlib import Path

import pytest

from rover_slip_loc import bags
from rover_slip_loc.errors import BagCorruptError, BagIncompleteError

SEED = 7
TRIALS = 150


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_damaged_bags_raise_a_bag_error_or_read_back_exactly(tmp_path: Path, compression: str) -> None:
    """Seeded single-bit flips anywhere in the file: reading either returns exactly what was
    written or raises BagCorruptError / BagIncompleteError (no decompressor or parser error,
    no MemoryError, no wrong message)."""
    String = bags.jazzy_typestore().types["std_msgs/msg/String"]
    path = tmp_path / "bag"
    with bags.BagWriter(path, compression=compression) as writer:
        writer.add_topic("notes", "std_msgs/msg/String")
        for k in range(12):
            writer.write("notes", k * 60 * 10**9, String(data=f"epoch {k} " * 30))
    original = list(bags.read_raw_messages(path))
    (file,) = path.glob("*.mcap")
    data = file.read_bytes()
    rng = random.Random(SEED)
    outcomes = {"exact": 0, "error": 0}
    for _ in range(TRIALS):
        damaged = bytearray(data)
        damaged[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        file.write_bytes(bytes(damaged))
        try:
            got = [(t, s, m.data) for t, s, m in bags.read_messages(path)]
        except (BagCorruptError, BagIncompleteError) as exc:
            assert "recover" in str(exc)
            outcomes["error"] += 1
            continue
        assert [(t, s, bytes(bags.jazzy_typestore().serialize_cdr(m, "std_msgs/msg/String")))
                for t, s, m in ((t, s, String(data=d)) for t, s, d in got)] == original
        outcomes["exact"] += 1
    assert outcomes["error"] > 0 and outcomes["exact"] > 0
