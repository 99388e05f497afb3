"""launch/demo.launch.py and launch/slip_estimator.launch.py do what `ros2 launch rover_slip_loc
FILE` needs (without the `launch` package, which is not on PyPI): their source is parsed, not run.

From each file's syntax tree: every ``Node(...)`` names this package (package.xml), an executable
that setup.py installs as a console script, and the node name that executable's node takes by
default; each node, built in-process, declares every parameter the launch file (and the params
file it passes) sets, and takes its value; the params file's top key is that node's name (ROS
applies a params file by node name); every launch argument used is declared and every declared
one used. demo.launch.py: the simulator waits for as many subscribers as the launch starts other
nodes, and its exit shuts the launch down (so the recorder closes the bag).
slip_estimator.launch.py: it remaps only topics the node subscribes, its values are those
docs/pipeline.md describes for a 50 / 200 Hz stack (per-topic QoS, a timeout of a few message
intervals, the IMU in its own frame), and the params file shown there holds the same values.
"""
from __future__ import annotations

import array
import ast
import importlib
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml
from rclpy.parameter import Parameter

from rover_slip_loc.estimation.parameters import load_parameters

REPO = Path(__file__).resolve().parents[1]
DEMO = "demo.launch.py"
ESTIMATOR = "slip_estimator.launch.py"


@dataclass(frozen=True)
class LaunchArgument:
    """``LaunchConfiguration(name)``: replaced at launch time by the argument's text."""

    name: str


@dataclass(frozen=True)
class ShareFile:
    """``os.path.join(get_package_share_directory(package), *parts)``."""

    package: str
    parts: tuple[str, ...]


@dataclass
class LaunchedNode:
    variable: str | None
    keywords: dict[str, Any]
    parameters: list[Any] = field(default_factory=list)


class LaunchReader:
    """Evaluates the few expressions a launch file is made of into plain values."""

    def __init__(self, function: ast.FunctionDef, filename: str) -> None:
        self.filename = filename
        self.names: dict[str, Any] = {}
        self.nodes: list[LaunchedNode] = []
        self.arguments: dict[str, str] = {}  # DeclareLaunchArgument name -> default_value
        self.used_arguments: set[str] = set()
        self.exit_handlers: list[tuple[Any, list[str]]] = []  # (target, events emitted)
        for statement in function.body:
            if isinstance(statement, ast.Assign):
                (target,) = statement.targets
                assert isinstance(target, ast.Name)
                self.names[target.id] = self.value(statement.value, variable=target.id)
            elif isinstance(statement, ast.Return):
                self.returned = self.value(statement.value)

    def value(self, node: ast.expr, variable: str | None = None) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.Name):
            return self.names[node.id]
        if isinstance(node, ast.List):
            return [self.value(item) for item in node.elts]
        if isinstance(node, ast.Tuple):  # a remapping rule (from, to)
            return tuple(self.value(item) for item in node.elts)
        if isinstance(node, ast.Dict):
            return {self.value(k): self.value(v) for k, v in zip(node.keys, node.values)}
        if isinstance(node, ast.Call):
            return self.call(node, variable)
        raise AssertionError(f"{self.filename}:{node.lineno}: unexpected expression {ast.dump(node)[:80]}")

    def call(self, node: ast.Call, variable: str | None) -> Any:
        name = ast.unparse(node.func)
        args = [self.value(a) for a in node.args]
        keywords = {k.arg: self.value(k.value) for k in node.keywords}
        if name == "LaunchConfiguration":
            self.used_arguments.add(args[0])
            return LaunchArgument(args[0])
        if name == "get_package_share_directory":
            return ShareFile(args[0], ())
        if name == "os.path.join":
            assert isinstance(args[0], ShareFile), "paths are relative to the package's share directory"
            return ShareFile(args[0].package, tuple(args[1:]))
        if name == "Node":
            launched = LaunchedNode(variable, keywords, keywords.get("parameters", []))
            self.nodes.append(launched)
            return launched
        if name == "DeclareLaunchArgument":
            self.arguments[args[0]] = keywords["default_value"]
            return None
        if name == "OnProcessExit":
            events = [event for event in keywords["on_exit"]]
            self.exit_handlers.append((keywords["target_action"], events))
            return None
        if name == "EmitEvent":
            return keywords["event"]
        if name == "Shutdown":
            return "Shutdown"
        if name in ("LaunchDescription", "RegisterEventHandler"):
            return args
        raise AssertionError(f"{self.filename}:{node.lineno}: unexpected call {name}()")


