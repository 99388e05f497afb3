"""The nodes as their own processes, started with wrong arguments, ROS's float forms, and
interrupted at any moment (rover_slip_loc/ros/run.py, rover_slip_loc/ros/entry.py):

* every wrong params file, ``-p`` or ``--ros-args`` is exit code 2 and one stderr line naming
  it, never a traceback; ``--help`` wins over any of them (exit 0);
* ``8.2e5``, ``-1.0e7``, ``1e-3`` and an integer for a float parameter are that float, read
  back from the running node over its get_parameters service;
* SIGINT at several moments from start-up on (imports included) ends every node with exit
  code 0 and no traceback.

The processes are the console scripts, as ``ros2 run`` starts them; they inherit the test's
ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (test/conftest.py).
"""
from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_node_conventions import _wait_for_line  # noqa: E402 - the process start-up helper of the node tests

BIN = Path(sys.executable).parent
NODES = ("slip_estimator", "simulator", "bag_recorder", "bag_player")
UP = "assumed soil"  # the slip_estimator's start-up line: it is up, its parameters declared
RUN_TIMEOUT_S = 60


def node_env() -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    assert env["ROS_DOMAIN_ID"] and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    return env


def run(name: str, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / name), *args], capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                          env=node_env(), cwd=cwd)


def our_lines(stderr: str) -> list[str]:
    """The non-empty stderr lines, without rcl's own (``[rcl]``: its note that it failed to
    parse, printed by rclpy.init before our line)."""
    return [line for line in stderr.splitlines() if line.strip() and "] [rcl]: " not in line]


def write(path: Path, content: str | bytes | None) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    return path


# -- wrong arguments: one line, exit 2 ---------------------------------------------------------

FILES = {  # a params file's content -> what the line says besides the file's name
    "missing-file": (None, "cannot read params file (No such file or directory)"),
    "yaml-syntax-error": ("slip_estimator:\n  ros__parameters:\n    soil_error: [0.1\n", "not valid YAML at line 4"),
    "tab-indent": ("slip_estimator:\n\tros__parameters:\n\t\tsoil_error: 0.1\n", "(a tab: YAML is indented with spaces)"),
    "top-level-list": ("- slip_estimator\n- soil_error\n", "the top level is a list, not a mapping"),
    "top-level-scalar": ("42\n", "the top level is a single value (42), not a mapping"),
    "no-ros-parameters": ("slip_estimator:\n  soil_error: 0.1\n", "slip_estimator.soil_error: no ros__parameters"),
    "binary-garbage": (bytes(range(256))[::-1] * 4, "not a text file (byte 0xff at offset 0 is not UTF-8)"),
    "null-value": ("slip_estimator:\n  ros__parameters:\n    soil:\n", "slip_estimator.ros__parameters.soil: no value"),
}


@pytest.mark.parametrize("case", FILES)
def test_a_wrong_params_file_is_one_line_naming_it_and_exit_2(tmp_path, case):
    content, expected = FILES[case]
    path = write(tmp_path / f"{case}.yaml", content)
    done = run("slip_estimator", "--ros-args", "--params-file", str(path))
    lines = our_lines(done.stderr)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(lines) == 1, done.stderr
    assert "FATAL" in lines[0] and f"[slip_estimator]: {path}: " in lines[0] and expected in lines[0], lines[0]
    assert "allowed is" in lines[0], lines[0]


