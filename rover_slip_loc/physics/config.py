"""Soil and rover parameters (paper Tables 1–2, METHOD.md §2–§3), loaded and validated.

Every value is checked at load time; a bad one raises :class:`ConfigError` naming the key,
the value and the allowed range. Inside the code everything is SI (angles in radians).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_slip_loc.resources import config_path

KMH = 1000.0 / 3600.0  # m/s per km/h
MH = 1.0 / 3600.0  # m/s per m/h


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, with an error naming the file when it is not one."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a YAML mapping, got {type(data).__name__}")
    return data


def check_choice(key: str, value: object, allowed: tuple[str, ...]) -> str:
    """``value`` if it is one of ``allowed``, else a ConfigError naming ``key`` and the allowed values."""
    if value not in allowed:
        raise ConfigError(f"{key} = {value!r}: allowed values are {', '.join(allowed)}")
    return str(value)


def check_keys(section: Mapping[str, Any], allowed: Sequence[str], where: str) -> None:
    """A ConfigError for the first key of ``section`` that is not one of ``allowed``, naming them."""
    for key in section:
        if key not in allowed:
            raise ConfigError(f"{where}: unknown key '{key}'; allowed keys: {', '.join(allowed)}")


def required(section: Mapping[str, Any], key: str, where: str) -> Any:
    """``section[key]``, or a ConfigError naming the missing key and where it was expected."""
    if key not in section:
        raise ConfigError(f"{where}: missing key '{key}'")
    return section[key]


def number(
    section: Mapping[str, Any],
    key: str,
    where: str,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``section[key]`` as a finite float within the given range, or a ConfigError."""
    value = required(section, key, where)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}.{key} = {value!r}: must be a finite number")
    below = value <= low if low_open else value < low
    above = value >= high if high_open else value > high
    if below or above:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        raise ConfigError(f"{where}.{key} = {value!r}: allowed range is {lo}{low}, {high}{hi}")
    return float(value)


def number_list(section: Mapping[str, Any], key: str, where: str, length: int) -> tuple[float, ...]:
    """``section[key]`` as a list of ``length`` finite floats."""
    values = required(section, key, where)
    if not isinstance(values, list) or len(values) != length:
        raise ConfigError(f"{where}.{key} = {values!r}: must be a list of {length} numbers")
    items = {str(i): v for i, v in enumerate(values)}
    return tuple(number(items, str(i), f"{where}.{key}") for i in range(length))


@dataclass(frozen=True)
class Soil:
    """Bekker–Wong soil parameters (SI; ``phi`` in radians)."""

    name: str
    c: float  # cohesion [Pa]
    phi: float  # internal friction angle [rad]
    n: float  # sinkage exponent [-]
    kc: float  # cohesive modulus [N/m^(n+1)]
    kphi: float  # frictional modulus [N/m^(n+2)]
    kx: float  # longitudinal shear deformation modulus Kx [m]
    ky: float  # lateral shear deformation modulus Ky [m]
    rho: float  # bulk density [kg/m^3]

    @classmethod
    def from_mapping(cls, name: str, section: Mapping[str, Any]) -> Soil:
        where = f"soils.{name}"
        if not isinstance(section, Mapping):
            raise ConfigError(f"{where} must be a mapping of soil parameters")
        return cls(
            name=name,
            c=number(section, "c", where, low=0.0),
            phi=math.radians(number(section, "phi_deg", where, low=0.0, high=90.0, low_open=True, high_open=True)),
            n=number(section, "n", where, low=0.0, low_open=True),
            kc=number(section, "kc", where),
            kphi=number(section, "kphi", where),
            kx=number(section, "shear_modulus_x_m", where, low=0.0, low_open=True),
            ky=number(section, "shear_modulus_y_m", where, low=0.0, low_open=True),
            rho=number(section, "density_kgm3", where, low=0.0, low_open=True),
        )

    def scaled(self, error: float, name: str | None = None) -> Soil:
        """The soil mis-modelled by a relative ``error`` (METHOD §7): c and cohesion-like terms
        up, friction and density down, e.g. drift with error 0.1 -> c 583 Pa, phi 23.76 deg,
        rho 1035 kg/m^3."""
        return replace(
            self,
            name=name or f"{self.name}{error:+.0%}",
            c=self.c * (1.0 + error),
            phi=self.phi * (1.0 - error),
            rho=self.rho * (1.0 - error),
        )


