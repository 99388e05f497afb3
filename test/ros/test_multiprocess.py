"""The pipeline as ROS users run it: every node its own process, talking over DDS.

* ``test_launch_arrangement``: simulator, slip_estimator and bag_recorder as separate
  processes with the parameters of ``launch/demo.launch.py`` (a test below checks that the
  launch file starts the same executables with the same parameter names): the bag's
  per-topic counts equal what was published, its estimates equal ``evaluate --rerun`` to
  1e-9, and SIGINT ends every node with exit code 0 and no traceback.
* ``test_bag_player_into_a_separate_estimator``: that bag (the whole traverse) replayed by a
  ``bag_player`` process into a ``slip_estimator`` process, as one burst (``max_in_flight
  0``) and at a high rate, paced (the default): outputs == inputs, equal to the rerun to 1e-9.
* ``test_best_effort_imu``: an IMU published best-effort (SensorDataQoS) reaches an estimator
  started with its default parameters (``imu_qos`` best_effort); SIGTERM ends it with exit code 0.
* ``test_a_rovers_own_joint_names_and_imu_mounting``: an estimator started with a rover's joint
  names and IMU mounting (``-p`` arrays) gives the default stack's estimates.
"""
from __future__ import annotations

import ast
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc import bags
from rover_slip_loc.estimation.inputs import seconds_from_time, yaw_from_quaternion
from rover_slip_loc.estimation.measurement_stream import MeasurementStream
from rover_slip_loc.estimation.parameters import validate
from rover_slip_loc.evaluation.rerun import rerun
from rover_slip_loc.resources import config_path
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimation"))
from test_inputs_imu_mounting import IMU_FRAME, mounted_imu  # noqa: E402 - an IMU mounted rotated
from test_inputs_joint_names import ROBOT_DRIVE, ROBOT_STEER, robot_message  # noqa: E402 - a rover's own joint names
from test_measurement_stream import measurements  # noqa: E402 - the stream tests' deterministic drive

REPO = Path(__file__).resolve().parents[2]
SOIL_ERROR = 0.1
TIMEOUT_S = 90.0  # a loaded 2-core machine: imports, discovery, the whole traverse
SENSOR_TOPICS = ("/joint_states", "/imu/data", "/ground_truth/odom", "/clock")
OUTPUT_TOPICS = ("/odometry/slip_corrected", "/odometry/wheel_imu", "/wheel_slip")

# The arrangement of launch/demo.launch.py: executable -> parameters (the params file first).
ESTIMATOR_PARAMS = {"soil_error": SOIL_ERROR, "use_sim_time": True}
RECORDER_PARAMS = {"output": None, "overwrite": True, "use_sim_time": True}
SIMULATOR_PARAMS = {"seed": 1, "wait_for_subscribers": 2, "exit_at_end": True}
EPOCHS = 661  # the reference traverse's control instants with issue 9's paper vehicle model (11.00 h at 60 s)


