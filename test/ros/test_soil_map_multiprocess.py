"""A soil map published transient-local *before* the slip_estimator process starts reaches it
(a late joiner, as with nav2 map_server): separate processes over DDS, the node's answer read
from /diagnostics; a map with a class without a soil is refused there the same way, the node
runs on, and SIGINT ends it with exit code 0."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from rover_slip_loc.maps.soil_map import SoilClass, SoilMap
from rover_slip_loc.ros.conversions import occupancy_grid_from_soil_map

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_multiprocess import TIMEOUT_S, start, stop  # noqa: E402 - the multi-process tests' helpers

CLASSES = {0: SoilClass("drift", 0.9), 1: SoilClass("cloddy", 0.7)}
MAP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)  # nav2 map_server's
DIAG_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.mark.parametrize("bad", [False, True], ids=["map", "class_without_soil"])
def test_map_published_before_the_node_starts(ros_context, tmp_path, bad):
    """The late joiner (and a map with a class id not in the node's class table)."""
    table = tmp_path / "classes.yaml"
    table.write_text(yaml.safe_dump({"unknown_id": 255, "classes": {0: {"soil": "drift", "confidence": 0.9},
                                                                     1: {"soil": "cloddy", "confidence": 0.7}}}))
    ids = np.zeros((30, 40), dtype=np.uint8)
    ids[:, 20:] = 1
    ids[0, 0] = 255
    grid = SoilMap(ids, 2.0, (-40.0, -30.0), {**CLASSES, 9: SoilClass("mixed", 1.0)} if bad else CLASSES)
    if bad:
        ids[5, 5] = 9  # not in the node's class table
        grid = grid.with_ids(ids)
    node = Node("soil_map_publisher", context=ros_context)
    publisher = node.create_publisher(OccupancyGrid, "soil_map", MAP_QOS)
    publisher.publish(occupancy_grid_from_soil_map(grid))  # nobody is listening yet
    statuses: list = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(m.status), DIAG_QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    estimator = start("rover_slip_loc.ros.slip_estimator", {"soil_classes_yaml": table})
    try:
        def values() -> dict[str, str]:
            return {kv.key: kv.value for kv in statuses[-1].values} if statuses else {}

        deadline = time.monotonic() + TIMEOUT_S
        while values().get("soil_maps_received") != "1":
            if time.monotonic() > deadline or estimator.poll() is not None:
                pytest.fail(f"the estimator did not report the map: {values()} "
                            f"{estimator.communicate(timeout=20)[1][-2000:] if estimator.poll() is not None else ''}")
            executor.spin_once(timeout_sec=0.05)
        got = values()
        if bad:
            assert got["soil_maps_rejected"] == "1" and got["soil_map"] == "none"
            assert "class id 9 is in 1 cells but has no soil" in got["soil_map_error"]
        else:
            assert got["soil_map"] == "topic /soil_map" and got["soil_map_cells"] == "40x30@2m"
            assert got["soil_maps_rejected"] == "0" and got["soil_map_error"] == "none"
        assert estimator.poll() is None  # still running
        err = stop(estimator)
        assert ("soil map rejected" in err) == bad
    finally:
        if estimator.poll() is None:
            estimator.kill()
            estimator.communicate()
        executor.shutdown()
        node.destroy_node()


def test_map_file_that_does_not_load(ros_context, tmp_path):
    """At start-up, before any measurement: one warning, the single soil, counted in /diagnostics."""
    node = Node("diagnostics_listener", context=ros_context)
    statuses: list = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(m.status), DIAG_QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    missing = tmp_path / "no_such_map.yaml"
    estimator = start("rover_slip_loc.ros.slip_estimator", {"soil_map_yaml": missing})
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not statuses:
            if time.monotonic() > deadline or estimator.poll() is not None:
                pytest.fail("no diagnostics from the estimator")
            executor.spin_once(timeout_sec=0.05)
        got = {kv.key: kv.value for kv in statuses[-1].values}
        assert got["soil_maps_rejected"] == "1" and got["soil_map"] == "none" and got["assumed_soil"] == "drift"
        assert f"cannot read soil map {missing}" in got["soil_map_error"]
        err = stop(estimator)
        warnings = [line for line in err.splitlines() if "soil map rejected" in line]
        assert len(warnings) == 1 and "using the single soil drift" in warnings[0]
    finally:
        if estimator.poll() is None:
            estimator.kill()
            estimator.communicate()
        executor.shutdown()
        node.destroy_node()