ARGS = {  # --ros-args ... -> what the line says
    "p-empty-value": (["-p", "soil:="], "-p soil:=: no value after ':='; allowed is -p NAME:=VALUE"),
    "p-without-colon-equals": (["-p", "soil=drift"], "-p soil=drift: no ':='; allowed is -p NAME:=VALUE"),
    "p-without-name": (["-p", ":=drift"], "-p :=drift: no parameter name"),
    "p-not-yaml": (["-p", "soil:=[drift"], "-p soil:=[drift: not a YAML value"),
    "p-a-mapping": (["-p", "soil:={a: 1}"], "-p soil:={a: 1}: {'a': 1} is no ROS parameter value"),
    "p-at-the-end": (["-p"], "--ros-args ... -p: no value after -p; allowed is -p NAME:=VALUE"),
    "params-file-at-the-end": (["--params-file"], "no value after --params-file; allowed is --params-file FILE"),
    # refused by rclpy.init (rcl's argument parser), reported in one line
    "rcl-unknown-argument": (["--no-such-flag"], "unknown ROS arguments ['--no-such-flag']; allowed are"),
    "rcl-bad-log-level": (["--log-level", "loud"], "Couldn't parse log level: '--log-level loud'"),
    "rcl-bad-remap": (["-r", "__node:=1bad"], "Couldn't parse remap rule: '-r __node:=1bad'"),
    # our schema, after rclpy.init
    "bad-value": (["-p", "soil_error:=0.95"], "soil_error = 0.95: allowed is a finite float in [-0.9, 0.9]"),
    "string-for-a-float": (["-p", "soil_kphi:='8.2e5'"], "soil_kphi = '8.2e5': allowed is a finite float"),
    "five-joint-names": (["-p", "drive_joints:=[a, b, c, d, e]"],
                         "drive_joints = ['a', 'b', 'c', 'd', 'e']: allowed is a list of 6 values, each a non-empty string, all distinct"),
    "a-joint-twice": (["-p", "steer_joints:=[a, b, c, d, e, wheel_1L_drive]"],
                      "steer_joints = ['a', 'b', 'c', 'd', 'e', 'wheel_1L_drive']: allowed is 6 names none of which is in drive_joints"),
    "rotation-of-two": (["-p", "imu_rotation_rpy_deg:=[0.0, 90.0]"],
                        "imu_rotation_rpy_deg = [0.0, 90.0]: allowed is a list of 3 values, each a finite float in [-360, 360]"),
    "rotation-mixed-kinds": (["-p", "imu_rotation_rpy_deg:=[180.0, 0, 0]"], "the list [180.0, 0, 0] mixes kinds"),
}


@pytest.mark.parametrize("case", ARGS)
def test_a_wrong_ros_argument_is_one_line_naming_it_and_exit_2(case):
    args, expected = ARGS[case]
    done = run("slip_estimator", "--ros-args", *args)
    lines = our_lines(done.stderr)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(lines) == 1, done.stderr
    assert "FATAL" in lines[0] and "[slip_estimator]: " in lines[0] and expected in lines[0], lines[0]
    assert " at /" not in lines[0], lines[0]  # rcl's C source locations are dropped


@pytest.mark.parametrize("name", NODES[1:])
@pytest.mark.parametrize("case", ["missing-file", "p-at-the-end"])
def test_the_other_nodes_report_a_wrong_command_line_the_same_way(tmp_path, name, case):
    if case in FILES:
        content, expected = FILES[case]
        path = write(tmp_path / f"{case}.yaml", content)
        args = ["--params-file", str(path)]
    else:
        args, expected = ARGS[case]
    done = run(name, "--ros-args", *args, cwd=tmp_path)
    lines = our_lines(done.stderr)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(lines) == 1 and f"[{name}]: " in lines[0] and expected in lines[0], done.stderr


WRONG_ROS_ARGS = ["-p", "soil=drift", "--params-file", "/no/such.yaml", "--no-such-flag", "-p"]


@pytest.mark.parametrize("name", NODES)
def test_help_wins_over_wrong_ros_arguments(name):
    """--help is found without rclpy's argument parser, which raised on these before."""
    done = run(name, "--help", "--ros-args", *WRONG_ROS_ARGS)
    assert done.returncode == 0 and done.stdout.startswith(f"usage: {name}") and done.stderr == "", done.stderr