@dataclass(frozen=True)
class Rover:
    """Six-wheel rover geometry and mass (paper Table 1), SI."""

    mass: float
    yaw_inertia: float
    axle_x: tuple[float, float, float]
    side_y: tuple[float, float]  # y of the left and right wheels [m]
    wheelbase: float
    wheel_radius: float
    wheel_width: float
    kingpin_distance: float
    tyre_pressure: float
    v_max: float
    v_nominal: float
    gravity: float

    @classmethod
    def from_mapping(cls, section: Mapping[str, Any]) -> Rover:
        where = "rover"
        if not isinstance(section, Mapping):
            raise ConfigError("rover must be a mapping of rover parameters")
        positive = {"low": 0.0, "low_open": True}
        return cls(
            mass=number(section, "mass_kg", where, **positive),
            yaw_inertia=number(section, "yaw_inertia_kgm2", where, **positive),
            axle_x=number_list(section, "axle_x_m", where, 3),  # type: ignore[arg-type]
            side_y=number_list(section, "wheel_y_m", where, 2),  # type: ignore[arg-type]
            wheelbase=number(section, "wheelbase_m", where, **positive),
            wheel_radius=number(section, "wheel_radius_m", where, **positive),
            wheel_width=number(section, "wheel_width_m", where, **positive),
            kingpin_distance=number(section, "kingpin_distance_m", where, **positive),
            tyre_pressure=number(section, "tyre_ground_pressure_pa", where, **positive),
            v_max=number(section, "v_max_kmh", where, **positive) * KMH,
            v_nominal=number(section, "v_nominal_kmh", where, **positive) * KMH,
            gravity=number(section, "gravity_mps2", where, **positive),
        )

    @property
    def n_wheels(self) -> int:
        return 6

    @functools.cached_property
    def wheel_x(self) -> np.ndarray:
        """x of wheels 1L, 1R, 2L, 2R, 3L, 3R [m], shape (6,) (computed once, read-only)."""
        return _read_only(np.repeat(np.asarray(self.axle_x), 2))

    @functools.cached_property
    def wheel_y(self) -> np.ndarray:
        """y of wheels 1L, 1R, 2L, 2R, 3L, 3R [m], shape (6,) (computed once, read-only)."""
        return _read_only(np.tile(np.asarray(self.side_y), 3))

    def static_wheel_load(self, slope: float = 0.0) -> float:
        """W = m g cos(i) / n_w [N] (METHOD §2: equal loads, no load transfer)."""
        return self.mass * self.gravity * math.cos(slope) / self.n_wheels


WHEEL_NAMES = ("1L", "1R", "2L", "2R", "3L", "3R")


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def load_soils(path: str | Path | None = None) -> dict[str, Soil]:
    """All soils of ``config/soils.yaml`` (or ``path``), validated."""
    path = Path(path) if path else config_path("soils.yaml")
    data = load_yaml(path)
    soils = data.get("soils")
    if not isinstance(soils, dict) or not soils:
        raise ConfigError(f"{path}: missing key 'soils' (a mapping of soil name to parameters)")
    return {name: Soil.from_mapping(str(name), section) for name, section in soils.items()}


def load_soil(name: str, path: str | Path | None = None) -> Soil:
    """One soil by name, or an UnknownNameError listing the known ones."""
    soils = load_soils(path)
    if name not in soils:
        raise UnknownNameError(f"unknown soil '{name}'; known soils: {', '.join(sorted(soils))}")
    return soils[name]


def load_rover(path: str | Path | None = None) -> Rover:
    """The rover of ``config/rover_exomars.yaml`` (or ``path``), validated."""
    path = Path(path) if path else config_path("rover_exomars.yaml")
    return Rover.from_mapping(required(load_yaml(path), "rover", str(path)))
