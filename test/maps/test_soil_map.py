"""Soil maps (rover_slip_loc.maps.soil_map): the map_server conventions (row flip, origin,
half-open cells), lookups, probabilities, the save/load round trip and every bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from rover_slip_loc.errors import ConfigError, MapError
from rover_slip_loc.maps.images import write_pgm, write_png
from rover_slip_loc.maps.soil_map import (
    ClassTable,
    SoilClass,
    SoilMap,
    load_class_table,
    load_soil_map,
    save_soil_map,
    soil_prior,
)

CLASSES = {0: SoilClass("drift", 0.9), 1: SoilClass("cloddy", 0.6), 2: SoilClass("mixed", 1.0), 3: SoilClass("drift", 0.5)}


def grid() -> np.ndarray:
    """4 rows x 5 columns, row 0 south; one unknown (255) cell."""
    return np.array([[0, 0, 1, 1, 2],
                     [0, 3, 1, 1, 2],
                     [0, 0, 255, 1, 2],
                     [2, 2, 2, 2, 2]], dtype=np.uint8)


def soil_map(**changes) -> SoilMap:
    fields = dict(class_ids=grid(), resolution=2.0, origin=(-3.0, 10.0), classes=CLASSES, unknown_id=255)
    fields.update(changes)
    return SoilMap(**fields)


def write_files(tmp_path, image_rows_north_first: np.ndarray, *, fmt: str = "pgm", **yaml_changes):
    """A map YAML + image + class table written by hand (not by save_soil_map)."""
    (write_pgm if fmt == "pgm" else write_png)(tmp_path / f"m.{fmt}", image_rows_north_first)
    (tmp_path / "classes.yaml").write_text(yaml.safe_dump(
        {"unknown_id": 255, "classes": {k: {"soil": c.soil, "confidence": c.confidence} for k, c in CLASSES.items()}}))
    doc = {"image": f"m.{fmt}", "resolution": 2.0, "origin": [-3.0, 10.0, 0.0], "mode": "raw",
           "negate": 1, "occupied_thresh": 0.65, "free_thresh": 0.196, "classes": "classes.yaml"}
    doc.update(yaml_changes)
    doc = {k: v for k, v in doc.items() if v is not None}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / "m.yaml"


@pytest.mark.parametrize("fmt", ["pgm", "png"])
def test_image_row_0_is_the_north_edge(tmp_path, fmt):
    image = np.zeros((4, 5), dtype=np.uint8)
    image[0, 4] = 1  # top-right pixel of the image: the north-east corner
    m = load_soil_map(write_files(tmp_path, image, fmt=fmt))
    assert m.shape == (4, 5)
    assert m.class_ids[3, 4] == 1 and np.count_nonzero(m.class_ids) == 1  # row 3 = the northernmost
    x_max, y_max = m.extent[1], m.extent[3]
    assert m.class_at(x_max - 0.1, y_max - 0.1) == 1
    assert m.class_at(x_max - 0.1, 10.1) == 0  # the south-east corner


def test_negate_and_thresholds_are_ignored_in_raw_mode(tmp_path):
    image = np.flipud(grid())
    a = load_soil_map(write_files(tmp_path, image))
    b = load_soil_map(write_files(tmp_path, image, negate=None, occupied_thresh=None, free_thresh=None))
    np.testing.assert_array_equal(a.class_ids, grid())
    np.testing.assert_array_equal(a.class_ids, b.class_ids)


def test_lookup_at_cell_edges_outside_and_unknown():
    m = soil_map()
    x0, y0 = -3.0, 10.0
    assert m.class_at(x0, y0) == 0  # the lower-left corner is in cell (0, 0)
    assert m.class_at(x0 + 2.0, y0 + 2.0) == 3  # an edge belongs to the cell above / right of it
    assert m.class_at(x0 + 1.999, y0 + 1.999) == 0
    assert m.class_at(x0 + 4.0, y0) == 1
    assert m.class_at(x0 + 4.0, y0 + 4.0) is None  # cell (2, 2) is unknown
    assert m.class_at(x0 + 9.999, y0 + 7.999) == 2
    for x, y in ((x0 + 10.0, y0), (x0, y0 + 8.0), (x0 - 1e-6, y0), (x0, y0 - 1e-6), (math.nan, y0), (math.inf, y0)):
        assert m.class_at(x, y) is None, (x, y)
        assert not m.contains(x, y) or math.isnan(x)
    assert m.contains(x0 + 4.0, y0 + 4.0)  # unknown, but inside


def test_decimal_resolution_edges_are_where_written():
    m = SoilMap(np.array([[0, 1, 2, 3]], dtype=np.uint8), 0.1, (0.0, 0.0), CLASSES)
    assert [m.class_at(x, 0.05) for x in (0.0, 0.1, 0.2, 0.3)] == [0, 1, 2, 3]  # 0.3 / 0.1 = 2.9999999999999996


def test_soil_probabilities():
    m = soil_map()
    assert m.soils == ("drift", "cloddy", "mixed")
    p = m.soil_probabilities(-3.0 + 5.0, 10.5)  # class 1: cloddy at 0.6
    assert p == pytest.approx({"cloddy": 0.6, "drift": 0.2, "mixed": 0.2})
    assert m.soil_probabilities(-3.0 + 9.0, 10.5) == {"drift": 0.0, "cloddy": 0.0, "mixed": 1.0}
    assert m.soil_probabilities(-3.0 + 3.0, 12.5)["drift"] == pytest.approx(0.5)  # class 3: drift at 0.5
    uniform = {"drift": pytest.approx(1 / 3), "cloddy": pytest.approx(1 / 3), "mixed": pytest.approx(1 / 3)}
    assert m.soil_probabilities(1.0, 14.5) == uniform  # unknown cell
    assert m.soil_probabilities(100.0, 0.0) == uniform  # outside
    rng = np.random.default_rng(3)
    for x, y in zip(rng.uniform(-5, 9, 500), rng.uniform(8, 20, 500)):
        p = m.soil_probabilities(x, y)
        assert sum(p.values()) == 1.0 and set(p) == set(m.soils)
    p["drift"] = 7.0  # a copy: the map is not changed
    assert sum(m.soil_probabilities(x, y).values()) == 1.0


@pytest.mark.parametrize("n, c", [(3, 0.7), (7, 0.9), (10, 0.3), (6, 1.0 / 3.0)])
def test_probabilities_sum_to_one_exactly_for_awkward_splits(n, c):
    names = [f"s{i}" for i in range(n)]
    classes = {i: SoilClass(name, c) for i, name in enumerate(names)}
    m = SoilMap(np.arange(n, dtype=np.uint8)[None, :], 1.0, (0.0, 0.0), classes)
    for i in range(n):
        assert sum(m.soil_probabilities(i + 0.5, 0.5).values()) == 1.0
    assert sum(m.soil_probabilities(-1.0, 0.5).values()) == 1.0


def test_one_soil_map_is_certain():
    m = SoilMap(np.zeros((2, 2), np.uint8), 1.0, (0.0, 0.0), {0: SoilClass("drift", 0.4)})
    assert m.soil_probabilities(0.5, 0.5) == {"drift": 1.0} == m.soil_probabilities(9.0, 9.0)


def test_covers_and_soil_prior():
    m = soil_map()
    xs = np.array([-2.0, 0.0, 1.0, 20.0])
    ys = np.array([11.0, 11.0, 14.5, 11.0])  # known, known, unknown, outside
    assert m.covers(xs, ys) == 0.5
    assert m.covers(-2.0, 11.0) == 1.0
    with pytest.raises(ValueError):
        m.covers([], [])
    assert soil_prior(None, 0.0, 11.0, "drift") == {"drift": 1.0}
    assert soil_prior(m, 20.0, 11.0, "hard") == {"hard": 1.0}  # outside: the single soil
    assert soil_prior(m, 1.0, 14.5, "hard") == m.soil_probabilities(1.0, 14.5)  # unknown inside: the map's uniform
    assert soil_prior(m, 0.0, 11.0, "hard") == m.soil_probabilities(0.0, 11.0)


@pytest.mark.parametrize("fmt", ["pgm", "png"])
def test_round_trip(tmp_path, fmt):
    m = soil_map(unknown_id=255)
    yaml_path, image, table = save_soil_map(tmp_path / "saved.yaml", m, image_format=fmt)
    assert image.suffix == f".{fmt}" and table.name == "saved_classes.yaml"
    back = load_soil_map(yaml_path)
    np.testing.assert_array_equal(back.class_ids, m.class_ids)
    assert (back.resolution, back.origin, back.classes, back.unknown_id) == (m.resolution, m.origin, m.classes, m.unknown_id)
    doc = yaml.safe_load(yaml_path.read_text())
    assert doc["mode"] == "raw" and {"negate", "occupied_thresh", "free_thresh"} <= set(doc)  # what map_server reads
    again = load_soil_map(yaml_path, load_class_table(table))  # an explicit table
    np.testing.assert_array_equal(again.class_ids, m.class_ids)


def test_map_error_is_a_config_error():
    assert issubclass(MapError, ConfigError)


@pytest.mark.parametrize("changes, words", [
    ({"mode": "trinary"}, ["mode 'trinary'", "allowed is raw"]),
    ({"mode": None}, ["mode missing", "allowed is raw"]),
    ({"origin": [0.0, 0.0, 0.5]}, ["origin yaw 0.5", "allowed is 0"]),
    ({"origin": [0.0, 0.0]}, ["origin [0.0, 0.0]", "allowed is [x, y, yaw]"]),
    ({"resolution": 0.0}, ["resolution 0.0", "allowed is a finite number > 0"]),
    ({"resolution": "1m"}, ["resolution '1m'"]),
    ({"image": None}, ["missing key 'image'"]),
    ({"image": "absent.pgm"}, ["cannot read soil map image", "absent.pgm"]),
    ({"classes": None}, ["no class table"]),
    ({"classes": "absent.yaml"}, ["cannot read soil class table", "absent.yaml"]),
])
def test_bad_map_yaml(tmp_path, changes, words):
    path = write_files(tmp_path, np.flipud(grid()), **changes)
    with pytest.raises(MapError) as exc:
        load_soil_map(path)
    message = str(exc.value)
    assert "\n" not in message and "m.yaml" in message or "absent" in message
    for word in words:
        assert word in message


def test_map_yaml_that_does_not_load(tmp_path):
    (tmp_path / "m.yaml").write_text("image: [unclosed\n")
    with pytest.raises(MapError, match="m.yaml is not valid YAML"):
        load_soil_map(tmp_path / "m.yaml")
    (tmp_path / "m.yaml").write_text("- a list\n")
    with pytest.raises(MapError, match="must hold a YAML mapping"):
        load_soil_map(tmp_path / "m.yaml")
    with pytest.raises(MapError, match="cannot read soil map .*nothing.yaml"):
        load_soil_map(tmp_path / "nothing.yaml")


def test_class_id_without_a_soil(tmp_path):
    image = np.flipud(grid()).copy()
    image[0, 0] = 7
    with pytest.raises(MapError) as exc:
        load_soil_map(write_files(tmp_path, image))
    assert "class id 7 is in 1 cells but has no soil" in str(exc.value)
    assert "allowed: the class table's ids 0, 1, 2, 3 or unknown_id 255" in str(exc.value)
    assert "m.yaml" in str(exc.value)


@pytest.mark.parametrize("table, words", [
    ({"classes": {0: {"soil": "basalt", "confidence": 0.9}}}, ["soil 'basalt' is not in config/soils.yaml", "allowed: cloddy, mixed, drift, hard"]),
    ({"classes": {0: {"soil": "drift", "confidence": 0.0}}}, ["class 0", "confidence 0.0", "allowed is a number in (0, 1]"]),
    ({"classes": {0: {"soil": "drift", "confidence": 1.5}}}, ["confidence 1.5"]),
    ({"classes": {0: {"soil": "drift"}}}, ["allowed: {soil: NAME, confidence: C}"]),
    ({"classes": {300: {"soil": "drift", "confidence": 1.0}}}, ["class id 300", "0..255"]),
    ({"classes": {}}, ["missing key 'classes'"]),
    ({"unknown_id": 0, "classes": {0: {"soil": "drift", "confidence": 1.0}}}, ["class id 0 is also unknown_id"]),
    ({"unknown_id": 256, "classes": {0: {"soil": "drift", "confidence": 1.0}}}, ["unknown_id 256", "0..255"]),
])
def test_bad_class_table(tmp_path, table, words):
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(table))
    with pytest.raises(MapError) as exc:
        load_class_table(path)
    message = str(exc.value)
    assert str(path) in message and "\n" not in message
    for word in words:
        assert word in message


def test_in_memory_map_is_checked_too():
    with pytest.raises(MapError, match="class id 3 is in 1 cells but has no soil"):
        soil_map(classes={k: v for k, v in CLASSES.items() if k != 3})
    with pytest.raises(MapError, match="resolution -1.0"):
        soil_map(resolution=-1.0)
    with pytest.raises(MapError, match="class_ids of shape"):
        soil_map(class_ids=np.zeros(3, np.uint8))
    with pytest.raises(MapError, match="integers in 0..255"):
        soil_map(class_ids=np.full((2, 2), 300))
    m = soil_map(class_ids=grid().astype(np.int64))  # integer arrays in range are taken as uint8
    assert m.class_ids.dtype == np.uint8 and not m.class_ids.flags.writeable
    assert ClassTable(CLASSES).classes == m.table().classes
