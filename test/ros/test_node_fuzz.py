"""The slip_estimator as its own process under >= 10,000 mutated messages (issue 18).

Valid pairs of a drive interleaved with mutated copies (values: subnormal, huge finite,
non-finite, spun-back wheels; lengths; names; stamps: 0, back, ahead, another epoch's; also
mutated pairs on both topics at once), published over DDS to a separate ``slip_estimator``
process. Every odometry it publishes must hold finite numbers and a symmetric PSD 6x6 pose and
twist covariance, and its ``/diagnostics`` must account for every message: used (two per
measurement), rejected by reason, or pending.
"""
from __future__ import annotations

import copy
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimation"))
from test_measurement_stream import FUZZ_SEED, fuzz_messages  # noqa: E402 - the stream fuzz's messages
from test_multiprocess import start, stop  # noqa: E402

EPOCHS = 320
TIMEOUT_S = 240.0


PLANAR = [0, 1, 5]  # REP 105 rows of (x, y, yaw) and (u, v, r); the others carry a large unobserved variance


def _covariance_ok(values) -> bool:
    """Finite, symmetric, the planar block PSD, the unobserved rows uncorrelated and positive
    (the blocks apart: one eigen-solve of 1e6 next to 1e-18 would be round-off)."""
    c = np.asarray(values, dtype=float).reshape(6, 6)
    other = [2, 3, 4]
    return bool(np.all(np.isfinite(c)) and np.array_equal(c, c.T)
                and np.linalg.eigvalsh(c[np.ix_(PLANAR, PLANAR)])[0] >= 0.0
                and np.all(np.diag(c)[other] > 0.0) and not np.any(c[np.ix_(other, PLANAR)]))


def test_the_node_under_fuzz_publishes_only_covariances_and_counts_every_message(ros_context):
    messages = fuzz_messages(np.random.default_rng(FUZZ_SEED + 2), EPOCHS)
    assert len(messages) >= 10_000
    node = Node("fuzz_publisher", context=ros_context)
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {"js": node.create_publisher(JointState, "joint_states", qos), "imu": node.create_publisher(Imu, "imu/data", qos)}
    latched = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    odometry: list[Odometry] = []
    diagnostics: list[dict[str, str]] = []
    for topic in ("odometry/slip_corrected", "odometry/wheel_imu"):
        node.create_subscription(Odometry, topic, odometry.append, latched)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: diagnostics.append({kv.key: kv.value for kv in m.status[0].values}), latched)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    # reliable both ways: this test counts every message (the default best-effort IMU may drop)
    estimator = start("rover_slip_loc.ros.slip_estimator", {"imu_qos": "reliable"})
    deadline = time.monotonic() + TIMEOUT_S

    def received() -> int:
        d = diagnostics[-1] if diagnostics else {}
        return int(d.get("joint_states_received", 0)) + int(d.get("imu_received", 0))

    def spin_until(condition, what: str) -> None:
        while not condition():
            if time.monotonic() > deadline or estimator.poll() is not None:
                pytest.fail(f"{what}: {received()} of {len(messages)} received; estimator exit {estimator.poll()}")
            executor.spin_once(timeout_sec=0.02)

    try:
        spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), "discovery")
        # A writer matches before the reader does, and what it sends in between is gone: probe with
        # a message the node counts (bad_stamp) until its diagnostics show one arrived on each topic.
        probes = 0
        while int((diagnostics[-1] if diagnostics else {}).get("rejected_bad_stamp", 0)) < 2:
            for topic, msg in messages[-2:]:  # the last epoch's valid pair
                probe = copy.deepcopy(msg)
                probe.header.stamp.sec = -1
                pubs[topic].publish(probe)
                probes += 1
            deadline_probe = time.monotonic() + 0.5
            while time.monotonic() < deadline_probe:
                executor.spin_once(timeout_sec=0.02)
            spin_until(lambda: True, "the first probe")
        for start_index in range(0, len(messages), 100):  # paced: never more than 100 in flight
            for topic, msg in messages[start_index:start_index + 100]:
                pubs[topic].publish(msg)
            sent = probes + min(start_index + 100, len(messages))
            spin_until(lambda: received() >= sent, "the estimator's diagnostics")
        stop(estimator)
    finally:
        executor.shutdown()
        node.destroy_node()
        if estimator.poll() is None:
            estimator.kill()
            estimator.communicate()
    last = diagnostics[-1]
    used, rejected, pending = int(last["measurements_used"]), int(last["rejected_total"]), int(last["pending"])
    assert received() == len(messages) + probes
    assert int(last["samples_used"]) + rejected + pending == len(messages) + probes
    # every period used or refused with its messages counted (a mutated message that came first
    # is its period's sample: see the stream's fuzz test)
    assert used + int(last["periods_refused"]) >= 0.9 * EPOCHS and used >= 0.5 * EPOCHS
    assert last["rejected_estimator_failure"] == "0"
    assert len(odometry) >= 2 * used
    for odom in odometry:
        p, t = odom.pose.pose, odom.twist.twist
        assert all(math.isfinite(v) for v in (p.position.x, p.position.y, p.orientation.z, p.orientation.w,
                                              t.linear.x, t.linear.y, t.angular.z))
        assert _covariance_ok(odom.pose.covariance) and _covariance_ok(odom.twist.covariance)
