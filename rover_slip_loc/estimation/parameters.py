"""The ``slip_estimator`` parameters: one table, read by the node and by ``evaluate --params``.

:data:`SCHEMA` holds one :class:`ParameterSpec` per parameter -- name, type, default, allowed
values, description, read-only. From it

* the node (:mod:`rover_slip_loc.ros.slip_estimator`) declares every parameter with its value,
  type, description and range (``ros2 param describe`` / ``dump`` show them);
* :func:`validate` checks a set of values -- the node's and a params file's alike -- and
  raises :class:`~rover_slip_loc.errors.ConfigError` with one line naming the key, the value
  and what is allowed; unknown keys come back as warnings naming them;
* a test checks that ``config/slip_estimator.yaml`` holds exactly :data:`SCHEMA`'s keys.

Values are read as ROS reads them (rcl's YAML parser), one function for a params file and a
``-p NAME:=VALUE`` alike (:func:`ros_scalar`, through :class:`RosYamlLoader`): ``8.2e5``,
``1e-3``, ``-1.0e7``, ``.inf`` are floats (PyYAML's YAML 1.1 reads the first three as strings),
``010`` and ``0x1A`` integers, ``yes``/``on``/``y`` booleans, ``null`` and ``~`` strings; a
quoted value is always a string. An integer given for a float parameter is that float (``0``
for ``soil_error`` is ``0.0``), so the node hands rclpy the float. A params file that cannot be
read, is not YAML or not a ROS params file (:func:`load_params_yaml`) and a malformed ``-p``
(:func:`parse_parameter_rule`) are one-line ConfigErrors naming the file or argument.

A new parameter is one new row here (and a line in the YAML). Pure Python: no rclpy.
"""
from __future__ import annotations

import array
import math
import os
import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_slip_loc.estimation.estimators import FILTER_PARAMETERS
from rover_slip_loc.estimation.inputs import DRIVE_JOINTS, STEER_JOINTS
from rover_slip_loc.physics.config import Soil, load_rover, load_soil, load_soils

NODE_NAME = "slip_estimator"
BY_VALUE = "by_value"
"""The ``soil`` value that selects the ``soil_*`` parameters instead of a named soil."""

ROS_OWN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
"""Parameters every rclpy node declares itself: accepted in a params file (``ros2 param
dump`` writes them), not part of :data:`SCHEMA`."""


