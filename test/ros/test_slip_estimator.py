"""The slip_estimator node in-process: topic contract, the library's numbers, bad input, resets."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.estimation.estimators import DeadReckoning, Measurement, SlipCorrectedOdometry
from rover_slip_loc.ros.slip_estimator import SlipEstimatorNode
from rover_slip_loc.estimation.inputs import DRIVE_JOINTS, seconds_from_time, yaw_from_quaternion
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimation"))
from test_inputs_imu_mounting import IMU_FRAME, mounted_imu  # noqa: E402 - an IMU mounted rotated
from test_inputs_joint_names import ROBOT_DRIVE, ROBOT_STEER, robot_message  # noqa: E402 - a rover's own joint names

QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
INITIAL = (5.0, -3.0, 30.0)  # x [m], y [m], heading [deg]


def measurements(n: int, start: float = 0.0) -> list[Measurement]:
    """Driving on a gentle cross slope with a slow turn (deterministic, slightly noisy)."""
    rng = np.random.default_rng(7)
    out = []
    heading = math.radians(INITIAL[2])
    for k in range(n):
        yaw_rate = 2e-4
        heading += 60.0 * yaw_rate if k else 0.0
        out.append(Measurement(
            stamp=start + 60.0 * k,
            wheel_rates=0.08 + 0.002 * rng.standard_normal(6),
            steer=np.array([0.05, 0.05, 0.0, 0.0, -0.05, -0.05]),
            yaw_rate=yaw_rate + 1e-6 * rng.standard_normal(),
            heading=heading + 1e-4 * rng.standard_normal(),
            specific_force=np.array([0.2, 0.1, 3.70]),
        ))
    return out


class Harness:
    def __init__(self, context, spin_until, overrides=()):
        self.node = SlipEstimatorNode(context=context, parameter_overrides=[
            Parameter("initial_x_m", value=INITIAL[0]),
            Parameter("initial_y_m", value=INITIAL[1]),
            Parameter("initial_heading_deg", value=INITIAL[2]),
            Parameter("warn_throttle_s", value=60.0),
            *overrides,
        ])
        self.test = SlipEstimatorNode.__mro__[1]("estimator_test_peer", context=context)
        self.js_pub = self.test.create_publisher(JointState, "joint_states", QOS)
        self.imu_pub = self.test.create_publisher(Imu, "imu/data", QOS)
        self.got: dict[str, list] = {"slip": [], "dr": [], "wheel_slip": [], "diag": []}
        for key, cls, topic in (("slip", Odometry, "odometry/slip_corrected"), ("dr", Odometry, "odometry/wheel_imu"),
                                ("wheel_slip", JointState, "wheel_slip"), ("diag", DiagnosticArray, "/diagnostics")):
            self.test.create_subscription(cls, topic, lambda m, key=key: self.got[key].append(m), QOS)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.test)
        self.spin_until = spin_until
        pubs = (self.js_pub, self.imu_pub, self.node.slip_odom_pub, self.node.dr_odom_pub, self.node.slip_pub, self.node.diag_pub)
        spin_until(self.executor, lambda: all(p.get_subscription_count() >= 1 for p in pubs), what="discovery")

    def send(self, js=None, imu=None, expect_odom=True):
        """Publish and spin until the node answered: odometry (True), diagnostics (False) or,
        for a message that is only buffered (None), until the node received it."""
        n_odom, n_diag = len(self.got["slip"]), len(self.got["diag"])
        n_in = self.node.counts["joint_states_received"] + self.node.counts["imu_received"]
        n_sent = (js is not None) + (imu is not None)
        if js is not None:
            self.js_pub.publish(js)
        if imu is not None:
            self.imu_pub.publish(imu)
        if expect_odom:
            self.spin_until(self.executor, lambda: len(self.got["slip"]) > n_odom and len(self.got["dr"]) > n_odom
                            and len(self.got["wheel_slip"]) > n_odom, what="odometry")
        elif expect_odom is None:
            counts = self.node.counts
            self.spin_until(self.executor, lambda: counts["joint_states_received"] + counts["imu_received"] >= n_in + n_sent,
                            what="reception")
        else:
            # the diagnostics that counted these messages (not a periodic one from before them)
            self.spin_until(self.executor, lambda: len(self.got["diag"]) > n_diag and self._diag_received() >= n_in + n_sent,
                            what="diagnostics")
        # drain whatever else is due (e.g. the diagnostics after the odometry)
        for _ in range(3):
            self.executor.spin_once(timeout_sec=0.01)

    def send_measurement(self, m, expect_odom=True):
        self.send(joint_state_from_measurement(m), imu_from_measurement(m), expect_odom)

    def _diag_received(self) -> int:
        d = self.diagnostics()
        return int(d["joint_states_received"]) + int(d["imu_received"])

    def diagnostics(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.got["diag"][-1].status[0].values}

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.test.destroy_node()


@pytest.fixture
def harness(ros_context, spin_until):
    h = Harness(ros_context, spin_until)
    yield h
    h.close()


def assert_all_finite(h: Harness):
    for odom in h.got["slip"] + h.got["dr"]:
        p, t = odom.pose.pose, odom.twist.twist
        values = [p.position.x, p.position.y, p.orientation.z, p.orientation.w, t.linear.x, t.linear.y, t.angular.z,
                  *odom.pose.covariance, *odom.twist.covariance]
        assert all(math.isfinite(v) for v in values)
    for js in h.got["wheel_slip"]:
        assert all(math.isfinite(v) for v in js.effort)


def test_contract_and_library_numbers(harness):
    ms = measurements(6)
    rover = load_rover()
    pose = (INITIAL[0], INITIAL[1], math.radians(INITIAL[2]))
    lib_slip, lib_dr = SlipCorrectedOdometry(rover, load_soil("drift"), pose), DeadReckoning(rover, pose)
    for m in ms:
        harness.send_measurement(m)
    assert len(harness.got["slip"]) == len(ms)
    traces = []
    for m, odom_slip, odom_dr, wheel_slip in zip(ms, harness.got["slip"], harness.got["dr"], harness.got["wheel_slip"]):
        for odom, est in ((odom_slip, lib_slip.step(m)), (odom_dr, lib_dr.step(m))):
            assert isinstance(odom, Odometry)
            assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
            assert seconds_from_time(odom.header.stamp) == m.stamp
            assert odom.pose.pose.position.x == pytest.approx(est.x, abs=1e-9)
            assert odom.pose.pose.position.y == pytest.approx(est.y, abs=1e-9)
            assert yaw_from_quaternion(odom.pose.pose.orientation) == pytest.approx(math.atan2(math.sin(est.psi), math.cos(est.psi)), abs=1e-9)
            assert odom.twist.twist.linear.x == pytest.approx(est.u, abs=1e-9)
            assert odom.twist.twist.linear.y == pytest.approx(est.v, abs=1e-9)
            assert odom.twist.twist.angular.z == pytest.approx(est.yaw_rate, abs=1e-12)
            cov = np.array(odom.pose.covariance).reshape(6, 6)
            np.testing.assert_allclose(cov[np.ix_([0, 1, 5], [0, 1, 5])], est.covariance, rtol=0, atol=1e-12)
            assert np.all(np.diag(cov) > 0) and np.all(np.diag(np.array(odom.twist.covariance).reshape(6, 6)) > 0)
        assert list(wheel_slip.name) == list(DRIVE_JOINTS)
        np.testing.assert_allclose(wheel_slip.effort, lib_slip.estimate.slip, rtol=0, atol=1e-9)
        traces.append(np.array(odom_slip.pose.covariance)[[0, 7]].sum())
    assert all(b > a for a, b in zip(traces[1:], traces[2:]))  # growing once moving
    assert harness.got["slip"][-1].pose.pose.position.x != pytest.approx(harness.got["dr"][-1].pose.pose.position.x, abs=1e-6)
    d = harness.diagnostics()
    assert d["measurements_used"] == "6" and d["rejected_total"] == "0"
    assert harness.got["diag"][-1].status[0].level == DiagnosticStatus.OK
    assert float(d["mean_slip"]) > 0.0


def _bad_js(m, corrupt):
    js = joint_state_from_measurement(m)
    corrupt(js)
    return js


def test_bad_inputs_skipped_and_counted(harness):
    ms = measurements(6)
    harness.send_measurement(ms[0])
    harness.send_measurement(ms[1])
    m2 = ms[2]
    cases = [
        ("non_finite", lambda js: setattr(js, "velocity", [math.inf] + list(js.velocity[1:]))),
        ("unequal_lengths", lambda js: setattr(js, "velocity", list(js.velocity[:11]))),
        ("missing_joint", lambda js: (setattr(js, "name", list(js.name[:11])), setattr(js, "position", list(js.position[:11])),
                                      setattr(js, "velocity", list(js.velocity[:11])))),
        ("duplicate_joint", lambda js: setattr(js, "name", ["wheel_3R_steer"] + list(js.name[1:]))),
    ]
    for reason, corrupt in cases:
        harness.send(_bad_js(m2, corrupt), expect_odom=False)
        assert harness.diagnostics()[f"rejected_{reason}"] == "1", reason
        assert harness.got["diag"][-1].status[0].level == DiagnosticStatus.WARN
    bad_imu = imu_from_measurement(m2)
    bad_imu.linear_acceleration.z = math.inf
    harness.send(imu=bad_imu, expect_odom=False)
    assert harness.diagnostics()["rejected_non_finite"] == "2"
    # repeated and out-of-order stamps
    harness.send(joint_state_from_measurement(ms[1]), expect_odom=False)
    assert harness.diagnostics()["rejected_repeated_stamp"] == "1"
    # an IMU behind its topic's newest, beyond the reorder window (0): late
    harness.send(imu=imu_from_measurement(ms[0]), expect_odom=False)
    assert harness.diagnostics()["rejected_late"] == "1"
    # epoch 2's joint_states never came: no wheel sample lies in (60, 120], so that period merges
    # into the next (periods R2): the one Measurement at 180 s spans (60, 180]; epoch 2's IMU
    # period has no partner (unpaired) and one epoch is counted lost
    harness.send(imu=imu_from_measurement(m2), expect_odom=None)
    harness.send(joint_state_from_measurement(ms[3]), expect_odom=None)
    harness.send(imu=imu_from_measurement(ms[3]))
    d = harness.diagnostics()
    assert d["measurements_used"] == "3" and d["last_stamp_s"] == "180.000" and d["resets"] == "0"
    assert d["lost_epochs"] == "1" and d["pending"] == "0" and d["rejected_total"] == "8" and d["rejected_unpaired"] == "1"
    assert harness.got["diag"][-1].status[0].level == DiagnosticStatus.WARN
    assert len(harness.got["slip"]) == 3
    assert_all_finite(harness)


def test_backward_jump_resets(harness):
    ms = measurements(14)
    for m in ms[:3] + ms[5:8]:  # 0, 60, 120, then a gap to 300, 360, 420 (3 periods: bridged)
        harness.send_measurement(m)
    assert harness.got["slip"][-1].pose.pose.position.x != pytest.approx(INITIAL[0], abs=1e-3)
    n = len(harness.got["slip"])
    # 420 -> 0, then 60: both further back than max_bridged_gap_periods (5 periods) from 420
    harness.send_measurement(ms[0], expect_odom=None)  # the bag looped? one pair cannot tell
    assert len(harness.got["slip"]) == n and harness.node.stream.pending == 2
    harness.send_measurement(ms[1])  # the next pair follows it: the jump persists, a reset
    harness.spin_until(harness.executor, lambda: len(harness.got["slip"]) == n + 2 and harness.diagnostics()["resets"] == "1",
                       what="both outputs and their diagnostics")
    d = harness.diagnostics()
    assert d["resets"] == "1" and d["rejected_total"] == "0" and d["measurements_used"] == "8"
    assert harness.got["diag"][-1].status[0].level == DiagnosticStatus.WARN
    assert "jumped back" in harness.got["diag"][-1].status[0].message
    for key in ("slip", "dr"):
        odom = harness.got[key][n]
        assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == pytest.approx(INITIAL[:2], abs=1e-12)
        assert seconds_from_time(odom.header.stamp) == 0.0
    harness.send_measurement(ms[2])
    assert harness.got["diag"][-1].status[0].level == DiagnosticStatus.OK
    assert_all_finite(harness)


def test_the_robots_joint_names_and_imu_mounting(ros_context, spin_until):
    """Parameters for a real rover's streams: its own joint names (published with extra joints,
    shuffled) and an IMU upside down and yawed in its own frame give the library's numbers; an
    IMU message in another frame is skipped, counted wrong_frame, its warning naming both frames."""
    rpy = (180.0, 0.0, 90.0)
    h = Harness(ros_context, spin_until, overrides=[
        Parameter("drive_joints", value=list(ROBOT_DRIVE)), Parameter("steer_joints", value=list(ROBOT_STEER)),
        Parameter("imu_frame", value=IMU_FRAME), Parameter("imu_rotation_rpy_deg", value=list(rpy))])
    try:
        assert h.node.get_parameter("imu_rotation_rpy_deg").type_ == Parameter.Type.DOUBLE_ARRAY
        assert h.node.get_parameter("drive_joints").type_ == Parameter.Type.STRING_ARRAY
        ms = measurements(4)
        rng = np.random.default_rng(3)
        h.send(robot_message(joint_state_from_measurement(ms[0]), rng), mounted_imu(ms[0], rpy))
        h.send(imu=imu_from_measurement(ms[1]), expect_odom=False)  # in base_link: not the IMU's frame
        d = h.diagnostics()
        assert d["rejected_wrong_frame"] == "1" and d["rejected_total"] == "1"
        status = h.got["diag"][-1].status[0]
        assert status.level == DiagnosticStatus.WARN and "'base_link', but imu_frame is 'imu_link'" in status.message
        for m in ms[1:]:
            h.send(robot_message(joint_state_from_measurement(m), rng), mounted_imu(m, rpy))
        pose = (INITIAL[0], INITIAL[1], math.radians(INITIAL[2]))
        library = SlipCorrectedOdometry(load_rover(), load_soil("drift"), pose)
        for m, odom in zip(ms, h.got["slip"], strict=True):
            est = library.step(m)
            assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == pytest.approx((est.x, est.y), abs=1e-9)
            assert odom.twist.twist.angular.z == pytest.approx(est.yaw_rate, abs=1e-12)
        assert h.diagnostics()["rejected_total"] == "1" and h.got["diag"][-1].status[0].level == DiagnosticStatus.OK
        assert list(h.got["wheel_slip"][-1].name) == list(ROBOT_DRIVE)  # the slip per wheel under the robot's names
    finally:
        h.close()
