"""ROS conventions of the nodes: parameters as `ros2 param` sees them (describe, set, dump and
a restart from the dump), one-line errors for bad params files (exit 2), `--help` on every
executable, and TF."""
from __future__ import annotations

import math
import os
import select
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from rover_slip_loc.estimation.parameters import DEFAULTS, SCHEMA
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement
from rover_slip_loc.ros.slip_estimator import SlipEstimatorNode

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimation"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_measurement_stream import measurements  # noqa: E402 - the stream tests' deterministic drive

BIN = Path(sys.executable).parent
EXECUTABLES = ("slip_estimator", "simulator", "bag_recorder", "bag_player", "demo", "evaluate", "reproduce",
               "localization_study", "localization_campaign", "model_demo", "wheel_forces", "orbital_map", "localization_sweep")
TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
         float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
ARRAY_TYPES = {float: ParameterType.PARAMETER_DOUBLE_ARRAY, str: ParameterType.PARAMETER_STRING_ARRAY}


def call(executor, client, request, spin_until):
    spin_until(executor, client.service_is_ready, what=f"service {client.srv_name}")
    future = client.call_async(request)
    spin_until(executor, future.done, what=f"{client.srv_name} reply")
    return future.result()


def value_of(v: ParameterValue):
    return {ParameterType.PARAMETER_BOOL: v.bool_value, ParameterType.PARAMETER_INTEGER: v.integer_value,
            ParameterType.PARAMETER_DOUBLE: v.double_value, ParameterType.PARAMETER_STRING: v.string_value,
            ParameterType.PARAMETER_DOUBLE_ARRAY: list(v.double_array_value),
            ParameterType.PARAMETER_STRING_ARRAY: list(v.string_array_value)}[v.type]


def dump(executor, peer, node_name, spin_until) -> dict:
    """What `ros2 param dump /node` prints: list_parameters + get_parameters, as YAML data."""
    names = call(executor, peer.create_client(ListParameters, f"/{node_name}/list_parameters"),
                 ListParameters.Request(), spin_until).result.names
    values = call(executor, peer.create_client(GetParameters, f"/{node_name}/get_parameters"),
                  GetParameters.Request(names=names), spin_until).values
    return {f"/{node_name}": {"ros__parameters": {n: value_of(v) for n, v in zip(names, values)}}}


GIVEN = {"soil_error": 0.1, "imu_rotation_rpy_deg": (180.0, 0.0, 90.0),
         "drive_joints": ("fl_drive", "fr_drive", "ml_drive", "mr_drive", "rl_drive", "rr_drive")}
"""Values given to the node whose dump is restarted from (arrays too)."""


def test_param_describe_set_dump_and_restart(ros_context, spin_until, tmp_path):
    node = SlipEstimatorNode(context=ros_context, parameter_overrides=[Parameter(k, value=list(v) if isinstance(v, tuple) else v)
                                                                       for k, v in GIVEN.items()])
    peer = Node("param_peer", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    restarted = None
    try:
        # describe: every parameter of the schema with its type, description, range, read-only
        described = call(executor, peer.create_client(DescribeParameters, "/slip_estimator/describe_parameters"),
                         DescribeParameters.Request(names=[s.name for s in SCHEMA]), spin_until).descriptors
        for spec, d in zip(SCHEMA, described):
            ros_type = (ARRAY_TYPES if spec.length else TYPES)[spec.type]
            assert (d.name, d.type, d.description, d.read_only) == (spec.name, ros_type, spec.description, True)
            assert d.additional_constraints == f"allowed: {spec.allowed}"
            if spec.length:
                assert not d.floating_point_range and not d.integer_range  # ROS ranges bound single numbers
            elif spec.type is float:
                assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (spec.low, spec.high)
            elif spec.type is int:
                assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (spec.low, spec.high)
        # set: refused, and the value stays
        request = SetParameters.Request(parameters=[ParameterMsg(
            name="soil_error", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.3))])
        result = call(executor, peer.create_client(SetParameters, "/slip_estimator/set_parameters"), request, spin_until).results[0]
        assert not result.successful and "read-only" in result.reason
        assert node.get_parameter("soil_error").value == 0.1
        # dump: every value (nothing left unset), then a node started from the dump is the same
        dumped = dump(executor, peer, "slip_estimator", spin_until)
        values = dumped["/slip_estimator"]["ros__parameters"]
        assert {s.name for s in SCHEMA} <= set(values) and values["soil_error"] == 0.1
        path = tmp_path / "dump.yaml"
        path.write_text(yaml.safe_dump(dumped))
        before, soil = node.params, node.soil
        executor.remove_node(node)
        node.destroy_node()
        node = None
        restarted = SlipEstimatorNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])
        assert restarted.startup_warnings == []  # the dump's use_sim_time etc. are known keys
        assert restarted.params == before == {**DEFAULTS, **GIVEN}
        assert restarted.soil == soil and soil.name == "drift+10%"
    finally:
        executor.shutdown()
        for n in (node, peer, restarted):
            if n is not None:
                n.destroy_node()