class ParameterWarning(UserWarning):
    """A params file names a parameter the node does not have (a typo?): it is ignored."""


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: ``type`` is ``bool``, ``int``, ``float`` or ``str``; ``low``/``high``
    bound a number (closed interval); ``choices`` lists the allowed strings (empty: any,
    ``nonempty`` refuses ``""``); ``read_only``: read once at start-up (``param set`` refused).
    ``length`` > 0: an array of exactly that many values of ``type`` (ROS's ``string_array``,
    ``double_array``, ...; held as a tuple), each checked as one value, ``distinct``: no two equal."""

    name: str
    type: type
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    nonempty: bool = False
    read_only: bool = True
    length: int = 0
    distinct: bool = False

    @property
    def allowed(self) -> str:
        """What is allowed, in words (for error messages and descriptors)."""
        if not self.length:
            return self._allowed_one
        return f"a list of {self.length} values, each {self._allowed_one}" + (", all distinct" if self.distinct else "")

    @property
    def _allowed_one(self) -> str:
        if self.type is bool:
            return "true or false"
        if self.type is str:
            if self.choices:
                return "one of " + ", ".join(self.choices)
            return "a non-empty string" if self.nonempty else "a string"
        kind = "an integer" if self.type is int else "a finite float"
        if self.low is None and self.high is None:
            return kind
        return f"{kind} in [{_g(self.low)}, {_g(self.high)}]"

    def check(self, value: Any) -> Any:
        """``value`` if it is allowed (an integer for a float parameter: as that float), else a
        ConfigError naming the key, value and rule.

        rclpy refuses an integer for a float parameter (``soil_error: 0`` in a params file,
        ``-p soil_error:=0``: an easy slip, meaning 0.0); here it is that float, which the node
        then declares. A float is never an integer (``2.0`` for ``input_depth``), a bool never
        a number, a string never anything else (``'8.2e5'``), as for ROS. An array (a list, tuple
        or ``array.array``, as rclpy holds one) comes back as a tuple."""
        if not self.length:
            checked = self._one(value)
        elif isinstance(value, (list, tuple, array.array)) and len(value) == self.length:
            items = tuple(self._one(item) for item in value)
            refused = any(item is _REFUSED for item in items) or (self.distinct and len(set(items)) < len(items))
            checked = _REFUSED if refused else items
        else:
            checked = _REFUSED
        if checked is _REFUSED:
            raise ConfigError(f"{self.name} = {_shown(value)}: allowed is {self.allowed}")
        return checked

    def _one(self, value: Any) -> Any:
        """One value as the parameter holds it (an integer for a float: that float), or _REFUSED."""
        value = _as_float(value) if self.type is float else value
        ok = _is_type(value, self.type)
        if ok and self.type is float:
            ok = math.isfinite(value)
        if ok and self.type in (int, float):
            ok = (self.low is None or value >= self.low) and (self.high is None or value <= self.high)
        if ok and self.type is str:
            ok = (not self.choices or value in self.choices) and not (self.nonempty and not value)
        return value if ok else _REFUSED


_REFUSED = object()
"""What :meth:`ParameterSpec._one` returns for a value not allowed."""


def _shown(value: Any) -> str:
    """``value`` for an error message: its repr, an array as a list (as it was written)."""
    return repr(list(value)) if isinstance(value, (tuple, array.array)) else repr(value)


def _g(x: float | None) -> str:
    if x is None:
        return "-inf"
    return str(x) if type(x) is int else f"{x:g}"  # an integer bound in full (1000000, not 1e+06)


def _as_float(value: Any) -> Any:
    """An integer (not a bool) as the float it stands for; anything else unchanged."""
    if type(value) is int:
        try:
            return float(value)
        except OverflowError:  # beyond any float: refused by check as it stands
            return value
    return value


def _is_type(value: Any, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if kind in (int, float):
        return type(value) is kind  # bool is an int, int is not a float: as ROS
    return isinstance(value, kind)


# Soil by value: (parameter, Soil field, factor to SI, description, low, high)
_SOIL_FIELDS = (
    ("soil_c_pa", "c", 1.0, "cohesion c [Pa]", 0.0, 1e6),
    ("soil_phi_deg", "phi", math.pi / 180.0, "internal friction angle phi [deg]", 0.1, 89.9),
    ("soil_n", "n", 1.0, "sinkage exponent n [-]", 0.01, 5.0),
    ("soil_kc", "kc", 1.0, "cohesive modulus kc [N/m^(n+1)]", -1e8, 1e8),
    ("soil_kphi", "kphi", 1.0, "frictional modulus kphi [N/m^(n+2)]", -1e10, 1e10),
    ("soil_kx_m", "kx", 1.0, "longitudinal shear deformation modulus Kx [m]", 1e-5, 1.0),
    ("soil_ky_m", "ky", 1.0, "lateral shear deformation modulus Ky [m]", 1e-5, 1.0),
    ("soil_rho_kgm3", "rho", 1.0, "bulk density rho [kg/m^3]", 1.0, 1e4),
)
# drift of config/soils.yaml, in the parameters' units (a test checks they agree)
_SOIL_DEFAULTS = {
    "soil_c_pa": 530.0, "soil_phi_deg": 26.4, "soil_n": 1.0, "soil_kc": 1400.0, "soil_kphi": 820000.0,
    "soil_kx_m": 0.016, "soil_ky_m": 0.016, "soil_rho_kgm3": 1150.0,
}

SCHEMA: tuple[ParameterSpec, ...] = (
    ParameterSpec("soil", str, "drift", f"assumed soil: a name of config/soils.yaml, or {BY_VALUE} (then the soil_* parameters)", nonempty=True),
    ParameterSpec("soil_error", float, 0.0, "relative soil mis-modelling (METHOD §7, Soil.scaled): c*(1+e), phi*(1-e), rho*(1-e); 0 = the soil as given", -0.9, 0.9),
    *(ParameterSpec(name, float, _SOIL_DEFAULTS[name], f"soil by value, used when soil is {BY_VALUE}: {text} (default: drift's)", low, high)
      for name, _, _, text, low, high in _SOIL_FIELDS),
    # Soil map (issue 13; docs/soil_maps.md): a file and/or the soil_map topic. A map that does not
    # load is a warning, the single assumed soil above, and a count in /diagnostics (never exit 2).
    ParameterSpec("soil_map_yaml", str, "", "soil map loaded at start-up: a map_server-style YAML (mode raw, pixel = soil class id, docs/soil_maps.md); empty: none (a map may still arrive on the soil_map topic)"),
    ParameterSpec("soil_classes_yaml", str, "", "class table of the soil map (class id -> soil of config/soils.yaml, confidence); empty: the one soil_map_yaml names. A map on the soil_map topic (nav_msgs/OccupancyGrid) needs one of the two"),
    ParameterSpec("initial_x_m", float, 0.0, "known initial east position [m]", -1e7, 1e7),
    ParameterSpec("initial_y_m", float, 0.0, "known initial north position [m]", -1e7, 1e7),
    ParameterSpec("initial_heading_deg", float, 0.0, "known initial heading from east, counter-clockwise [deg]", -360.0, 360.0),
    ParameterSpec("odom_frame", str, "odom", "frame_id of the published odometry and TF parent", nonempty=True),
    ParameterSpec("base_frame", str, "base_link", "child_frame_id of the published odometry and TF child", nonempty=True),
    ParameterSpec("publish_tf", bool, True, "broadcast odom_frame -> base_frame from the slip-corrected estimate (needs tf2_ros)"),
    ParameterSpec("joint_states_qos", str, "reliable", "reliability of the joint_states subscription: reliable (ros2_control's joint_state_broadcaster), or best_effort (takes either)", choices=("reliable", "best_effort")),
    ParameterSpec("imu_qos", str, "best_effort", "reliability of the imu/data subscription: best_effort (SensorDataQoS, as IMU drivers publish; takes a reliable publisher too), or reliable", choices=("reliable", "best_effort")),
    ParameterSpec("input_depth", int, 2000, "history depth of each input subscription: large enough for a whole traverse published in one burst", 1, 1_000_000),
    # The robot's own names and mounting (issue 19): joint_states as ros2_control publishes it, imu/data as mounted.
    ParameterSpec("drive_joints", str, DRIVE_JOINTS, "joint_states names of the six drive joints, wheels 1L, 1R, 2L, 2R, 3L, 3R (front to rear, left first); other joints in a message are ignored", nonempty=True, length=6, distinct=True),
    ParameterSpec("steer_joints", str, STEER_JOINTS, "joint_states names of the six steering joints, same wheel order; none of them a drive joint", nonempty=True, length=6, distinct=True),
    ParameterSpec("imu_frame", str, "base_link", "header.frame_id imu/data must carry (another: rejected, counted wrong_frame); empty: any frame"),
    ParameterSpec("imu_rotation_rpy_deg", float, (0.0, 0.0, 0.0), "the IMU's fixed mounting: rotation from imu_frame to base_link as [roll, pitch, yaw] [deg] (fixed axes X, Y, Z: a URDF joint origin's rpy, parent base_link); [0, 0, 0]: aligned", -360.0, 360.0, length=3),
    ParameterSpec("sample_period_s", float, 60.0, "the estimator's period [s] (METHOD 7): the inputs are integrated over periods ending at its multiples of message time; periods further apart than 1.5 of it count as lost", 1e-3, 1e6),
    ParameterSpec("max_bridged_gap_periods", float, 5.0, "a gap between periods of more than this many periods is not bridged with the stale rates: the pose is held and its covariance grown; a message this far behind or ahead of its topic is a jump (dropped unless the next one follows it)", 1.0, 1e6),
    ParameterSpec("sensor_timeout_s", float, 150.0, "a topic silent for longer (message time, while the other goes on) is timed out and the periods it misses are skipped; must exceed its message interval (60 s in the simulator's 60 s contract; a few intervals on a sensor-rate stack, e.g. 1.0)", 1e-3, 1e6),
    ParameterSpec("reorder_window_s", float, 0.0, "messages up to this much older than the newest of their topic are sorted in (0: in arrival order); older ones are counted late", 0.0, 60.0),
    ParameterSpec("publish_rate_hz", float, 20.0, "odometry/slip_corrected (and TF) between period closes: the last estimate propagated on the open period's wheel increments, on incoming joint_states, at most this often in message time; 0: once per period only", 0.0, 1000.0),
    ParameterSpec("interim_update_rate_hz", float, 1.0, "between period closes, how often (message time) the published estimate is the filter's update on the open period's means so far (its noise scaled to their span, the filter itself left as it was), carried on the wheel increments in between; 0: carried from the last close only", 0.0, 100.0),
    ParameterSpec("warn_throttle_s", float, 10.0, "at most one input warning per this many seconds (wall time); the counts in /diagnostics are exact regardless", 0.0, 3600.0),
    # The filters' assumed noise, which IMU fields fuse, the gyro-bias state (issue 10): the rows
    # of estimators.FILTER_PARAMETERS, the one table the estimators read them by.
    *(ParameterSpec(name, type(default), default, description, low, high) for name, default, low, high, description in FILTER_PARAMETERS),
)
"""Every ``slip_estimator`` parameter."""

SPECS: dict[str, ParameterSpec] = {spec.name: spec for spec in SCHEMA}
DEFAULTS: dict[str, Any] = {spec.name: spec.default for spec in SCHEMA}
SOIL_VALUE_PARAMETERS = tuple(row[0] for row in _SOIL_FIELDS)


def validate(values: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Check ``values`` (any subset of :data:`SCHEMA`'s keys) and complete them with the
    defaults. Returns ``(parameters, warnings)``: one warning per unknown key (naming it).

    Raises ConfigError with one line naming the first bad key, its value and what is allowed;
    also for an unknown soil name and a soil by value that cannot bear the wheel."""
    warnings = [
        f"unknown parameter {key!r} ignored (known: {', '.join(SPECS)})"
        for key in values if key not in SPECS and key not in ROS_OWN_PARAMETERS and not key.startswith("qos_overrides.")
    ]
    params = dict(DEFAULTS)
    for key, value in values.items():
        if key in SPECS:
            params[key] = SPECS[key].check(value)
    soil_from_parameters(params)  # the soil must exist and be usable
    _check_joints_distinct(params)
    return params, warnings


