"""Scenario definitions of the traversability study (METHOD §6, paper §3), loaded from YAML.

One scenario per file ``config/scenarios/NAME.yaml``; its name is the file's stem. The key
``kind`` says what a file describes. This module handles two kinds:

* ``drive`` (:class:`DriveScenario`): one simulated run — soil, slope, steering, speed control,
  duration, initial pose and speed, control period; optionally compared with the kinematic
  bicycle model (scenario 1, the loop; scenario 2, the slopes).
* ``trafficability`` (:class:`TrafficabilityScenario`): the limit-slope study of scenario 3.

Files of any other kind (e.g. the localization traverse of issue 4) are tolerated: they are
left out of :func:`list_scenarios`, and :func:`load_scenario` refuses them with a message
naming the kinds it handles. Every value is validated as the rest of the config is
(:func:`rover_slip_loc.physics.config.number`): a bad one raises :class:`ConfigError` naming the key,
the value and the allowed range. The YAML uses degrees, hours and m/h (units in the key names);
the dataclasses hold SI values (rad, s, m/s).
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from rover_slip_loc.physics.config import MH, Rover, check_choice, load_rover, load_soils, load_yaml, number, required
from rover_slip_loc.physics.config import check_keys as _check_keys  # the shared key check, under its old local name
from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_slip_loc.resources import config_path
from rover_slip_loc.physics.rover_model import PAPER, PER_WHEEL, VEHICLE_MODELS
from rover_slip_loc.physics.steering import ALL, PAIR_ANGLES, STEERING_MODES

DRIVE = "drive"
TRAFFICABILITY = "trafficability"
KNOWN_KINDS = (DRIVE, TRAFFICABILITY)

SPEED_MODES = ("pd", "open_loop")
MAX_SLOPE_DEG = 45.0  # steepest plane a drive scenario may use [deg]
MAX_BRACKET_DEG = 60.0  # steepest slope the trafficability bisection may try [deg]
MAX_STEER_DEG = 30.0  # |bicycle steering angle| limit [deg]: keeps every wheel's Ackermann angle below 90 deg
MAX_DURATION_H = 100.0
MAX_CONTROL_PERIOD_S = 3600.0
_NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")

_DRIVE_KEYS = (
    "kind", "description", "soil", "slope_deg", "steering", "speed_control", "duration_h",
    "control_period_s", "initial_pose", "initial_speed_mh", "kinematic_reference", "vehicle_model",
)
_STEERING_KEYS = ("mode", "steered_axles", "pair_angles")
_TRAFFICABILITY_KEYS = (
    "kind", "description", "soils", "slip_threshold", "target_speed_mh", "v_min_mh",
    "slope_range_deg", "tolerance_deg", "sweep_step_deg", "vehicle_model",
)


def scenario_dir() -> Path:
    """The directory of the scenario files, ``config/scenarios``."""
    return config_path("scenarios")


# --- validation helpers ----------------------------------------------------------------------


def _section(data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    value = required(data, key, where)
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}.{key} = {value!r}: must be a mapping")
    return value


def _choice(section: Mapping[str, Any], key: str, where: str, allowed: Sequence[str]) -> str:
    return check_choice(f"{where}.{key}", required(section, key, where), tuple(allowed))


def _soil_name(section: Mapping[str, Any], key: str, where: str, soils: Sequence[str]) -> str:
    value = required(section, key, where)
    if value not in soils:
        raise UnknownNameError(f"{where}.{key} = {value!r}: unknown soil; known soils: {', '.join(sorted(soils))}")
    return str(value)


def _optional_choice(section: Mapping[str, Any], key: str, where: str, allowed: Sequence[str], default: str) -> str:
    return _choice(section, key, where, allowed) if key in section else default


@dataclass(frozen=True)
class SteeringKeys:
    """The vehicle model and the steering geometry of a scenario (METHOD §1, §4)."""

    vehicle_model: str  # "paper" or "per_wheel" (rover_slip_loc.physics.rover_model.VEHICLE_MODELS)
    mode: str  # "front" or "front_rear": where the turn centre lies (rover_slip_loc.physics.steering.STEERING_MODES)
    steered_axles: str  # the mode's own axles (middle at 0) or "all" (six-wheel Ackermann, per_wheel only)
    pair_angles: str  # "ackermann" (inner and outer angles) or "equal"


def steering_keys(data: Mapping[str, Any], where: str, other_keys: Sequence[str] = ()) -> SteeringKeys:
    """The optional top-level key ``vehicle_model`` (default ``paper``) and the section ``steering``:
    ``mode``, and the optional ``steered_axles`` (default: the mode's own axles) and
    ``pair_angles`` (default ``ackermann``). The steered axles must be those whose turn centre
    the mode describes, or ``all``, which only the ``per_wheel`` vehicle model allows.
    ``other_keys``: further keys the caller reads from the section."""
    vehicle_model = _optional_choice(data, "vehicle_model", where, VEHICLE_MODELS, PAPER)
    steering = _section(data, "steering", where)
    where = f"{where}.steering"
    _check_keys(steering, (*_STEERING_KEYS, *other_keys), where)
    mode = _choice(steering, "mode", where, tuple(STEERING_MODES))
    allowed = (mode, ALL) if vehicle_model == PER_WHEEL else (mode,)
    axles = steering.get("steered_axles", mode)
    if axles not in allowed:
        raise ConfigError(f"{where}.steered_axles = {axles!r}: with mode {mode!r} and vehicle_model {vehicle_model!r} "
                          f"the allowed values are {', '.join(allowed)}")
    return SteeringKeys(vehicle_model, mode, str(axles), _optional_choice(steering, "pair_angles", where, PAIR_ANGLES, PAIR_ANGLES[0]))


def _text(section: Mapping[str, Any], key: str, where: str) -> str:
    value = section.get(key, "")
    if not isinstance(value, str):
        raise ConfigError(f"{where}.{key} = {value!r}: must be a string")
    return value


def _boolean(section: Mapping[str, Any], key: str, where: str) -> bool:
    value = required(section, key, where)
    if not isinstance(value, bool):
        raise ConfigError(f"{where}.{key} = {value!r}: must be true or false")
    return value


# --- the scenarios ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SpeedControl:
    """How the wheel rate is set (METHOD §5).

    ``pd``: the PD speed loop of Eqs. 12–13 at its quasi-static fixed point ``V = Vd``, with the
    commanded speed ``Vbar = Omega R`` held within ``[v_min, v_max]``. ``open_loop``: a constant
    reference wheel rate ``Omega = commanded_speed / R``.
    """

    mode: str  # "pd" or "open_loop"
    target_speed: float | None  # Vd [m/s] (pd)
    commanded_speed: float | None  # Vbar = Omega R [m/s] (open_loop)
    v_min: float  # lower hold of Vbar [m/s] (pd; the runner's default for open_loop)


@dataclass(frozen=True)
class DriveScenario:
    """One simulated run (kind ``drive``), SI units."""

    kind: ClassVar[str] = DRIVE
    name: str
    description: str
    soil: str  # soil name in config/soils.yaml
    slope: float  # inclination i [rad], the plane rising towards world +Y
    steering_mode: str  # "front" or "front_rear": where the turn centre lies (rover_slip_loc.physics.steering.STEERING_MODES)
    steered_axles: str  # "front", "front_rear" (the mode's own axles) or "all" (per_wheel only)
    pair_angles: str  # "ackermann" (inner and outer angles) or "equal"
    vehicle_model: str  # "paper" or "per_wheel" (rover_slip_loc.physics.rover_model.VEHICLE_MODELS)
    steer: float  # bicycle steering angle delta [rad], positive to the left
    speed: SpeedControl
    duration: float  # [s]
    control_period: float  # [s]
    x0: float  # initial X [m]
    y0: float  # initial Y [m]
    psi0: float  # initial heading [rad], from +X counter-clockwise
    initial_speed: float  # u0 [m/s] (the stiff model's start; the quasi-static runner starts balanced)
    kinematic_reference: bool  # also compare with the kinematic bicycle model

    @property
    def pose0(self) -> tuple[float, float, float]:
        return (self.x0, self.y0, self.psi0)

    @property
    def slope_deg(self) -> float:
        return math.degrees(self.slope)

    @property
    def duration_h(self) -> float:
        return self.duration / 3600.0


@dataclass(frozen=True)
class TrafficabilityScenario:
    """The trafficability-limit study (kind ``trafficability``), SI units."""

    kind: ClassVar[str] = TRAFFICABILITY
    name: str
    description: str
    soils: tuple[str, ...]
    slip_threshold: float  # steady slip at or above which a slope is untrafficable [-]
    target_speed: float  # Vd [m/s]
    v_min: float  # [m/s]
    slope_low: float  # bisection bracket [rad]
    slope_high: float  # [rad]
    tolerance: float  # bisection tolerance [rad]
    sweep_step: float  # step of the slip-versus-slope curve [rad]
    vehicle_model: str  # "paper" or "per_wheel"


Scenario = DriveScenario | TrafficabilityScenario


def _speed_control(data: Mapping[str, Any], where: str, rover: Rover) -> SpeedControl:
    section = _section(data, "speed_control", where)
    where = f"{where}.speed_control"
    mode = _choice(section, "mode", where, SPEED_MODES)
    v_max_mh = rover.v_max / MH
    if mode == "pd":
        _check_keys(section, ("mode", "target_speed_mh", "v_min_mh"), where)
        v_min_mh = number(section, "v_min_mh", where, low=0.0, high=v_max_mh, low_open=True, high_open=True)
        target = number(section, "target_speed_mh", where, low=v_min_mh, high=v_max_mh, low_open=True)
        return SpeedControl(mode, target * MH, None, v_min_mh * MH)
    _check_keys(section, ("mode", "commanded_speed_mh"), where)
    commanded = number(section, "commanded_speed_mh", where, low=0.0, high=v_max_mh, low_open=True)
    return SpeedControl(mode, None, commanded * MH, 0.001)


def _parse_drive(name: str, data: Mapping[str, Any], rover: Rover, soils: Sequence[str]) -> DriveScenario:
    where = name
    _check_keys(data, _DRIVE_KEYS, where)
    steering = _section(data, "steering", where)
    keys = steering_keys(data, where, ("steer_deg",))
    pose = _section(data, "initial_pose", where)
    _check_keys(pose, ("x_m", "y_m", "heading_deg"), f"{where}.initial_pose")
    return DriveScenario(
        name=name,
        description=_text(data, "description", where),
        soil=_soil_name(data, "soil", where, soils),
        slope=math.radians(number(data, "slope_deg", where, low=0.0, high=MAX_SLOPE_DEG)),
        steering_mode=keys.mode,
        steered_axles=keys.steered_axles,
        pair_angles=keys.pair_angles,
        vehicle_model=keys.vehicle_model,
        steer=math.radians(number(steering, "steer_deg", f"{where}.steering", low=-MAX_STEER_DEG, high=MAX_STEER_DEG)),
        speed=_speed_control(data, where, rover),
        duration=3600.0 * number(data, "duration_h", where, low=0.0, high=MAX_DURATION_H, low_open=True),
        control_period=number(data, "control_period_s", where, low=0.0, high=MAX_CONTROL_PERIOD_S, low_open=True),
        x0=number(pose, "x_m", f"{where}.initial_pose"),
        y0=number(pose, "y_m", f"{where}.initial_pose"),
        psi0=math.radians(number(pose, "heading_deg", f"{where}.initial_pose", low=-360.0, high=360.0)),
        initial_speed=MH * number(data, "initial_speed_mh", where, low=0.0, high=rover.v_max / MH),
        kinematic_reference=_boolean(data, "kinematic_reference", where),
    )


def _parse_trafficability(name: str, data: Mapping[str, Any], rover: Rover, soils: Sequence[str]) -> TrafficabilityScenario:
    where = name
    _check_keys(data, _TRAFFICABILITY_KEYS, where)
    names = data.get("soils")
    if not isinstance(names, list) or not names:
        raise ConfigError(f"{where}.soils = {names!r}: must be a non-empty list of soil names")
    chosen = tuple(_soil_name({"soils": s}, "soils", where, soils) for s in names)
    v_max_mh = rover.v_max / MH
    v_min_mh = number(data, "v_min_mh", where, low=0.0, high=v_max_mh, low_open=True, high_open=True)
    bracket = data.get("slope_range_deg")
    if not isinstance(bracket, list) or len(bracket) != 2:
        raise ConfigError(f"{where}.slope_range_deg = {bracket!r}: must be a list [low, high] of two numbers")
    low = number({"slope_range_deg[0]": bracket[0]}, "slope_range_deg[0]", where, low=0.0, high=MAX_BRACKET_DEG, high_open=True)
    high = number({"slope_range_deg[1]": bracket[1]}, "slope_range_deg[1]", where, low=low, high=MAX_BRACKET_DEG, low_open=True)
    return TrafficabilityScenario(
        name=name,
        description=_text(data, "description", where),
        soils=chosen,
        slip_threshold=number(data, "slip_threshold", where, low=0.0, high=1.0, low_open=True, high_open=True),
        target_speed=MH * number(data, "target_speed_mh", where, low=v_min_mh, high=v_max_mh, low_open=True),
        v_min=MH * v_min_mh,
        slope_low=math.radians(low),
        slope_high=math.radians(high),
        tolerance=math.radians(number(data, "tolerance_deg", where, low=0.0, high=1.0, low_open=True)),
        sweep_step=math.radians(number(data, "sweep_step_deg", where, low=0.0, high=10.0, low_open=True)),
        vehicle_model=_optional_choice(data, "vehicle_model", where, VEHICLE_MODELS, PAPER),
    )


_PARSERS = {DRIVE: _parse_drive, TRAFFICABILITY: _parse_trafficability}


def parse_scenario(name: str, data: Mapping[str, Any], rover: Rover | None = None, soils: Sequence[str] | None = None) -> Scenario:
    """Validate a scenario mapping (as read from YAML) of a kind this module handles."""
    kind = data.get("kind")
    if kind not in _PARSERS:
        raise ConfigError(f"{name}.kind = {kind!r}: this loader handles the kinds {', '.join(KNOWN_KINDS)}")
    rover = rover or load_rover()
    soils = tuple(soils) if soils is not None else tuple(load_soils())
    return _PARSERS[kind](name, data, rover, soils)


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``data`` with dotted keys replaced, e.g. ``{"steering.steer_deg": 3.0}``."""
    result: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()}
    for dotted, value in overrides.items():
        head, _, tail = dotted.partition(".")
        if tail:
            section = result.get(head)
            result[head] = dict(section) if isinstance(section, Mapping) else {}
            result[head][tail] = value
        else:
            result[head] = value
    return result


