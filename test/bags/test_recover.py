"""rover_slip_loc.bags.recover: never touches the input, never invents, keeps intact chunks."""
from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rover_slip_loc import bags
from rover_slip_loc.bags.__main__ import main as bags_main
from rover_slip_loc.errors import BagError, BagUnrecoverableError

REPO = Path(__file__).resolve().parents[2]
EPOCH_NS = 60 * 10**9
CI_TRIALS = 60


def _load_campaign() -> Any:
    """benchmarks/bag_corruption.py, whose sample CI runs here (the full run is its main)."""
    spec = importlib.util.spec_from_file_location("bag_corruption", REPO / "benchmarks" / "bag_corruption.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


campaign = _load_campaign()


@pytest.fixture
def small_bag(tmp_path: Path) -> Path:
    """Eight epochs of a JointState and a String, one chunk each (closed bag)."""
    return campaign.write_small_bag(tmp_path / "small")


def mcap_of(bag: Path) -> Path:
    (file,) = bag.glob("*.mcap")
    return file


def damaged_copy(bag: Path, where: Path, damage: Any) -> Path:
    """A copy of ``bag`` at ``where`` with ``damage`` applied to its MCAP file."""
    where.mkdir()
    for file in bag.iterdir():
        data = file.read_bytes()
        (where / file.name).write_bytes(damage.apply(data) if file.suffix == ".mcap" else data)
    return where


def test_corruption_campaign_sample(tmp_path: Path, small_bag: Path) -> None:
    """A seeded sample of the campaign: flips and cuts anywhere; recover never raises,
    never touches its input, never invents a message, recovers every untouched chunk."""
    size = mcap_of(small_bag).stat().st_size
    damages = campaign.random_damages(size, CI_TRIALS)
    result = campaign.run_campaign(small_bag, damages, tmp_path / "work")
    assert result.ok, result.summary() + "\n" + "\n".join(result.exceptions)
    assert result.trials == CI_TRIALS and result.flips > 0 and result.truncations > 0
    assert result.messages_recovered >= result.messages_intact > 0


def test_the_campaign_can_fail(tmp_path: Path, small_bag: Path, monkeypatch: Any) -> None:
    """The campaign's checks see a recover that invents or loses messages."""
    real = bags.recover

    def lossy(path: Path, out: Path) -> Any:
        report = real(path, out)
        messages = list(bags.read_raw_messages(out))
        bad = out.parent / "bad"
        with bags.BagWriter(bad) as writer:
            for name, msgtype in bags.topic_infos(out).items():
                writer.add_topic(name, msgtype.msgtype)
            for topic, stamp, data in messages[1:]:  # loses one
                writer.write_raw(topic, stamp, data)
            writer.write_raw(messages[0][0], 1, messages[0][2])  # invents one (new stamp)
        shutil.rmtree(out)
        bad.rename(out)
        return report

    monkeypatch.setattr(campaign.bags, "recover", lossy)
    result = campaign.run_campaign(small_bag, [campaign.Damage(5, 0xFF)], tmp_path / "work")
    assert result.invented == 1 and result.missed_intact == 1 and not result.ok


def test_flip_in_the_header_loses_nothing(tmp_path: Path, small_bag: Path) -> None:
    """The issue's case, a flipped byte at offset 9 (the header's length): every message
    back, the input byte-identical and alone, the repaired bag beside it."""
    damaged = damaged_copy(small_bag, tmp_path / "dmg", campaign.Damage(9, 0xFF))
    before = {p.name: p.read_bytes() for p in damaged.iterdir()}
    report = bags.recover(damaged)
    assert report.output == tmp_path / "dmg_recovered"
    assert {p.name: p.read_bytes() for p in damaged.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dmg", "dmg_recovered", "small"]
    assert list(bags.read_raw_messages(report.output)) == list(bags.read_raw_messages(small_bag))
    assert report.dropped == {}
    with pytest.raises(BagError, match="overwrites nothing"):
        bags.recover(damaged)
    with pytest.raises(BagError, match="writes nothing into its input"):
        bags.recover(damaged, damaged / "inside")
    assert {p.name: p.read_bytes() for p in damaged.iterdir()} == before


@pytest.mark.parametrize("field", ["length", "data"])
def test_damaged_chunk_costs_that_chunk_only(tmp_path: Path, small_bag: Path, field: str) -> None:
    """A damaged record length (no resynchronisation by length possible) or a damaged message
    (CRC mismatch) in epoch 4's chunk: the other seven epochs are recovered; the report says
    what was dropped, per topic, with the time range when the message index tells it."""
    start, end, messages = campaign.chunks_of(mcap_of(small_bag))[4]
    offset = start + 2 if field == "length" else end - 3
    damaged = damaged_copy(small_bag, tmp_path / "dmg", campaign.Damage(offset, 0x40))
    report = bags.recover(damaged, tmp_path / "out")
    expected = [m for m in bags.read_raw_messages(small_bag) if m not in messages]
    assert list(bags.read_raw_messages(tmp_path / "out")) == expected
    assert {t: r.count for t, r in report.dropped.items()} == {"/joint_states": 1, "/notes": 1}
    if field == "data":  # the chunk's framing held: its message indexes name the time
        assert report.dropped["/notes"].first_ns == report.dropped["/notes"].last_ns == 4 * EPOCH_NS
        assert any("CRC mismatch" in region.reason for region in report.damaged)
    lines = report.lines()
    assert "/joint_states: recovered 7 [0.000 s .. 420.000 s], dropped 1" in "\n".join(lines)


def test_the_first_chunk_damaged_later_chunks_still_decode(tmp_path: Path, small_bag: Path) -> None:
    """The channel records are in the data section, outside the chunks: with the first chunk
    damaged, every later chunk still decodes, with its topics' QoS."""
    start, end, _ = campaign.chunks_of(mcap_of(small_bag))[0]
    damaged = damaged_copy(small_bag, tmp_path / "dmg", campaign.Damage(end - 3, 0x01))
    report = bags.recover(damaged, tmp_path / "out")
    assert report.unknown_channel_messages == 0
    assert {t: r.count for t, r in report.recovered.items()} == {"/joint_states": 7, "/notes": 7}
    assert bags.topic_infos(tmp_path / "out")["/joint_states"].offered_qos_profiles[0][
        "reliability"] == "reliable"


def test_nothing_to_repair_is_one_line_and_exit_2(tmp_path: Path) -> None:
    """Junk, an empty file, a cut header: one line on stderr, exit 2, input untouched, no output."""
    for name, data in [("junk", b"not an mcap file at all" * 10), ("empty", b""),
                       ("cut", b"\x89MCAP0\r\n\x01\x10")]:
        bag = tmp_path / name
        bag.mkdir()
        (bag / f"{name}_0.mcap").write_bytes(data)
        with pytest.raises(BagUnrecoverableError, match="nothing to recover"):
            bags.recover(bag)
        result = subprocess.run([sys.executable, "-m", "rover_slip_loc.bags", "recover", str(bag)],
                                capture_output=True, text=True, timeout=60, cwd=REPO)
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1 and "nothing to recover" in result.stderr
        assert "Traceback" not in result.stderr
        assert (bag / f"{name}_0.mcap").read_bytes() == data
        assert not (tmp_path / f"{name}_recovered").exists()


def test_command_line_recover_prints_the_report(tmp_path: Path, small_bag: Path, capsys: Any) -> None:
    """``recover BAG --out NEW``: per-topic recovered/dropped lines, exit 0; a second run
    refuses to overwrite (exit 2)."""
    size = mcap_of(small_bag).stat().st_size
    damaged = damaged_copy(small_bag, tmp_path / "cut", campaign.Damage(size - 700, 0))
    assert bags_main(["recover", str(damaged), "--out", str(tmp_path / "new")]) == 0
    out = capsys.readouterr().out
    assert f"into {tmp_path / 'new'}" in out and "/notes: recovered" in out
    assert bags.is_complete(tmp_path / "new")
    assert bags_main(["recover", str(damaged), "--out", str(tmp_path / "new")]) == 2
    assert "overwrites nothing" in capsys.readouterr().err