def read_launch(name: str) -> LaunchReader:
    path = REPO / "launch" / name
    tree = ast.parse(path.read_text(), filename=str(path))
    (function,) = [f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == "generate_launch_description"]
    return LaunchReader(function, name)


@pytest.fixture(scope="module", params=[DEMO, ESTIMATOR])
def any_launch(request) -> LaunchReader:
    return read_launch(request.param)


@pytest.fixture(scope="module")
def launch() -> LaunchReader:
    return read_launch(DEMO)


@pytest.fixture(scope="module")
def estimator_launch() -> LaunchReader:
    return read_launch(ESTIMATOR)


def console_scripts() -> dict[str, str]:
    """name -> 'module:function' of setup.py's console_scripts, read from its syntax tree."""
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    entries = ast.literal_eval(value)
                    return {name.strip(): target.strip() for name, target in (e.split("=") for e in entries)}
    raise AssertionError("setup.py has no console_scripts")


def package_name() -> str:
    return ElementTree.parse(REPO / "package.xml").getroot().findtext("name")


def share_path(file: ShareFile) -> Path:
    assert file.package == package_name()
    return REPO.joinpath(*file.parts)


def resolved(value: Any, launch: LaunchReader) -> Any:
    """A parameter value as the node receives it: a launch argument's default text, YAML-typed
    (as launch_ros does), else the literal."""
    if isinstance(value, LaunchArgument):
        return yaml.safe_load(launch.arguments[value.name])
    return value


def node_parameters(launched: LaunchedNode, launch: LaunchReader) -> dict[str, Any]:
    """Every parameter the launch file gives this node: params files first, then the dicts."""
    name = launched.keywords["name"]
    values: dict[str, Any] = {}
    for item in launched.parameters:
        if isinstance(item, ShareFile):
            path = share_path(item)
            assert path.is_file(), f"{path} does not exist"
            document = yaml.safe_load(path.read_text())
            assert set(document) == {name}, f"{path.name}: top key {sorted(document)} is not the node name {name!r}"
            values.update(document[name]["ros__parameters"])
        else:
            values.update({key: resolved(value, launch) for key, value in item.items()})
    return values


def test_every_node_is_an_installed_executable_of_this_package(any_launch):
    scripts = console_scripts()
    assert len(any_launch.nodes) == {DEMO: 3, ESTIMATOR: 1}[any_launch.filename]
    for launched in any_launch.nodes:
        keywords = launched.keywords
        assert keywords["package"] == package_name()
        assert keywords["executable"] in scripts, f"{keywords['executable']} is not a console script of setup.py"
        module = importlib.import_module(scripts[keywords["executable"]].split(":")[0])
        assert keywords["name"] == module.NODE_NAME, f"{keywords['executable']}'s node is called {module.NODE_NAME}"


def test_launch_arguments_are_declared_and_used(any_launch):
    assert any_launch.used_arguments == set(any_launch.arguments)


def test_the_demo_mis_models_the_soil_as_method_does(launch):
    assert yaml.safe_load(launch.arguments["soil_error"]) == pytest.approx(0.1)  # METHOD §7's mis-modelling


def test_the_simulator_waits_for_the_other_nodes_and_its_exit_ends_the_launch(launch):
    (simulator,) = [n for n in launch.nodes if n.keywords["executable"] == "simulator"]
    assert node_parameters(simulator, launch)["wait_for_subscribers"] == len(launch.nodes) - 1
    assert node_parameters(simulator, launch)["exit_at_end"] is True
    assert launch.exit_handlers == [(simulator, ["Shutdown"])]
    for other in launch.nodes:
        if other is not simulator:  # on the simulator's /clock
            assert node_parameters(other, launch)["use_sim_time"] is True