def _all_files() -> dict[str, Path]:
    directory = scenario_dir()
    if not directory.is_dir():
        return {}
    return {path.stem: path for path in sorted(directory.glob("*.yaml"))}


def all_scenario_names() -> list[str]:
    """Names of every scenario file, of any kind, sorted."""
    return list(_all_files())


def scenario_kind(name: str) -> object:
    """The ``kind`` of scenario file ``name`` (None when the file has none)."""
    return load_yaml(_all_files()[name]).get("kind")


def list_scenarios(kinds: Sequence[str] = KNOWN_KINDS) -> list[str]:
    """Names of the scenario files whose ``kind`` is one of ``kinds``, sorted. Files of other
    kinds (or without one) are skipped, so other studies can keep their files alongside."""
    return [name for name, path in _all_files().items() if load_yaml(path).get("kind") in kinds]


def load_scenario(name: str, overrides: Mapping[str, Any] | None = None, *, rover: Rover | None = None) -> Scenario:
    """The validated scenario ``config/scenarios/<name>.yaml``, with ``overrides`` (dotted keys
    of the YAML, in its units, e.g. ``{"duration_h": 0.2}``) applied before validation.

    Raises UnknownNameError listing the known scenarios when there is no such file, and
    ConfigError when its kind is not one this loader handles or a value is bad.
    """
    files = _all_files()
    if not isinstance(name, str) or not _NAME_PATTERN.match(name) or name not in files:
        raise UnknownNameError(f"unknown scenario {name!r}; known scenarios: {', '.join(list_scenarios()) or '(none)'}")
    data = load_yaml(files[name])
    if data.get("kind") not in _PARSERS:
        raise ConfigError(
            f"scenario {name!r} is of kind {data.get('kind')!r}; this loader handles the kinds {', '.join(KNOWN_KINDS)} "
            f"(scenarios: {', '.join(list_scenarios())})"
        )
    if overrides:
        data = apply_overrides(data, overrides)
    return parse_scenario(name, data, rover)
