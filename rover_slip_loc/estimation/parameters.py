"""The ``slip_estimator`` parameters: one table, read by the node and by ``evaluate --params``.

:data:`SCHEMA` holds one :class:`ParameterSpec` per parameter -- name, type, default, allowed
values, description, read-only. From it

* the node (:mod:`rover_slip_loc.ros.slip_estimator`) declares every parameter with its value,
  type, description and range (``ros2 param describe`` / ``dump`` show them);
* :func:`validate` checks a set of values -- the node's and a params file's alike -- and
  raises :class:`~rover_slip_loc.errors.ConfigError` with one line naming the key, the value
  and what is allowed; unknown keys come back as warnings naming them;
* a test checks that ``config/slip_estimator.yaml`` holds exactly :data:`SCHEMA`'s keys.

A new parameter is one new row here (and a line in the YAML). Pure Python: no rclpy.
"""
from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_slip_loc.estimation.estimators import FILTER_PARAMETERS
from rover_slip_loc.physics.config import Soil, load_rover, load_soil, load_soils, load_yaml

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
    ``nonempty`` refuses ``""``); ``read_only``: read once at start-up (``param set`` refused)."""

    name: str
    type: type
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    nonempty: bool = False
    read_only: bool = True

    @property
    def allowed(self) -> str:
        """What is allowed, in words (for error messages and descriptors)."""
        if self.type is bool:
            return "true or false"
        if self.type is str:
            if self.choices:
                return "one of " + ", ".join(self.choices)
            return "a non-empty string" if self.nonempty else "a string"
        kind = "an integer" if self.type is int else "a finite float (with a decimal point)"
        if self.low is None and self.high is None:
            return kind
        return f"{kind} in [{_g(self.low)}, {_g(self.high)}]"

    def check(self, value: Any) -> Any:
        """``value`` if it is allowed, else a ConfigError naming the key, value and rule.

        ROS does not convert between parameter types, so an integer is refused where a float
        is expected (``1`` for ``1.0``), as ``rclpy`` would refuse it."""
        ok = _is_type(value, self.type)
        if ok and self.type is float:
            ok = math.isfinite(value)
        if ok and self.type in (int, float):
            ok = (self.low is None or value >= self.low) and (self.high is None or value <= self.high)
        if ok and self.type is str:
            ok = (not self.choices or value in self.choices) and not (self.nonempty and not value)
        if not ok:
            raise ConfigError(f"{self.name} = {value!r}: allowed is {self.allowed}")
        return value


def _g(x: float | None) -> str:
    return "-inf" if x is None else f"{x:g}"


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
    ParameterSpec("input_qos", str, "reliable", "reliability of the joint_states and imu/data subscriptions: reliable, or best_effort for sensor-data publishers (SensorDataQoS)", choices=("reliable", "best_effort")),
    ParameterSpec("input_depth", int, 2000, "history depth of each input subscription: large enough for a whole traverse published in one burst", 1, 1_000_000),
    ParameterSpec("sample_period_s", float, 60.0, "expected sensor cadence [s]: stamps further apart than 1.5 periods count as lost epochs", 1e-3, 1e6),
    ParameterSpec("max_bridged_gap_periods", float, 5.0, "a gap between used measurements of more than this many periods is not bridged with the stale rates: the pose is held and its covariance grown", 1.0, 1e6),
    ParameterSpec("max_pending", int, 10, "messages per topic waiting for their partner of the same stamp", 1, 1000),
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
    return params, warnings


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


# -- params files ---------------------------------------------------------------------------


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
    sections, flattened). Raises ConfigError if the file has no section for the node
    (``strict``; else it gives nothing, as for ROS)."""
    path = Path(path)
    data = load_yaml(path)
    values: dict[str, Any] = {}
    sections = list(node_sections(data, node_name))
    for key in sections:
        section = data[key]
        if not isinstance(section, Mapping) or not isinstance(section.get("ros__parameters"), Mapping):
            raise ConfigError(f"{path}: {key}: expected a mapping with ros__parameters")
        values.update(_flatten(section["ros__parameters"]))
    if not sections and strict:
        raise ConfigError(f"{path}: no {node_name}.ros__parameters (nor /**) section")
    return values


def load_parameters(path: str | os.PathLike[str] | None) -> tuple[dict[str, Any], list[str]]:
    """:func:`validate` of a params file (``None``: the defaults)."""
    return validate({} if path is None else read_params_file(path))