CLASSES = {"slip_estimator": "SlipEstimatorNode", "bag_recorder": "BagRecorderNode", "simulator": "SimulatorNode"}


def build_node(launched: LaunchedNode, launch: LaunchReader, context) -> tuple[Any, dict[str, Any]]:
    """The launched node built in-process with the launch's parameters, and those parameters."""
    executable = launched.keywords["executable"]
    module = importlib.import_module(console_scripts()[executable].split(":")[0])
    values = node_parameters(launched, launch)
    overrides = [Parameter(key, value=value) for key, value in values.items()]
    extra = {"autostart": False} if executable == "simulator" else {}
    return getattr(module, CLASSES[executable])(context=context, parameter_overrides=overrides, **extra), values


def plain(value: Any) -> Any:
    """An array parameter as a list (rclpy may hold it as a tuple or array.array)."""
    return list(value) if isinstance(value, (list, tuple, array.array)) else value


def test_each_node_declares_and_takes_the_launch_parameters(any_launch, ros_context, tmp_path, monkeypatch):
    """Built in-process with the launch's parameters (the recorder writes its bag under tmp)."""
    monkeypatch.chdir(tmp_path)
    for launched in any_launch.nodes:
        executable = launched.keywords["executable"]
        node, values = build_node(launched, any_launch, ros_context)
        try:
            assert node.get_name() == launched.keywords["name"]
            for key, value in values.items():
                assert node.has_parameter(key), f"{executable} does not declare {key!r}, which the launch file sets"
                assert plain(node.get_parameter(key).value) == plain(value), key
        finally:
            node.destroy_node()


def test_the_estimator_launch_remaps_only_topics_the_node_subscribes(estimator_launch, ros_context):
    (launched,) = estimator_launch.nodes
    rules = launched.keywords["remappings"]
    node, _ = build_node(launched, estimator_launch, ros_context)
    try:
        subscribed = {s.topic_name for s in node.subscriptions}
        for source, target in rules:
            assert node.resolve_topic_name(source) in subscribed, f"{source!r} is not a topic slip_estimator subscribes"
            assert isinstance(target, LaunchArgument) and estimator_launch.arguments[target.name] == source  # default: unchanged
    finally:
        node.destroy_node()
    assert {source for source, _ in rules} == {"joint_states", "imu/data"}


def test_the_estimator_launch_has_the_values_the_docs_describe(estimator_launch):
    """docs/pipeline.md's worked example (joint_state_broadcaster at 50 Hz, reliable; an IMU driver at
    200 Hz, SensorDataQoS, frame imu_link): per-topic QoS, a timeout of a few message intervals of
    the slower topic (periods R8: it must exceed each topic's interval) above the reorder window,
    the IMU in its own frame, on the wall clock unless asked."""
    (launched,) = estimator_launch.nodes
    values = node_parameters(launched, estimator_launch)
    assert (values["joint_states_qos"], values["imu_qos"]) == ("reliable", "best_effort")
    assert 3 * (1.0 / 50.0) <= values["sensor_timeout_s"] <= 1.0
    assert values["reorder_window_s"] < values["sensor_timeout_s"]
    assert values["imu_frame"] == "imu_link" and len(values["imu_rotation_rpy_deg"]) == 3
    assert len(set(values["drive_joints"]) | set(values["steer_joints"])) == 12
    assert values["use_sim_time"] is False



def test_the_docs_params_file_is_the_estimator_launchs(estimator_launch, tmp_path):
    """docs/pipeline.md's my_rover.yaml (its one yaml block) is a params file the node reads without
    a warning, for the launched node's name, with the launch file's value of every key it sets."""
    doc = (REPO / "docs" / "pipeline.md").read_text()
    (block,) = [part.split("```", 1)[0] for part in doc.split("```yaml\n")[1:]]
    path = tmp_path / "my_rover.yaml"
    path.write_text(block)
    (launched,) = estimator_launch.nodes
    assert set(yaml.safe_load(block)) == {launched.keywords["name"]}
    params, warnings = load_parameters(path)
    assert warnings == []
    robot = launched.parameters[-1]  # the dict after the params file
    for key, value in robot.items():
        if key != "use_sim_time":
            assert plain(params[key]) == plain(value), key