def start(module: str, params: dict, params_file: Path | None = None, name: str | None = None) -> subprocess.Popen:
    """``python -m module --ros-args [--params-file F] -p k:=v ...`` (the test's DDS domain)."""
    args = [sys.executable, "-m", module, "--ros-args"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        args += ["-p", f"{key}:={text}"]
    if name:
        args += ["-r", f"__node:={name}"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def wait(process: subprocess.Popen, timeout_s: float = TIMEOUT_S) -> str:
    try:
        _, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
        pytest.fail(f"{process.args[2]} did not exit within {timeout_s} s:\n{err[-3000:]}")
    return err


def stop(process: subprocess.Popen, signum: int = signal.SIGINT) -> str:
    """Send ``signum`` as Ctrl-C / ``ros2 launch`` would; the node must exit 0, no traceback."""
    process.send_signal(signum)
    err = wait(process, 20.0)
    assert process.returncode == 0, err[-3000:]
    assert "Traceback" not in err and "Error" not in err, err[-3000:]
    return err


def rows(messages) -> list[tuple[float, float, float, float]]:
    return [(seconds_from_time(m.header.stamp), m.pose.pose.position.x, m.pose.pose.position.y,
             yaw_from_quaternion(m.pose.pose.orientation)) for m in messages]


def max_diff(estimates, recorded) -> float:
    assert len(estimates) == len(recorded)
    worst = 0.0
    for e, (stamp, x, y, yaw) in zip(estimates, recorded):
        assert e.stamp == pytest.approx(stamp, abs=1e-9)
        worst = max(worst, abs(e.x - x), abs(e.y - y), abs(math.atan2(math.sin(e.psi - yaw), math.cos(e.psi - yaw))))
    return worst


@pytest.fixture(scope="module")
def launched(tmp_path_factory) -> dict:
    """Run the launch arrangement once on the whole reference traverse."""
    out = tmp_path_factory.mktemp("launch") / "demo"
    estimator = start("rover_slip_loc.ros.slip_estimator", ESTIMATOR_PARAMS, config_path("slip_estimator.yaml"))
    recorder = start("rover_slip_loc.ros.bag_recorder", {**RECORDER_PARAMS, "output": out})
    simulator = start("rover_sim.apps.simulator_node", SIMULATOR_PARAMS)
    started = time.monotonic()
    try:
        sim_err = wait(simulator)
        assert simulator.returncode == 0, sim_err[-3000:]
        time.sleep(1.0)  # the last outputs and diagnostics reach the recorder
        recorder_err, estimator_err = stop(recorder), stop(estimator)
    finally:
        for p in (estimator, recorder, simulator):
            if p.poll() is None:
                p.kill()
                p.communicate()
    return {"bag": out, "simulator": sim_err, "recorder": recorder_err, "estimator": estimator_err,
            "wall_s": time.monotonic() - started}


@pytest.fixture(scope="module")
def reference(launched) -> dict:
    """``evaluate --rerun`` of the launch bag (the offline estimates)."""
    return rerun(launched["bag"], soil_error=SOIL_ERROR)


def test_launch_arrangement(launched, reference):
    out = launched["bag"]
    published = int(launched["simulator"].split("traverse published: ")[1].split()[0])
    assert published == EPOCHS
    counts = bags.message_counts(out)
    for topic in SENSOR_TOPICS + OUTPUT_TOPICS:
        assert counts[topic] == published, (topic, counts)
    assert counts["/diagnostics"] >= published  # one per measurement (no rejection), and one a second
    for topic in OUTPUT_TOPICS[:2]:
        recorded = rows(m for _, _, m in bags.read_messages(out, [topic]))
        assert max_diff(reference[topic.lstrip("/")], recorded) < 1e-9, topic


def _launch_nodes() -> dict[str, set[str]]:
    """executable -> parameter names given by launch/demo.launch.py (its Node(...) calls)."""
    tree = ast.parse((REPO / "launch" / "demo.launch.py").read_text())
    nodes = {}
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node":
            kw = {k.arg: k.value for k in call.keywords}
            names = {key.value for d in kw["parameters"].elts if isinstance(d, ast.Dict) for key in d.keys}
            nodes[kw["executable"].value] = names
    return nodes


def test_launch_file_matches_the_arrangement():
    assert _launch_nodes() == {
        "slip_estimator": set(ESTIMATOR_PARAMS),
        "bag_recorder": set(RECORDER_PARAMS),
        "simulator": set(SIMULATOR_PARAMS),
    }


class Listener:
    """The test's own node: collects the estimator's slip-corrected odometry."""

    def __init__(self, context):
        self.node = Node("multiprocess_listener", context=context)
        self.got: list[Odometry] = []
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(Odometry, "odometry/slip_corrected", self.got.append, qos)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin_until(self, condition, timeout_s: float, what: str, processes=()):
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                errs = [p.communicate(timeout=1)[1][-2000:] if p.poll() is not None else "(running)" for p in processes]
                pytest.fail(f"timed out waiting for {what}; {len(self.got)} outputs; {errs}")
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.mark.parametrize("player_params", [
    {"max_in_flight": 0},  # as fast as possible: the whole traverse in one burst
    {"rate": 100000.0},  # 1667 epochs per wall second, and paced by the estimator's answers (default)
], ids=["burst", "rate_and_paced"])
def test_bag_player_into_a_separate_estimator(launched, reference, ros_context, player_params):
    bag = launched["bag"]
    reference = reference["odometry/slip_corrected"]
    listener = Listener(ros_context)
    # A burst (max_in_flight 0) outruns a best-effort subscription (the default imu_qos, for a
    # SensorDataQoS driver): replaying a bag as fast as possible needs imu_qos reliable.
    burst = player_params.get("max_in_flight") == 0
    estimator = start("rover_slip_loc.ros.slip_estimator", {"soil_error": SOIL_ERROR, **({"imu_qos": "reliable"} if burst else {})})
    player = None
    try:
        # the listener is there before anything is played (the player waits for the estimator)
        listener.spin_until(lambda: listener.node.count_publishers("odometry/slip_corrected") > 0, 30.0, "the estimator",
                            [estimator])
        player = start("rover_slip_loc.ros.bag_player",
                       {"bag": bag, "topics": "['/joint_states','/imu/data']", **player_params})
        listener.spin_until(lambda: player.poll() is not None and len(listener.got) >= len(reference), TIMEOUT_S,
                            "the replayed estimates", [estimator, player])
        err = wait(player)
        assert player.returncode == 0 and "finished" in err, err[-2000:]
        for _ in range(10):  # nothing more than the inputs
            listener.executor.spin_once(timeout_sec=0.05)
        stop(estimator)
    finally:
        listener.close()
        for p in (estimator, player):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    assert len(listener.got) == len(reference) == EPOCHS
    assert max_diff(reference, rows(listener.got)) < 1e-9


def test_best_effort_imu(ros_context):
    """A SensorDataQoS (best-effort) IMU driver and a reliable joint_states publisher both
    connect with the default parameters."""
    listener = Listener(ros_context)
    js_pub = listener.node.create_publisher(JointState, "joint_states", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    imu_pub = listener.node.create_publisher(Imu, "imu/data", qos_profile_sensor_data)
    estimator = start("rover_slip_loc.ros.slip_estimator", {})
    try:
        listener.spin_until(lambda: imu_pub.get_subscription_count() > 0 and js_pub.get_subscription_count() > 0,
                            30.0, "the estimator's subscriptions", [estimator])
        ms = measurements(20, start=60.0)
        # Discovery is matched on the publisher's side before the estimator's reader has matched
        # the writer, and a best-effort sample sent in between is gone (as the QoS allows). So the
        # first pair is re-sent until it is answered (a repeat of a used stamp is only counted);
        # after that every pair must be answered at the first try.
        first_js, first_imu = joint_state_from_measurement(ms[0]), imu_from_measurement(ms[0])
        deadline = time.monotonic() + 20.0
        while not listener.got:
            assert time.monotonic() < deadline, "the estimator never answered the first best-effort pair"
            js_pub.publish(first_js)
            imu_pub.publish(first_imu)
            listener.spin_for(0.5)
        for k, m in enumerate(ms[1:], start=1):
            js_pub.publish(joint_state_from_measurement(m))
            imu_pub.publish(imu_from_measurement(m))
            listener.spin_until(lambda: len(listener.got) > k, 10.0, f"output {k}", [estimator])
        stop(estimator, signal.SIGTERM)
    finally:
        listener.close()
        if estimator.poll() is None:
            estimator.kill()
            estimator.communicate()
    assert [seconds_from_time(o.header.stamp) for o in listener.got] == [m.stamp for m in ms]


def test_a_rovers_own_joint_names_and_imu_mounting(ros_context):
    """An estimator process started with a rover's joint names and IMU mounting (``-p`` arrays):
    joint_states renamed, with extra joints, shuffled; the IMU upside down and yawed in its own
    frame; one IMU message in another frame. The outputs are the default stack's (the stream
    in-process on the default messages), the stray is counted wrong_frame in /diagnostics."""
    rpy = [180.0, 0.0, 90.0]
    ms = measurements(6, start=60.0)
    expected = []
    reference = MeasurementStream.from_parameters(validate({})[0])
    for m in ms:
        reference.add_joint_state(joint_state_from_measurement(m))
        expected.extend(slip for slip, _ in reference.add_imu(imu_from_measurement(m)).outputs)
    listener = Listener(ros_context)
    diagnostics: list[DiagnosticArray] = []
    listener.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    js_pub = listener.node.create_publisher(JointState, "joint_states", reliable)
    imu_pub = listener.node.create_publisher(Imu, "imu/data", reliable)
    estimator = start("rover_slip_loc.ros.slip_estimator", {"drive_joints": list(ROBOT_DRIVE), "steer_joints": list(ROBOT_STEER),
                                                            "imu_frame": IMU_FRAME, "imu_rotation_rpy_deg": rpy,
                                                            "imu_qos": "reliable"})  # nothing lost while discovery completes
    rng = np.random.default_rng(4)
    try:
        listener.spin_until(lambda: imu_pub.get_subscription_count() > 0 and js_pub.get_subscription_count() > 0,
                            30.0, "the estimator's subscriptions", [estimator])
        imu_pub.publish(imu_from_measurement(ms[0]))  # in base_link, not the IMU's frame: counted, skipped
        for k, m in enumerate(ms):
            js_pub.publish(robot_message(joint_state_from_measurement(m), rng))
            imu_pub.publish(mounted_imu(m, rpy))
            listener.spin_until(lambda: len(listener.got) > k, 10.0, f"output {k}", [estimator])

        def counted() -> dict[str, str]:
            values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values} if diagnostics else {}
            return values if values.get("measurements_used") == str(len(ms)) else {}
        listener.spin_until(lambda: bool(counted()), 10.0, "the last diagnostics", [estimator])
        stop(estimator)
    finally:
        listener.close()
        if estimator.poll() is None:
            estimator.kill()
            estimator.communicate()
    assert counted()["rejected_wrong_frame"] == "1" and counted()["rejected_total"] == "1"
    assert max_diff(expected, rows(listener.got)) < 1e-9