def test_an_rclpy_argument_error_in_process_is_one_line_and_2(monkeypatch, capfd):
    """Whatever rclpy.init raises for a command line (here: its RCLError, as for malformed
    --ros-args) is one line and exit code 2, not a traceback."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    from rover_slip_loc.ros import run as run_module

    def refuse(*_args, **_kwargs):
        raise _rclpy.RCLError("failed to initialize rcl: Couldn't parse it.\nError: bad, at /project/src/x.c:1")

    monkeypatch.setattr(rclpy, "init", refuse)
    status = run_module.run_node("probe", lambda: pytest.fail("no node without rclpy"), ["probe", "--ros-args", "-p", "x:=1"],
                                 own_signals=True)
    lines = [line for line in capfd.readouterr().err.splitlines() if line.strip()]
    assert status == 2 and len(lines) == 1, lines
    assert lines[0].endswith("[probe]: failed to initialize rcl: Couldn't parse it. Error: bad"), lines[0]
    assert signal.getsignal(signal.SIGINT) is not signal.SIG_IGN  # the handlers were restored


# -- ROS's float forms: accepted, and the running node holds the float --------------------------

FLOATS = {  # case -> (key, text as written, where)
    "p-8.2e5": ("soil_kphi", "8.2e5", "p"),
    "file-8.2e5": ("soil_kphi", "8.2e5", "file"),
    "p-minus-1.0e7": ("initial_x_m", "-1.0e7", "p"),
    "file-1e-3": ("sample_period_s", "1e-3", "file"),
    "p-int-for-float": ("soil_error", "0", "p"),
    "file-int-for-float": ("soil_error", "0", "file"),
}


def _read_back(key: str, ros_context, spin_until):
    """The running slip_estimator's value of ``key`` (a ParameterValue), over its service."""
    peer = Node("float_reader", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(peer)
    try:
        client = peer.create_client(GetParameters, "/slip_estimator/get_parameters")
        spin_until(executor, client.service_is_ready, 30.0, what="slip_estimator's get_parameters")
        future = client.call_async(GetParameters.Request(names=[key]))
        spin_until(executor, future.done, 30.0, what="get_parameters reply")
        return future.result().values[0]
    finally:
        executor.shutdown()
        peer.destroy_node()


@pytest.mark.parametrize("case", FLOATS)
def test_every_ros_float_form_is_accepted_and_declared_as_that_float(tmp_path, ros_context, spin_until, case):
    key, text, where = FLOATS[case]
    if where == "file":
        path = write(tmp_path / "floats.yaml", f"slip_estimator:\n  ros__parameters:\n    {key}: {text}\n")
        args = ["--params-file", str(path)]
    else:
        args = ["-p", f"{key}:={text}"]
    process = subprocess.Popen([str(BIN / "slip_estimator"), "--ros-args", *args], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=node_env())
    try:
        seen = _wait_for_line(process, UP)
        value = _read_back(key, ros_context, spin_until)
    finally:
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=30)
    assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == float(text), (value, seen)
    assert process.returncode == 0 and "Traceback" not in err and "FATAL" not in seen + err, seen + err


def test_arrays_from_p_and_a_params_file_are_declared_as_ros_arrays(tmp_path, ros_context, spin_until):
    """``-p imu_rotation_rpy_deg:=[180, 0, -90]`` (integers, as rcl reads them) is that double
    array; joint names from a params file a string array: read back from the running process."""
    names = ["fl_drive", "fr_drive", "ml_drive", "mr_drive", "rl_drive", "rr_drive"]
    path = write(tmp_path / "joints.yaml", f"slip_estimator:\n  ros__parameters:\n    drive_joints: [{', '.join(names)}]\n")
    process = subprocess.Popen([str(BIN / "slip_estimator"), "--ros-args", "--params-file", str(path),
                                "-p", "imu_rotation_rpy_deg:=[180, 0, -90]"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=node_env())
    try:
        seen = _wait_for_line(process, UP)
        rotation, joints = (_read_back(key, ros_context, spin_until) for key in ("imu_rotation_rpy_deg", "drive_joints"))
    finally:
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=30)
    assert rotation.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(rotation.double_array_value) == [180.0, 0.0, -90.0]
    assert joints.type == ParameterType.PARAMETER_STRING_ARRAY and list(joints.string_array_value) == names
    assert "mounting rpy [180.0, 0.0, -90.0] deg" in seen
    assert process.returncode == 0 and "Traceback" not in err and "FATAL" not in seen + err, seen + err