def _check_joints_distinct(params: Mapping[str, Any]) -> None:
    """ConfigError (one line) if a steering joint is also a drive joint: all twelve must differ."""
    shared = [name for name in params["steer_joints"] if name in params["drive_joints"]]
    if shared:
        raise ConfigError(f"steer_joints = {_shown(params['steer_joints'])}: allowed is 6 names none of which is in drive_joints "
                          f"(all 12 joints distinct; also in drive_joints: {', '.join(shared)})")


def soil_from_parameters(params: Mapping[str, Any]) -> Soil:
    """The assumed soil: ``soil`` by name (``config/soils.yaml``) or, for ``by_value``, from
    the ``soil_*`` parameters; then mis-modelled by ``soil_error`` (:meth:`Soil.scaled`)
    unless that is 0. Raises ConfigError for an unknown name or a soil by value whose
    pressure-sinkage modulus ``kc / b + kphi`` (b the wheel width) is not positive."""
    name = str(params["soil"])
    if name == BY_VALUE:
        fields = {field: float(params[key]) * factor for key, field, factor, *_ in _SOIL_FIELDS}
        soil = Soil(name=BY_VALUE, **fields)
        width = load_rover().wheel_width
        modulus = soil.kc / width + soil.kphi
        if not modulus > 0.0:
            raise ConfigError(
                f"soil_kc = {params['soil_kc']!r}, soil_kphi = {params['soil_kphi']!r}: "
                f"allowed is soil_kc / {width:g} m (wheel width) + soil_kphi > 0 (the soil must bear the wheel)")
    else:
        try:
            soil = load_soil(name)
        except UnknownNameError:
            known = ", ".join(sorted(load_soils()))
            raise ConfigError(f"soil = {name!r}: allowed is one of {known}, {BY_VALUE}") from None
    error = float(params["soil_error"])
    return soil.scaled(error) if error != 0.0 else soil


