"""Soil maps in ROS: the OccupancyGrid conversion (both ways), and the slip_estimator node's
soil map from a file and from the soil_map topic, in-process: accepted, rejected (one warning,
the single-soil fallback, counted in /diagnostics), outside the map."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import OccupancyGrid
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from rover_slip_loc.errors import MapError
from rover_slip_loc.maps.soil_map import ClassTable, SoilClass, SoilMap, save_soil_map
from rover_slip_loc.ros.conversions import (
    imu_from_measurement,
    joint_state_from_measurement,
    occupancy_grid_from_soil_map,
    soil_map_from_occupancy_grid,
)
from rover_slip_loc.ros.slip_estimator import SOIL_MAP_TOPIC

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_slip_estimator import INITIAL, Harness, measurements  # noqa: E402 - the node tests' harness and drive

CLASSES = {0: SoilClass("drift", 0.9), 1: SoilClass("cloddy", 0.7), 100: SoilClass("mixed", 0.8)}
TABLE = ClassTable(CLASSES, 255)
MAP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def sample_map(origin=(0.0, -10.0), resolution=1.0, ids=None) -> SoilMap:
    ids = np.array([[0, 1, 100], [255, 0, 1]], dtype=np.uint8) if ids is None else ids
    return SoilMap(ids, resolution, origin, CLASSES, 255)


def test_occupancy_grid_layout_and_round_trip():
    m = sample_map(origin=(-2.5, 4.0), resolution=0.5)
    msg = occupancy_grid_from_soil_map(m)
    assert (msg.info.width, msg.info.height, msg.info.resolution) == (3, 2, 0.5)
    assert (msg.info.origin.position.x, msg.info.origin.position.y, msg.info.origin.orientation.w) == (-2.5, 4.0, 1.0)
    assert msg.header.frame_id == "map"
    assert list(msg.data) == [0, 1, 100, -1, 0, 1]  # row-major from the origin's (south) row; unknown = -1
    back = soil_map_from_occupancy_grid(msg, TABLE)
    np.testing.assert_array_equal(back.class_ids, m.class_ids)
    assert (back.resolution, back.origin, back.classes) == (m.resolution, m.origin, m.classes)
    assert back.class_at(-2.5 + 1.2, 4.1) == 100  # south row, third column


def test_occupancy_grid_refuses_ids_above_100():
    m = SoilMap(np.array([[0, 101]], np.uint8), 1.0, (0.0, 0.0), {0: SoilClass("drift", 1.0), 101: SoilClass("hard", 1.0)})
    with pytest.raises(MapError, match="class id 101 cannot travel in a nav_msgs/OccupancyGrid .* allowed: class ids 0..100"):
        occupancy_grid_from_soil_map(m)


def _grid(width=2, height=1, data=(0, 1), z=0.0) -> OccupancyGrid:
    msg = OccupancyGrid()
    msg.info.width, msg.info.height, msg.info.resolution = width, height, 1.0
    msg.info.origin.orientation.z, msg.info.origin.orientation.w = z, float(np.sqrt(1 - z * z))
    msg.data = list(data)
    return msg


@pytest.mark.parametrize("msg, words", [
    (_grid(data=(0, 1, 0)), "2 x 1 cells but 3 data values"),
    (_grid(data=(0, -2)), "cell value -2: allowed is -1 (unknown) or a class id 0..100"),
    (_grid(data=(0, 101)), "cell value 101"),
    (_grid(z=0.3), "is rotated; allowed: the identity"),
    (_grid(data=(0, 7)), "class id 7 is in 1 cells but has no soil"),
])
def test_bad_occupancy_grids(msg, words):
    with pytest.raises(MapError) as exc:
        soil_map_from_occupancy_grid(msg, TABLE, source="soil map on topic /soil_map")
    assert words in str(exc.value) and "soil map on topic /soil_map" in str(exc.value)


def diag_values(harness) -> dict[str, str]:
    return {kv.key: kv.value for kv in harness.got["diag"][-1].status[0].values}


def near_start_map() -> SoilMap:
    """A 20 m x 20 m map around INITIAL: drift west of x = INITIAL[0], cloddy east of it."""
    ids = np.zeros((20, 20), dtype=np.uint8)
    ids[:, 10:] = 1
    return sample_map(origin=(INITIAL[0] - 10.0, INITIAL[1] - 10.0), ids=ids)


def test_node_loads_a_map_file(ros_context, spin_until, tmp_path):
    path, _, table = save_soil_map(tmp_path / "soil.yaml", near_start_map())
    h = Harness(ros_context, spin_until, [Parameter("soil_map_yaml", value=str(path))])
    m = h.node.soil_map
    assert m is not None and m.shape == (20, 20)
    x, y = INITIAL[0] + 0.5, INITIAL[1]
    assert h.node.soil_probabilities(x, y) == m.soil_probabilities(x, y)
    assert h.node.soil_probabilities(x, y)["cloddy"] == pytest.approx(0.7)
    assert h.node.soil_probabilities(1e4, 0.0) == {"drift": 1.0}  # outside: the single assumed soil
    h.send(*_pair(measurements(1)[0]))
    values = diag_values(h)
    assert values["soil_map"] == f"file {path}" and values["soil_map_cells"] == "20x20@1m"
    assert values["soil_maps_rejected"] == "0" and values["soil_map_error"] == "none"
    assert h.got["diag"][-1].status[0].level == DiagnosticStatus.OK
    # The slip correction reads the map: its bank's prior at the start is the map's there, not
    # the assumed soil's 1.
    bank = h.node.stream.slip_corrected
    expected = m.soil_probabilities(*INITIAL[:2])
    prior = dict(zip(bank.names, bank.map_prior(*INITIAL[:2])))
    assert prior == pytest.approx({k: expected.get(k, 0.0) for k in bank.names}, abs=1e-12)
    assert prior["drift"] < 1.0
    h.close()


def test_without_a_map_the_bank_is_the_single_soil_filter(ros_context, spin_until):
    """No map: the node's soil bank gives the assumed soil weight 1, and its estimates equal the
    single-soil filter's on the same measurements."""
    from rover_slip_loc.estimation.estimators import SlipCorrectedOdometry

    h = Harness(ros_context, spin_until, [])
    bank = h.node.stream.slip_corrected
    single = SlipCorrectedOdometry(bank.rover, h.node.soil, bank.initial_pose, noise=bank.noise, uncertainty=bank.uncertainty)
    for m in measurements(5):
        e_bank, e_single = bank.step(m), single.step(m)
        assert bank.weights[h.node.soil.name] == 1.0
        np.testing.assert_allclose([e_bank.x, e_bank.y, e_bank.psi], [e_single.x, e_single.y, e_single.psi], rtol=0, atol=1e-12)
    h.close()