def test_a_float_form_in_the_context_args_in_process(ros_context):
    """main's path in-process: rclpy parsed ``-p soil_error:=0`` as an INTEGER, which it would
    refuse for the DOUBLE parameter; the node hands it the checked 0.0 instead."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from rover_slip_loc.ros.slip_estimator import SlipEstimatorNode

    args = ["slip_estimator", "--ros-args", "-p", "soil_error:=0", "-p", "soil_kphi:=8.2e5", "-p", "initial_y_m:=-1.0e7"]
    context = Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = SlipEstimatorNode(context=context, ros_args=args)
        try:
            values = {key: node.get_parameter(key) for key in ("soil_error", "soil_kphi", "initial_y_m")}
            assert {k: (p.type_.name, p.value) for k, p in values.items()} == {
                "soil_error": ("DOUBLE", 0.0), "soil_kphi": ("DOUBLE", 820000.0), "initial_y_m": ("DOUBLE", -1e7)}
            assert type(node.params["soil_error"]) is float
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_cli_args_and_overrides_in_process(ros_context):
    """``cli_args`` with an integer for a float; ``parameter_overrides`` win over them, as in rclpy."""
    from rclpy.parameter import Parameter

    from rover_slip_loc.ros.slip_estimator import SlipEstimatorNode

    node = SlipEstimatorNode(context=ros_context, cli_args=["--ros-args", "-p", "soil_error:=0", "-p", "input_depth:=4"],
                             parameter_overrides=[Parameter("input_depth", value=7)])
    try:
        assert node.get_parameter("soil_error").type_.name == "DOUBLE" and node.get_parameter("soil_error").value == 0.0
        assert node.params["input_depth"] == 7 and node.get_parameter("input_depth").value == 7
    finally:
        node.destroy_node()


def test_values_parse_as_rcl_parses_them(ros_context):
    """One parser, checked against rcl's own: every form through rclpy's -p parsing (a node
    that declares what it is given) reads as :func:`ros_scalar` reads it."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from rover_slip_loc.estimation.parameters import parse_value

    forms = ["8.2e5", "1e-3", "-1.0e7", "0", "010", "0x1A", "08", "5.", ".5", "1E5", "0x1p3", "inf", "-.inf",
             "99999999999999999999", "1e400", "1e-310", "1_000", "1:30", "yes", "y", "Off", "tRue", "null", "~",
             "0o17", "'8.2e5'", "'0'", "[1, 2]", "[1.5, 2.5]", "[a, b]"]
    args = ["probe", "--ros-args"] + [a for i, form in enumerate(forms) for a in ("-p", f"v{i}:={form}")]
    context = Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node("probe", context=context, automatically_declare_parameters_from_overrides=True)
        try:
            for i, form in enumerate(forms):
                rcl = node.get_parameter(f"v{i}").value
                ours = parse_value(form, form)
                rcl = list(rcl) if not isinstance(rcl, (bool, int, float, str)) else rcl
                assert (ours, type(ours)) == (rcl, type(rcl)), form
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


# -- SIGINT at any moment --------------------------------------------------------------------


@functools.cache
def first_moment_s() -> float:
    """A moment just after the interpreter's own start-up (``site``), which runs before any
    code of the package can (a SIGINT then is the interpreter's): twice the time a bare
    ``import rover_slip_loc.ros.entry`` process takes here, at least 0.05 s."""
    start = time.monotonic()
    subprocess.run([sys.executable, "-c", "import rover_slip_loc.ros.entry"], check=True, env=node_env())
    return max(0.05, 2.0 * (time.monotonic() - start))


MOMENTS = [("slip_estimator", d) for d in ("first", 0.3, 1.0, 3.0)] + [
    ("simulator", "first"), ("simulator", 1.0), ("simulator", 3.0),
    ("bag_recorder", "first"), ("bag_recorder", 1.0),
    ("bag_player", "first"), ("bag_player", 1.5),
]


@pytest.mark.parametrize("name, moment", MOMENTS, ids=[f"{n}-{m}" for n, m in MOMENTS])
def test_sigint_at_any_moment_ends_the_node_quietly_with_exit_0(tmp_path, name, moment):
    """During the imports (numpy, rclpy, numba: before main runs), while the node is built,
    while it spins: exit code 0, no traceback."""
    args = []
    if name == "bag_recorder":
        args = ["--ros-args", "-p", f"output:={tmp_path / 'bag'}"]
    elif name == "bag_player":
        from test_bag_nodes import write_joint_state_bag  # noqa: PLC0415 - the bag tests' helper

        write_joint_state_bag(tmp_path / "bag", 3)
        args = ["--ros-args", "-p", f"bag:={tmp_path / 'bag'}"]  # waits for a subscriber
    delay = first_moment_s() if moment == "first" else moment
    process = subprocess.Popen([str(BIN / name), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=node_env(), cwd=tmp_path)
    time.sleep(delay)
    running = process.poll() is None
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=30)
    assert running, f"{name} ended before the signal: {err[-2000:]}"
    assert process.returncode == 0 and "Traceback" not in err, f"after {delay:.2f} s: exit {process.returncode}\n{err[-3000:]}"