# -- values as ROS reads them -----------------------------------------------------------------

_TRUE = frozenset("y Y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("n N no No NO false False FALSE off Off OFF".split())
_YAML_INF_NAN = frozenset(sign + word for sign in ("", "+", "-") for word in (".inf", ".Inf", ".INF")) | {".nan", ".NaN", ".NAN"}
_C_INT = re.compile(r"[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")  # strtol, base 0
_C_OCTAL = re.compile(r"[+-]?0[0-7]+")
_C_WORD = re.compile(r"[+-]?(?:inf|infinity|nan)", re.IGNORECASE)  # strtod's words
_C_DECIMAL = re.compile(r"[+-]?(?P<digits>[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")  # strtod
_C_HEX = re.compile(r"[+-]?0[xX](?P<digits>[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?")
_INT64 = (-(2**63), 2**63 - 1)
PARAMS_FILE_FORM = "a ROS 2 params file: NODE: {ros__parameters: {NAME: VALUE, ...}}, indented with spaces"
"""What a params file must look like, in words (for error messages)."""


def ros_scalar(text: str) -> Any:
    """An unquoted YAML scalar as rcl's params parser reads it (``-p`` values and params files
    alike): a bool (``true``, ``yes``, ``on``, ``y`` ... in rcl's spellings), else an integer
    (C ``strtol`` base 0: ``12``, ``-3``, ``010`` octal, ``0x1A``), else a float (C ``strtod``:
    ``8.2e5``, ``1e-3``, ``-1.0e7``, ``5.``, ``inf``, ``nan``, ``0x1p3``; and YAML's ``.inf``,
    ``-.inf``, ``.nan``), else the text itself. Out of range: an integer beyond 64 bits is the
    float, a float beyond a double's normal range (``1e400``, ``1e-310``) the text -- as rcl.
    ``""`` (nothing after ``NAME:``) is None: no value."""
    if text == "":
        return None
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    if _C_INT.fullmatch(text):
        value = int(text, 8) if _C_OCTAL.fullmatch(text) else int(text, 0)
        return value if _INT64[0] <= value <= _INT64[1] else float(value)  # strtol overflows, strtod reads it
    return _c_double(text)


def _c_double(text: str) -> float | str:
    """``text`` as C ``strtod`` reads a whole string (YAML's ``.inf``/``.nan`` too), or the text
    itself where it is no number or out of a double's normal range (strtod's ERANGE)."""
    if text in _YAML_INF_NAN or _C_WORD.fullmatch(text):
        return float(text.replace(".", "", 1))
    for pattern, convert in ((_C_DECIMAL, float), (_C_HEX, float.fromhex)):
        match = pattern.fullmatch(text)
        if match:
            try:
                value = convert(text)
            except OverflowError:  # float.fromhex beyond a double
                return text
            underflow = (value == 0.0 and match["digits"].strip("0.") != "") or 0.0 < abs(value) < sys.float_info.min
            return text if math.isinf(value) or underflow else value
    return text


_PLAIN = "tag:rover_slip_loc,2025:ros-scalar"


class RosYamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader with rcl's scalars: every unquoted, untagged scalar is
    :func:`ros_scalar` of its text (quoted ones stay strings), mapping keys are names (text,
    never converted: ``n:`` and ``y:`` are parameters, not booleans)."""

    def resolve(self, kind: type, value: str, implicit: tuple[bool, bool]) -> str:
        """The tag of a node: our own for a plain scalar, PyYAML's for anything else."""
        if kind is yaml.ScalarNode and implicit[0]:
            return _PLAIN
        return super().resolve(kind, value, implicit)

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        """A mapping whose plain keys are their text."""
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag == _PLAIN:
                key_node.tag = "tag:yaml.org,2002:str"
        return super().construct_mapping(node, deep=deep)


RosYamlLoader.add_constructor(_PLAIN, lambda loader, node: ros_scalar(loader.construct_scalar(node)))


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """A PyYAML error in one line: where (line, column or offset) and what."""
    if isinstance(exc, yaml.reader.ReaderError):
        return f"offset {exc.position}: character {exc.character!r} is not allowed in YAML"
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    problem = getattr(exc, "problem", None) or str(exc)
    if "'\\t'" in problem:
        problem += " (a tab: YAML is indented with spaces)"
    return " ".join(f"{where}{problem}".split())


def check_ros_value(where: str, value: Any) -> Any:
    """``value`` if ROS can hold it as a parameter (a bool, integer, float or string, or a
    list of one of these kinds), else a ConfigError naming ``where``."""
    kinds = (bool, int, float, str)
    if value is None:
        raise ConfigError(f"{where}: no value; allowed is a value (an empty string: '')")
    if isinstance(value, list):
        types = {type(item) for item in value}
        if len(types) <= 1 and types <= set(kinds):
            return value
        raise ConfigError(f"{where}: the list {_short(value)} mixes kinds; allowed is a list of values of one type "
                          "(bool, integer, float or string)")
    if type(value) not in kinds:
        raise ConfigError(f"{where}: {_short(value)} is no ROS parameter value; "
                          "allowed is a bool, integer, float, string or a list of one of these")
    return value


def parse_value(text: str, where: str) -> Any:
    """The value ``text`` of ``-p NAME:=text`` as ROS reads it (:class:`RosYamlLoader`, as a
    params file's), checked by :func:`check_ros_value`; ConfigError naming ``where``."""
    try:
        value = yaml.load(text, Loader=RosYamlLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: not a YAML value ({_yaml_problem(exc)}); allowed is a bool, number, string or [list]") from None
    return check_ros_value(where, value)


def parse_parameter_rule(rule: str) -> tuple[str, str, Any]:
    """``-p`` ``[NODE:]NAME:=VALUE`` as ``(node, name, value)`` (``node`` empty: every node).
    ConfigError naming the argument for no ``:=``, no name or no value."""
    where = f"-p {rule}"
    if ":=" not in rule:
        raise ConfigError(f"{where}: no ':='; allowed is -p NAME:=VALUE (e.g. -p soil:=drift)")
    name, _, text = rule.partition(":=")
    target, _, name = name.rpartition(":")
    if not name:
        raise ConfigError(f"{where}: no parameter name; allowed is -p NAME:=VALUE (e.g. -p soil:=drift)")
    if not text.strip():
        raise ConfigError(f"{where}: no value after ':='; allowed is -p NAME:=VALUE (an empty string: {name}:=\"''\")")
    return target, name, parse_value(text, where)


# -- params files ---------------------------------------------------------------------------


def _read_text(path: Path) -> str:
    """The text of ``path``; ConfigError naming it if it cannot be read or is not UTF-8 text."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read params file ({exc.strerror or exc}); allowed is {PARAMS_FILE_FORM}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text file (byte {raw[exc.start]:#04x} at offset {exc.start} is not UTF-8); "
                          f"allowed is {PARAMS_FILE_FORM}") from None


def _check_sections(path: Path, data: Mapping[str, Any], where: str = "") -> None:
    """rcl's layout: nested node/namespace keys down to ``ros__parameters``, a mapping whose
    leaves are ROS values (:func:`check_ros_value`); ConfigError naming the file and the key."""
    for key, value in data.items():
        name = f"{where}{key}"
        if key == "ros__parameters":
            if not isinstance(value, Mapping):
                raise ConfigError(f"{path}: {name} = {value!r}: allowed is a mapping NAME: VALUE")
            for param, leaf in _flatten(value).items():
                check_ros_value(f"{path}: {name}.{param}", leaf)
        elif isinstance(value, Mapping) and value:
            _check_sections(path, value, name + ".")
        else:
            raise ConfigError(f"{path}: {name}: no ros__parameters (found {_short(value)}); allowed is {PARAMS_FILE_FORM}")


def load_params_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A ROS 2 params file as data, with values as ROS reads them (:class:`RosYamlLoader`).

    Raises a one-line ConfigError naming the file and what is allowed for a file that is
    missing or unreadable, not UTF-8 text (binary garbage), not YAML (syntax, tabs: line and
    column), not a mapping at the top (a list, a scalar), or not laid out as rcl requires (a
    node without ``ros__parameters``, a value ROS cannot hold). An empty file gives ``{}``, as
    for rcl."""
    path = Path(path)
    text = _read_text(path)
    try:
        data = yaml.load(text, Loader=RosYamlLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML at {_yaml_problem(exc)}; allowed is {PARAMS_FILE_FORM}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        kind = "a list" if isinstance(data, list) else f"a single value ({_short(data)})"
        raise ConfigError(f"{path}: the top level is {kind}, not a mapping; allowed is {PARAMS_FILE_FORM}")
    _check_sections(path, data)
    return data


def _short(value: Any, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """ROS params-file nesting (``a: {b: 1}``) as dotted names (``a.b``)."""
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def node_sections(data: Mapping[str, Any], node_name: str = NODE_NAME) -> Iterable[str]:
    """The keys of a params file's mapping that apply to ``node_name`` (its base name or
    fully qualified name), in ROS order: wildcards first, then the node's own."""
    base = node_name.rsplit("/", 1)[-1]
    full = node_name if node_name.startswith("/") else "/" + node_name
    wild = [k for k in data if k in ("/**", "**")]
    own = [k for k in data if k not in wild and (k == base or k == full or str(k).rstrip("/").endswith("/" + base))]
    return wild + own


def read_params_file(path: str | os.PathLike[str], node_name: str = NODE_NAME, *, strict: bool = True) -> dict[str, Any]:
    """The values a ROS 2 params file gives ``node_name`` (``ros__parameters`` of its
    sections, flattened; read by :func:`load_params_yaml`). Raises ConfigError if the file has
    no section for the node (``strict``; else it gives nothing, as for ROS)."""
    path = Path(path)
    data = load_params_yaml(path)
    values: dict[str, Any] = {}
    sections = list(node_sections(data, node_name))
    for key in sections:
        section = data[key]
        if not isinstance(section.get("ros__parameters"), Mapping):
            raise ConfigError(f"{path}: {key}: no ros__parameters (found {_short(section)}); allowed is {PARAMS_FILE_FORM}")
        values.update(_flatten(section["ros__parameters"]))
    if not sections and strict:
        raise ConfigError(f"{path}: no {node_name}.ros__parameters (nor /**) section")
    return values


def load_parameters(path: str | os.PathLike[str] | None) -> tuple[dict[str, Any], list[str]]:
    """:func:`validate` of a params file (``None``: the defaults)."""
    return validate({} if path is None else read_params_file(path))