def _pair(m):
    return joint_state_from_measurement(m), imu_from_measurement(m)


@pytest.mark.parametrize("setup, words", [
    ("missing", "cannot read soil map"),
    ("no_soil", "class id 1 is in 200 cells but has no soil"),
    ("far", "does not cover the initial pose (5, -3) m"),
    ("bad_table", "soil 'basalt' is not in config/soils.yaml"),
])
def test_node_rejects_a_bad_map_and_falls_back(ros_context, spin_until, tmp_path, setup, words):
    m = near_start_map() if setup != "far" else sample_map(origin=(500.0, 500.0))
    path, _, table = save_soil_map(tmp_path / "soil.yaml", m)
    overrides = [Parameter("soil_map_yaml", value=str(path if setup != "missing" else tmp_path / "none.yaml"))]
    if setup == "no_soil":
        table.write_text(yaml.safe_dump({"classes": {0: {"soil": "drift", "confidence": 0.9}}}))
    if setup == "bad_table":
        bad = tmp_path / "bad_table.yaml"
        bad.write_text(yaml.safe_dump({"classes": {0: {"soil": "basalt", "confidence": 0.9}}}))
        overrides.append(Parameter("soil_classes_yaml", value=str(bad)))
    h = Harness(ros_context, spin_until, overrides)
    assert h.node.soil_map is None
    assert h.node.soil_probabilities(INITIAL[0], INITIAL[1]) == {"drift": 1.0}
    h.send(*_pair(measurements(1)[0]))  # the node runs on
    values = diag_values(h)
    assert int(values["soil_maps_rejected"]) >= 1 and words in values["soil_map_error"], values
    assert values["soil_map"] == "none" and h.got["diag"][-1].status[0].level == DiagnosticStatus.WARN
    h.close()


def test_node_takes_maps_from_the_topic(ros_context, spin_until, tmp_path):
    table = tmp_path / "classes.yaml"
    table.write_text(yaml.safe_dump({"unknown_id": 255, "classes": {k: {"soil": c.soil, "confidence": c.confidence} for k, c in CLASSES.items()}}))
    h = Harness(ros_context, spin_until, [Parameter("soil_classes_yaml", value=str(table))])
    pub = h.test.create_publisher(OccupancyGrid, SOIL_MAP_TOPIC, MAP_QOS)
    bad = near_start_map().class_ids.copy()
    bad[0, 0] = 7  # a class without a soil
    pub.publish(occupancy_grid_from_soil_map(near_start_map().with_ids(bad, classes={**CLASSES, 7: SoilClass("drift", 1.0)})))
    spin_until(h.executor, lambda: h.node.soil_map_counts["soil_maps_received"] == 1, what="the bad map")
    assert h.node.soil_map is None and h.node.soil_map_counts["soil_maps_rejected"] == 1
    spin_until(h.executor, lambda: len(h.got["diag"]) == 1, what="diagnostics on the map's receipt")
    assert "class id 7" in diag_values(h)["soil_map_error"] and diag_values(h)["soil_maps_rejected"] == "1"
    pub.publish(occupancy_grid_from_soil_map(near_start_map()))
    spin_until(h.executor, lambda: h.node.soil_map is not None, what="the good map")
    np.testing.assert_array_equal(h.node.soil_map.class_ids, near_start_map().class_ids)
    spin_until(h.executor, lambda: diag_values(h)["soil_maps_received"] == "2", what="diagnostics")
    assert diag_values(h)["soil_map"] == "topic /soil_map" and diag_values(h)["soil_map_error"] == "none"
    h.close()


def test_estimates_outside_the_map_are_counted(ros_context, spin_until, tmp_path):
    ids = np.zeros((2, 2), dtype=np.uint8)  # 2 m x 2 m around the start: the rover leaves it
    path, _, _ = save_soil_map(tmp_path / "small.yaml", sample_map(origin=(INITIAL[0] - 1.0, INITIAL[1] - 1.0), ids=ids))
    h = Harness(ros_context, spin_until, [Parameter("soil_map_yaml", value=str(path))])
    for m in measurements(6):
        h.send(*_pair(m))
    last = h.got["slip"][-1].pose.pose.position
    assert not h.node.soil_map.contains(last.x, last.y)
    outside = int(diag_values(h)["soil_map_outside"])
    assert 1 <= outside <= 5
    assert h.node.soil_probabilities(last.x, last.y) == {"drift": 1.0}
    h.close()
