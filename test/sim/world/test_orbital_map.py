"""Orbital maps (rover_sim.world.orbital_map): the misclassified fraction hits its target, measured
independently here cell by cell; blobs are patches; majority vote; shift; determinism from the
seed; the ``orbital_map`` CLI (files, --help, exit 2 with one line)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter, label

from rover_slip_loc.errors import MapError
from rover_slip_loc.maps.soil_map import SoilClass, SoilMap, load_soil_map, save_soil_map
from rover_sim.world.orbital_map import OrbitalErrors, derive_orbital_map, main, majority_vote, misclassified_fraction, truth_soil_map

SOILS = ("drift", "cloddy", "mixed")


@pytest.fixture(scope="module")
def truth() -> SoilMap:
    """A synthetic world grid (row 0 south, as rover_sim.world.worlds): patches of tens of metres of
    three soils at 1 m, 120 x 180 cells."""
    rng = np.random.default_rng(12)
    fields = np.stack([gaussian_filter(rng.standard_normal((120, 180)), 10.0) for _ in SOILS])
    return truth_soil_map(np.argmax(fields, axis=0).astype(np.uint8), SOILS, 1.0, (-40.0, 15.0))


def brute_force_fraction(orbital: SoilMap, truth: SoilMap) -> float:
    """Misclassified fraction by looking every truth cell centre up in the orbital map."""
    ny, nx = truth.shape
    wrong = 0
    for i in range(0, ny):
        for j in range(0, nx):
            x = truth.origin[0] + (j + 0.5) * truth.resolution
            y = truth.origin[1] + (i + 0.5) * truth.resolution
            cid = orbital.class_at(x, y)
            wrong += cid is not None and orbital.classes[cid].soil != truth.classes[int(truth.class_ids[i, j])].soil
    return wrong / (ny * nx)


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.3, 0.5])
def test_fraction_within_tolerance(truth, fraction):
    orbital = derive_orbital_map(truth, OrbitalErrors(misclassified_fraction=fraction, seed=4))
    assert abs(orbital.realised_fraction - fraction) <= 0.01
    assert orbital.realised_fraction == pytest.approx(brute_force_fraction(orbital.soil_map, truth), abs=1e-12)
    assert orbital.soil_map.classes[0].confidence == pytest.approx(1.0 - orbital.realised_fraction)
    if fraction:
        wrong = np.zeros(truth.shape, dtype=bool)
        for k, cls in truth.classes.items():
            wrong |= (truth.class_ids == k) & (orbital.soil_map.class_ids != k)
        blobs, n = label(wrong)
        assert np.count_nonzero(wrong) / n > 30  # patches, not salt-and-pepper noise (blob_m 20 m at 1 m cells)


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5])
def test_fraction_with_shift_and_coarse_pixels(truth, fraction):
    orbital = derive_orbital_map(truth, OrbitalErrors(fraction, boundary_shift_m=2.0, pixel_m=5.0, seed=8))
    m = orbital.soil_map
    assert m.resolution == 5.0 and m.shape == (24, 36) and m.origin == truth.origin
    assert abs(orbital.realised_fraction - fraction) <= 0.01
    assert 0.0 < orbital.base_fraction < fraction
    assert orbital.realised_fraction == pytest.approx(brute_force_fraction(m, truth), abs=1e-12)
    assert np.hypot(*orbital.shift_m) == pytest.approx(2.0, abs=0.75)  # rounded to the 1 m cells


def test_unreachable_fraction_is_refused(truth):
    with pytest.raises(MapError, match=r"cannot be reached: the 5 m shift and 10 m pixels alone misclassify \d+\.\d%"):
        derive_orbital_map(truth, OrbitalErrors(0.0, boundary_shift_m=5.0, pixel_m=10.0))
    one_soil = truth_soil_map(np.zeros((20, 20), np.uint8), ("drift",), 1.0, (0.0, 0.0))
    with pytest.raises(MapError, match="one soil only"):
        derive_orbital_map(one_soil, OrbitalErrors(0.3))
    with pytest.raises(MapError, match="pixel_m 2.5: allowed is a whole multiple"):
        derive_orbital_map(truth, OrbitalErrors(0.1, pixel_m=2.5))


def test_truth_of_a_world_grid_is_checked():
    with pytest.raises(MapError, match="soil 'basalt' is not in config/soils.yaml"):
        truth_soil_map(np.zeros((2, 2), np.uint8), ("basalt",), 1.0, (0.0, 0.0))
    with pytest.raises(MapError, match="class id 2 is in 1 cells but has no soil"):
        truth_soil_map(np.array([[0, 2]], np.uint8), ("drift", "cloddy"), 1.0, (0.0, 0.0))


@pytest.mark.parametrize("kwargs, name", [
    ({"misclassified_fraction": 0.95}, "misclassified_fraction"), ({"boundary_shift_m": -1.0}, "boundary_shift_m"),
    ({"pixel_m": 0.0}, "pixel_m"), ({"blob_m": float("nan")}, "blob_m"), ({"confidence": 0.0}, "confidence"),
    ({"tolerance": 0.0}, "tolerance"), ({"seed": -1}, "seed"),
])
def test_bad_errors(kwargs, name):
    with pytest.raises(MapError, match=f"orbital map: {name} = .*: allowed is"):
        OrbitalErrors(**kwargs)


def test_deterministic_from_the_seed(truth):
    a = derive_orbital_map(truth, OrbitalErrors(0.3, 4.0, 5.0, seed=11))
    b = derive_orbital_map(truth, OrbitalErrors(0.3, 4.0, 5.0, seed=11))
    c = derive_orbital_map(truth, OrbitalErrors(0.3, 4.0, 5.0, seed=12))
    np.testing.assert_array_equal(a.soil_map.class_ids, b.soil_map.class_ids)
    assert (a.realised_fraction, a.shift_m) == (b.realised_fraction, b.shift_m)
    assert not np.array_equal(a.soil_map.class_ids, c.soil_map.class_ids)


def test_zero_errors_reproduce_the_truth(truth):
    orbital = derive_orbital_map(truth, OrbitalErrors())
    np.testing.assert_array_equal(orbital.soil_map.class_ids, truth.class_ids)
    assert orbital.realised_fraction == 0.0 and orbital.soil_map.classes[1].confidence == 1.0


def test_configured_confidence(truth):
    orbital = derive_orbital_map(truth, OrbitalErrors(0.1, confidence=0.8, seed=2))
    assert {c.confidence for c in orbital.soil_map.classes.values()} == {0.8}


def test_majority_vote():
    ids = np.array([[0, 0, 1, 2, 2],
                    [1, 0, 1, 255, 2],
                    [2, 2, 255, 255, 255]], dtype=np.uint8)
    coarse = majority_vote(ids, 2, 255)
    # blocks: [0 0; 1 0] -> 0; [1 2; 1 255] -> 1; [2; 2] -> 2; [2 2] -> 2; [255] -> unknown;
    # [255 255] -> unknown
    np.testing.assert_array_equal(coarse, [[0, 1, 2], [2, 255, 255]])
    np.testing.assert_array_equal(majority_vote(np.array([[3, 1], [1, 3]], np.uint8), 2, 255), [[1]])  # tie: lowest id


def test_coarse_map_is_the_block_majority(truth):
    coarse = majority_vote(truth.class_ids, 10, truth.unknown_id)
    assert coarse.shape == (12, 18)
    for i in range(12):
        for j in range(18):
            block = truth.class_ids[10 * i:10 * i + 10, 10 * j:10 * j + 10]
            assert coarse[i, j] == np.argmax(np.bincount(block.ravel(), minlength=3))


def test_misclassified_fraction_by_soil_not_by_id():
    truth = SoilMap(np.array([[0, 1]], np.uint8), 1.0, (0.0, 0.0), {0: SoilClass("drift", 1.0), 1: SoilClass("cloddy", 1.0)})
    other_ids = SoilMap(np.array([[5, 6]], np.uint8), 1.0, (0.0, 0.0), {5: SoilClass("drift", 0.9), 6: SoilClass("drift", 0.9)})
    assert misclassified_fraction(other_ids, truth) == 0.5


def test_cli_writes_the_files(truth, tmp_path, capsys):
    save_soil_map(tmp_path / "truth.yaml", truth)
    out = tmp_path / "orbital.yaml"
    args = ["--truth", str(tmp_path / "truth.yaml"), "--out", str(out), "--fraction", "0.3", "--shift-m", "3",
            "--pixel-m", "5", "--seed", "7"]
    assert main(args) == 0
    assert "misclassified" in capsys.readouterr().out
    record = json.loads((tmp_path / "orbital_orbital.json").read_text())
    assert record["errors"]["seed"] == 7 and record["command"][1:] == args
    m = load_soil_map(out)
    assert m.resolution == 5.0
    assert misclassified_fraction(m, truth) == pytest.approx(record["realised_misclassified_fraction"])
    assert abs(record["realised_misclassified_fraction"] - 0.3) <= 0.01


@pytest.mark.parametrize("extra, words", [
    (["--fraction", "0.95"], "misclassified_fraction = 0.95: allowed is a number in [0, 0.9]"),
    (["--pixel-m", "2.5"], "pixel_m 2.5"),
    (["--out", "/nonexistent/dir/o.yaml"], "does not exist"),
])
def test_cli_bad_input_one_line_exit_2(truth, tmp_path, capsys, extra, words):
    save_soil_map(tmp_path / "truth.yaml", truth)
    args = ["--truth", str(tmp_path / "truth.yaml"), "--out", str(tmp_path / "o.yaml"), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("orbital_map: error: ") and words in err and err.count("\n") == 1


def test_cli_truth_that_does_not_load(tmp_path, capsys):
    assert main(["--truth", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o.yaml")]) == 2
    err = capsys.readouterr().err
    assert "cannot read soil map" in err and err.count("\n") == 1


def test_cli_help_and_console_script():
    result = subprocess.run([sys.executable, "-m", "rover_sim.world.orbital_map", "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "--fraction" in result.stdout and "--truth" in result.stdout