@pytest.mark.parametrize("line, expected", [  # (more values: test/estimation/test_parameters.py)
    ("soil_error: .nan", "soil_error = nan: allowed is a finite float"),
    ("soil_error: '0.1'", "soil_error = '0.1': allowed is a finite float in [-0.9, 0.9]"),  # quoted: a string
    ("soil_error: 1", "soil_error = 1: allowed is a finite float in [-0.9, 0.9]"),  # an int is its float, then checked
])
def test_bad_params_file_one_line_exit_2(tmp_path, line, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(f"slip_estimator:\n  ros__parameters:\n    {line}\n")
    run = subprocess.run([sys.executable, "-m", "rover_slip_loc.ros.slip_estimator", "--ros-args", "--params-file", str(path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    lines = [x for x in run.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    assert f"[slip_estimator]: {expected}" in lines[0] and "FATAL" in lines[0], lines[0]


def test_unknown_key_is_a_warning_and_the_node_starts(ros_context, tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text("slip_estimator:\n  ros__parameters:\n    soil_eror: 0.1\n")
    warned = []
    node = SlipEstimatorNode(context=ros_context, ros_args=["slip_estimator", "--ros-args", "--params-file", str(path)])
    try:
        warned = [w for w in node.startup_warnings if "'soil_eror'" in w]
        assert len(warned) == 1 and node.params["soil_error"] == 0.0
    finally:
        node.destroy_node()


def _console_scripts() -> dict:
    from importlib.metadata import distribution

    return {ep.name: ep for ep in distribution("rover_slip_loc").entry_points if ep.group == "console_scripts"}


def test_every_executable_has_help(monkeypatch, capsys):
    """`--help` prints usage and exits 0 without starting anything (no ROS context, no node),
    for every console script (called in-process, as its wrapper calls it)."""
    import rclpy

    scripts = _console_scripts()
    assert set(EXECUTABLES) == set(scripts)
    monkeypatch.setattr(rclpy, "init", lambda *a, **k: pytest.fail("--help started rclpy"))
    for name, entry in sorted(scripts.items()):
        monkeypatch.setattr(sys, "argv", [name, "--help"])
        try:
            status = entry.load()([name, "--help"]) if name in ("slip_estimator", "simulator", "bag_recorder", "bag_player") \
                else entry.load()(["--help"])
        except SystemExit as exc:  # argparse's --help
            status = exc.code
        out = capsys.readouterr().out
        assert status in (0, None), name
        assert out.startswith("usage:") and name in out.splitlines()[0], (name, out[:200])


def test_help_as_a_process_starts_nothing():
    run = subprocess.run([str(BIN / "slip_estimator"), "--help", "--ros-args", "-p", "soil_error:=0.1"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stdout.startswith("usage: slip_estimator") and run.stderr == ""


# -- TF ------------------------------------------------------------------------------------------


class RecordingBroadcaster:
    def __init__(self, node=None):
        self.sent = []

    def sendTransform(self, transform):  # noqa: N802 - tf2_ros's name
        self.sent.append(transform)


def test_tf_odom_to_base_link_from_the_slip_corrected_estimate(ros_context):

    broadcaster = RecordingBroadcaster()
    node = SlipEstimatorNode(context=ros_context, tf_broadcaster=broadcaster)
    try:
        outputs = []
        for m in measurements(4):
            step = node.stream.add_joint_state(joint_state_from_measurement(m))
            step = node.stream.add_imu(imu_from_measurement(m))
            node._publish(step.outputs)  # the subscription callback's path
            outputs.append(step.estimates[0])
        assert len(broadcaster.sent) == 4
        for t, e in zip(broadcaster.sent, outputs):
            assert (t.header.frame_id, t.child_frame_id) == ("odom", "base_link")
            assert t.header.stamp.sec == int(e.stamp) and (t.transform.translation.x, t.transform.translation.y) == (e.x, e.y)
            q = t.transform.rotation
            assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) == pytest.approx(math.atan2(math.sin(e.psi), math.cos(e.psi)))
    finally:
        node.destroy_node()


def test_tf_broadcaster_where_tf2_ros_is_and_is_not(ros_context, monkeypatch):
    fake = types.ModuleType("tf2_ros")
    fake.TransformBroadcaster = RecordingBroadcaster
    monkeypatch.setitem(sys.modules, "tf2_ros", fake)
    node = SlipEstimatorNode(context=ros_context)
    assert isinstance(node.tf_broadcaster, RecordingBroadcaster)
    node.destroy_node()
    monkeypatch.setitem(sys.modules, "tf2_ros", None)  # not installed: import fails
    node = SlipEstimatorNode(context=ros_context)
    assert node.tf_broadcaster is None and any("tf2_ros is not importable" in n for n in node.startup_notes)
    node.destroy_node()
    node = SlipEstimatorNode(context=ros_context, parameter_overrides=[Parameter("publish_tf", value=False)])
    assert node.tf_broadcaster is None and node.startup_notes == []
    node.destroy_node()


# -- signals -------------------------------------------------------------------------------------


def _wait_for_line(process: subprocess.Popen, text: str, timeout_s: float = 60.0) -> str:
    """Read the process's stderr until a line holds ``text`` (the node is up)."""
    seen = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([process.stderr], [], [], 0.5)
        if ready:
            line = process.stderr.readline()
            if not line and process.poll() is not None:
                break
            seen.append(line)
            if text in line:
                return "".join(seen)
    process.kill()
    pytest.fail(f"no {text!r} from {process.args}: {''.join(seen)[-2000:]}")


@pytest.mark.parametrize("module, up, signum", [
    ("rover_sim.apps.simulator_node", "epochs over", signal.SIGINT),
    ("rover_slip_loc.ros.bag_player", "playing", signal.SIGTERM),
], ids=["simulator-SIGINT", "bag_player-SIGTERM"])  # slip_estimator, bag_recorder: test_multiprocess
def test_signals_end_a_node_with_exit_0(tmp_path, module, up, signum):
    args = [sys.executable, "-m", module, "--ros-args"]
    if module.endswith("bag_player"):
        from test_bag_nodes import write_joint_state_bag  # noqa: PLC0415 - the bag tests' helper

        write_joint_state_bag(tmp_path / "bag", 3)
        args += ["-p", f"bag:={tmp_path / 'bag'}"]  # waits for a subscriber (the default)
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=dict(os.environ, PYTHONUNBUFFERED="1"))
    seen = _wait_for_line(process, up)
    process.send_signal(signum)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 0, seen + err
    assert "Traceback" not in err and "Error" not in err, err


# -- pacing --------------------------------------------------------------------------------------


def test_simulator_keeps_at_most_max_in_flight_epochs_unanswered(ros_context, spin_until):
    """A stand-in estimator that answers only when told: the simulator stops at the window."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, JointState

    from rover_sim.apps.simulator_node import SimulatorNode

    sim = SimulatorNode(context=ros_context, parameter_overrides=[Parameter("max_in_flight", value=4)])
    peer = Node("stand_in_estimator", context=ros_context)
    received = []
    peer.create_subscription(JointState, "joint_states", received.append, 1000)
    peer.create_subscription(Imu, "imu/data", lambda _m: None, 1000)
    peer.create_subscription(Odometry, "ground_truth/odom", lambda _m: None, 1000)
    answers = peer.create_publisher(Odometry, "odometry/slip_corrected", 1000)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(peer)
    try:
        spin_until(executor, lambda: len(received) >= 4, what="the first window")
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert sim.index == 4 and len(received) == 4  # nothing answered: nothing more
        for _ in range(3):
            answers.publish(Odometry())
        spin_until(executor, lambda: len(received) >= 7, what="three more epochs")
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert sim.index == 7
    finally:
        executor.shutdown()
        sim.destroy_node()
        peer.destroy_node()


def test_parameter_values_from_a_command_line(tmp_path):
    """What the node validates before rclpy applies it: params files (its sections, wildcard
    first), then -p, in order; a renamed node reads its new name's section."""
    from rover_slip_loc.ros.run import parameter_values_from_args

    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    input_depth: 4\nslip_estimator:\n  ros__parameters:\n    soil_error: 0.2\n"
                    "other:\n  ros__parameters:\n    soil_error: 0.5\n")
    args = ["slip_estimator", "--help", "--ros-args", "--params-file", str(path), "-p", "soil_error:=0.1",
            "-p", "other:input_depth:=9", "-p", "imu_qos:=reliable", "--", "--ros-args", "-p", "publish_tf:=false"]
    assert parameter_values_from_args(args, "slip_estimator") == {
        "input_depth": 4, "soil_error": 0.1, "imu_qos": "reliable", "publish_tf": False}
    renamed = parameter_values_from_args(["x", "--ros-args", "-r", "__node:=other", "--params-file", str(path)], "slip_estimator")
    assert renamed == {"input_depth": 4, "soil_error": 0.5}
    assert parameter_values_from_args(["slip_estimator", "-p", "soil_error:=0.1"], "slip_estimator") == {}  # not ROS args
