"""Terrain worlds of issue 13: a soil-class grid and a smooth height field, from a fixed seed.

One world per file ``config/worlds/NAME.yaml`` (every key documented inline there); its name is
the file's stem. Everything random in a world comes from its ``seed``, through three separate
streams (``numpy.random.default_rng([seed, k])``: k = 1 the soil patches, 2 the hills, 3 the
hazards), so that changing the hazards leaves the soil and the hills of a seed unchanged.

* **Soil classes.** A white-noise field on the grid, smoothed by a Gaussian of
  ``patch_scale_m``, is cut at its quantiles into bands that cover the configured area
  fractions: class 0 where the field is lowest, the last class where it is highest. Class
  ``k`` is the soil named ``classes[k]`` (a name of ``config/soils.yaml``). Row 0 of the grid
  is its SOUTH edge (``y = origin_y``), column 0 its west edge (``x = origin_x``); cell
  ``(row, col)`` covers ``[origin + (col, row) * resolution, origin + (col+1, row+1) * resolution)``.
* **Height.** A sum of Fourier modes ``h = sum_k a_k cos(k_k . p + phase_k)`` (analytic
  gradient), scaled so that the steepest slope over the grid's area is ``max_slope_deg``.
* **Gravity.** On the local tangent plane: slope ``i = atan |grad h|`` rising towards the
  azimuth of ``grad h``, through
  :func:`rover_slip_loc.physics.rover_model.gravity_in_body` (body x forward, y left, z up).

Modelling decision: the rover's planar kinematics (Eq. 11) integrate the map coordinates
(x east, y north) as METHOD §4 integrates the slope-plane coordinates: the map is taken as the
developed surface (its metric error is 1 - cos i, at most 3.4 % of a step on a 15° slope, and
the estimators share it). The height field acts through gravity only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.optimize import minimize

from rover_slip_loc.errors import ConfigError, OutsideGridError, UnknownNameError
from rover_slip_loc.physics.config import MH, check_keys, load_soils, load_yaml, number, number_list, required
from rover_slip_loc.physics.rover_model import gravity_in_body
from rover_slip_loc.resources import config_path
from rover_sim.world.controllers import PathGains
from rover_sim.world.scenarios import SteeringKeys, steering_keys
from rover_sim.world.traverse import Hazards, draw_hazards

SOIL_STREAM, HEIGHT_STREAM, HAZARD_STREAM = 1, 2, 3  # default_rng([seed, stream]) of each random part
MAX_WORLD_SLOPE_DEG = 25.0  # steepest max_slope_deg a world may ask for [deg]
_KEYS = ("kind", "description", "seed", "area_m", "cell_size_m", "soil", "terrain", "start", "waypoints_m",
         "vehicle_model", "steering", "guidance", "hazards")
_SOIL_KEYS = ("classes", "area_fractions", "patch_scale_m")
_TERRAIN_KEYS = ("max_slope_deg", "modes", "wavelength_m", "gradient_azimuth_deg")
_GUIDANCE_KEYS = ("target_speed_mh", "v_min_mh", "waypoint_radius_m", "approach_radius_m", "approach_steer_gain",
                  "arrival_tolerance_m", "line_gain_distance_radpm", "line_gain_heading", "max_steer_deg", "control_period_s",
                  "max_duration_h")
_HAZARD_KEYS = ("count", "radius_m", "clearance_m", "rover_half_width_m")


def world_dir() -> Path:
    """The directory of the world files, ``config/worlds``."""
    return config_path("worlds")


def list_worlds() -> list[str]:
    """The names of the world files, sorted."""
    return sorted(p.stem for p in world_dir().glob("*.yaml"))


@dataclass(frozen=True, eq=False)
class HeightField:
    """``h(x, y) = sum_k amplitude_k cos(wavevector_k . (x, y) + phase_k)`` [m]; shapes (k,), (k, 2), (k,)."""

    amplitude: np.ndarray  # [m]
    wavevector: np.ndarray  # [rad/m]
    phase: np.ndarray  # [rad]

    def _argument(self, x, y):
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return np.multiply.outer(x, self.wavevector[:, 0]) + np.multiply.outer(y, self.wavevector[:, 1]) + self.phase

    def height(self, x, y):
        """h [m] at (x, y) [m] (scalars or arrays of one shape)."""
        return np.cos(self._argument(x, y)) @ self.amplitude

    def gradient(self, x, y) -> tuple[Any, Any]:
        """(dh/dx, dh/dy) [-] at (x, y), analytic."""
        s = np.sin(self._argument(x, y)) * self.amplitude
        return -(s @ self.wavevector[:, 0]), -(s @ self.wavevector[:, 1])

    def slope_gradient(self, x: float, y: float) -> tuple[float, float]:
        """:meth:`gradient` at one point, as floats, without numpy's broadcasting overhead."""
        gx = gy = 0.0
        for a, (kx, ky), ph in zip(self._amplitude_list, self._wavevector_list, self._phase_list):
            s = a * math.sin(kx * x + ky * y + ph)
            gx -= s * kx
            gy -= s * ky
        return gx, gy

    def __post_init__(self) -> None:
        # Python floats for the per-substep gradient of the simulation (called tens of thousands of times).
        object.__setattr__(self, "_amplitude_list", [float(a) for a in self.amplitude])
        object.__setattr__(self, "_wavevector_list", [(float(k[0]), float(k[1])) for k in self.wavevector])
        object.__setattr__(self, "_phase_list", [float(p) for p in self.phase])

    def scaled(self, factor: float) -> HeightField:
        return HeightField(self.amplitude * factor, self.wavevector, self.phase)


@dataclass(frozen=True)
class Guidance:
    """The ``guidance`` keys of a world (SI, radians): see :mod:`rover_sim.world.world_traverse`."""

    target_speed: float  # Vd [m/s]: the open-loop wheel rate is Vd / R
    v_min: float  # [m/s] the slowest commanded speed of the final approach
    waypoint_radius: float  # [m]
    approach_radius: float  # [m]
    approach_steer_gain: float  # [rad/rad]
    arrival_tolerance: float  # [m]
    line_gains: PathGains  # Eq. 14's Kd [rad/m] and Kh [rad/rad]
    max_steer: float  # [rad]
    control_period: float  # [s]
    max_duration: float  # [s]


@dataclass(frozen=True)
class HazardSpec:
    """The ``hazards`` keys of a world."""

    count: int
    radius: tuple[float, float]  # [m]
    clearance: float  # [m] edge to planned route
    rover_half_width: float  # [m]


@dataclass(frozen=True, eq=False)
class World:
    """A terrain world (see the module doc). Positions in metres (x east, y north), angles in
    radians; ``soil_grid`` is (ny, nx) uint8 of class ids into ``class_names``, row 0 at the
    south edge ``y = origin[1]``."""

    name: str
    seed: int
    description: str
    class_names: tuple[str, ...]  # class id -> soil name of config/soils.yaml
    soil_grid: np.ndarray  # (ny, nx) uint8, read-only
    resolution: float  # cell size [m]
    origin: tuple[float, float]  # (x, y) of the grid's lower-left (south-west) corner [m]
    height_field: HeightField
    max_slope: float  # the configured steepest slope over the grid [rad]
    start: tuple[float, float, float]  # (x, y, heading) [m, m, rad]
    waypoints: tuple[tuple[float, float], ...]  # after the start, in order; the last is the target [m]
    steering: SteeringKeys
    guidance: Guidance
    hazards: Hazards  # none drawn: empty arrays
    hazard_spec: HazardSpec | None
    area_fractions: tuple[float, ...]  # configured share of each class

    # -- the grid ----------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return self.soil_grid.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m] of the grid."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution

    def cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) of the cells holding (x, y) (scalars or arrays); OutsideGridError outside."""
        col = np.floor((np.asarray(x, dtype=float) - self.origin[0]) / self.resolution).astype(int)
        row = np.floor((np.asarray(y, dtype=float) - self.origin[1]) / self.resolution).astype(int)
        ny, nx = self.shape
        outside = (row < 0) | (row >= ny) | (col < 0) | (col >= nx)
        if np.any(outside):
            bad = np.flatnonzero(np.atleast_1d(outside))[0]
            px, py = np.atleast_1d(np.asarray(x, dtype=float))[bad], np.atleast_1d(np.asarray(y, dtype=float))[bad]
            x_min, x_max, y_min, y_max = self.extent
            raise OutsideGridError(f"world {self.name}: ({px:.2f}, {py:.2f}) m is outside its grid "
                                   f"x in [{x_min:g}, {x_max:g}), y in [{y_min:g}, {y_max:g}) m")
        return row, col

    def soil_id_at(self, x, y):
        """Class id(s) at (x, y) [m] (scalars or arrays)."""
        row, col = self.cell(x, y)
        return self.soil_grid[row, col]

    def soil_at(self, x: float, y: float) -> str:
        """The soil name under (x, y) [m]."""
        return self.class_names[int(self.soil_id_at(x, y))]

    def soil_probabilities(self, x: float, y: float) -> dict[str, float]:
        """The truth as a soil map: probability 1 for the soil under (x, y) [m] (the
        ``soil_probabilities(x, y) -> Mapping[str, float]`` a soil-model bank consumes)."""
        return {self.soil_at(x, y): 1.0}

    @property
    def class_shares(self) -> dict[str, float]:
        """Share of the grid's cells of each class."""
        counts = np.bincount(self.soil_grid.ravel(), minlength=len(self.class_names))
        return {name: float(c) / self.soil_grid.size for name, c in zip(self.class_names, counts)}

    @property
    def assumed_soil(self) -> str:
        """The prevailing class (largest share of the grid): what a rover without a map assumes."""
        shares = self.class_shares
        return max(self.class_names, key=lambda name: shares[name])

    # -- the height field --------------------------------------------------------------------

    def height(self, x, y):
        """Height [m] at (x, y) [m] (scalars or arrays)."""
        return self.height_field.height(x, y)

    def gradient(self, x, y):
        """(dh/dx, dh/dy) [-] at (x, y) [m] (scalars or arrays), analytic."""
        return self.height_field.gradient(x, y)

    def slope(self, x, y):
        """Inclination of the tangent plane [rad] at (x, y)."""
        gx, gy = self.gradient(x, y)
        return np.arctan(np.hypot(gx, gy))

    def gravity_body(self, x: float, y: float, psi: float, g: float) -> np.ndarray:
        """Gravity [m/s^2] in the body frame (x forward, y left, z up on the local tangent
        plane), shape (3,), for heading ``psi`` [rad] at (x, y) [m]; ``g`` its magnitude."""
        gx, gy = self.height_field.slope_gradient(x, y)
        steepness = math.hypot(gx, gy)
        return gravity_in_body(math.atan(steepness), psi, g, uphill_azimuth=math.atan2(gy, gx))

    # -- the route ---------------------------------------------------------------------------

    @property
    def target(self) -> tuple[float, float]:
        return self.waypoints[-1]

    @property
    def route(self) -> np.ndarray:
        """The planned polyline: start, then the waypoints, (n + 1, 2) [m]."""
        return np.array([self.start[:2], *self.waypoints], dtype=float)

    @property
    def route_length(self) -> float:
        """Length of the planned polyline [m]."""
        return float(np.sum(np.hypot(*np.diff(self.route, axis=0).T)))


# -- generation ----------------------------------------------------------------------------------


def soil_classes(seed: int, shape: tuple[int, int], resolution: float, patch_scale: float, fractions: tuple[float, ...]) -> np.ndarray:
    """The (ny, nx) uint8 class grid: smoothed white noise cut at the quantiles of ``fractions``."""
    rng = np.random.default_rng([seed, SOIL_STREAM])
    field = gaussian_filter(rng.standard_normal(shape), sigma=patch_scale / resolution, mode="reflect")
    cuts = np.quantile(field, np.cumsum(fractions)[:-1])
    return np.searchsorted(cuts, field, side="right").astype(np.uint8)


def unit_height_field(seed: int, modes: int, wavelength: tuple[float, float], azimuth: tuple[float, float]) -> HeightField:
    """``modes`` Fourier modes of random wavelength, wave-vector azimuth and phase (uniform in
    the ranges) and amplitude ``wavelength / 2 pi`` times U(0.5, 1), so that each mode's own
    steepest slope is U(0.5, 1) (before the world's scaling)."""
    rng = np.random.default_rng([seed, HEIGHT_STREAM])
    lam = rng.uniform(*wavelength, modes)
    theta = np.radians(rng.uniform(*azimuth, modes))
    phase = rng.uniform(0.0, 2.0 * math.pi, modes)
    weight = rng.uniform(0.5, 1.0, modes)
    k = 2.0 * math.pi / lam
    return HeightField(weight / k, np.column_stack([k * np.cos(theta), k * np.sin(theta)]), phase)


def steepest_gradient(field: HeightField, extent: tuple[float, float, float, float], step: float) -> float:
    """The largest |grad h| over ``extent`` = (x_min, x_max, y_min, y_max): the best point of a
    grid of ``step`` [m], refined by a bounded local maximisation (L-BFGS-B)."""
    x_min, x_max, y_min, y_max = extent
    xs = np.arange(x_min, x_max + 0.5 * step, step)
    ys = np.arange(y_min, y_max + 0.5 * step, step)
    gx, gy = field.gradient(*np.meshgrid(xs, ys))
    squared = gx * gx + gy * gy
    best = float(squared.max())
    row, col = np.unravel_index(int(np.argmax(squared)), squared.shape)

    def negative(p):
        ax, ay = field.gradient(p[0], p[1])
        return -(float(ax) ** 2 + float(ay) ** 2)

    result = minimize(negative, np.array([xs[col], ys[row]]), method="L-BFGS-B", bounds=[(x_min, x_max), (y_min, y_max)])
    return math.sqrt(max(best, -float(result.fun)))


# -- loading -------------------------------------------------------------------------------------


def _section(data: Mapping[str, Any], key: str, where: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
    value = required(data, key, where)
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}.{key} = {value!r}: must be a mapping")
    check_keys(value, allowed, f"{where}.{key}")
    return value


def _integer(section: Mapping[str, Any], key: str, where: str, low: int, high: int) -> int:
    value = required(section, key, where)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"{where}.{key} = {value!r}: must be an integer in [{low}, {high}]")
    return value


def _point(value: Any, where: str) -> tuple[float, float]:
    return number_list({"p": value}, "p", where, 2)  # type: ignore[return-value]


def _inside(point: tuple[float, float], extent: tuple[float, float, float, float], where: str) -> None:
    x_min, x_max, y_min, y_max = extent
    if not (x_min <= point[0] < x_max and y_min <= point[1] < y_max):
        raise ConfigError(f"{where} = ({point[0]:g}, {point[1]:g}) m: must lie inside area_m "
                          f"x in [{x_min:g}, {x_max:g}), y in [{y_min:g}, {y_max:g})")


def load_world(name_or_path: str | Path) -> World:
    """The world ``config/worlds/NAME.yaml`` (or a path to a world file), generated from its
    seed and checked: a bad key or value raises ConfigError naming it and what is allowed, an
    unknown name UnknownNameError listing the known worlds."""
    path = Path(name_or_path)
    if path.suffix != ".yaml":
        path = world_dir() / f"{name_or_path}.yaml"
        if not path.is_file():
            raise UnknownNameError(f"unknown world {str(name_or_path)!r}; known worlds: {', '.join(list_worlds())}")
    d = load_yaml(path)
    w = path.stem
    check_keys(d, _KEYS, w)
    if d.get("kind") != "world":
        raise ConfigError(f"{w}.kind = {d.get('kind')!r}: expected 'world'")
    seed = _integer(d, "seed", w, 0, 2**32 - 1)
    x_min, x_max, y_min, y_max = number_list(d, "area_m", w, 4)
    if not (x_max > x_min and y_max > y_min):
        raise ConfigError(f"{w}.area_m = {d['area_m']!r}: must be [x_min, x_max, y_min, y_max] with x_max > x_min, y_max > y_min")
    resolution = number(d, "cell_size_m", w, low=0.25, high=20.0)
    shape = (int(round((y_max - y_min) / resolution)), int(round((x_max - x_min) / resolution)))
    if shape[0] < 2 or shape[1] < 2 or shape[0] * shape[1] > 4_000_000:
        raise ConfigError(f"{w}: area_m and cell_size_m give a grid of {shape[0]} x {shape[1]} cells; allowed: 2 .. 4,000,000 cells with >= 2 per side")
    extent = (x_min, x_min + shape[1] * resolution, y_min, y_min + shape[0] * resolution)

    s = _section(d, "soil", w, _SOIL_KEYS)
    classes = required(s, "classes", f"{w}.soil")
    known = load_soils()
    if not isinstance(classes, list) or not 1 <= len(classes) <= 255 or len(set(map(str, classes))) != len(classes):
        raise ConfigError(f"{w}.soil.classes = {classes!r}: must be a list of 1..255 distinct soil names")
    for name in classes:
        if name not in known:
            raise UnknownNameError(f"{w}.soil.classes: unknown soil {name!r}; known soils: {', '.join(sorted(known))}")
    fractions = number_list(s, "area_fractions", f"{w}.soil", len(classes))
    if any(f <= 0.0 for f in fractions) or abs(sum(fractions) - 1.0) > 1e-9:
        raise ConfigError(f"{w}.soil.area_fractions = {list(fractions)!r}: must be {len(classes)} numbers > 0 summing to 1")
    patch = number(s, "patch_scale_m", f"{w}.soil", low=0.0, low_open=True, high=1000.0)

    t = _section(d, "terrain", w, _TERRAIN_KEYS)
    max_slope_deg = number(t, "max_slope_deg", f"{w}.terrain", low=0.0, high=MAX_WORLD_SLOPE_DEG)
    modes = _integer(t, "modes", f"{w}.terrain", 1, 64)
    wavelength = number_list(t, "wavelength_m", f"{w}.terrain", 2)
    if not 0.0 < wavelength[0] <= wavelength[1]:
        raise ConfigError(f"{w}.terrain.wavelength_m = {list(wavelength)!r}: must be [low, high] with 0 < low <= high")
    azimuth = number_list(t, "gradient_azimuth_deg", f"{w}.terrain", 2)
    if not azimuth[0] <= azimuth[1]:
        raise ConfigError(f"{w}.terrain.gradient_azimuth_deg = {list(azimuth)!r}: must be [low, high] with low <= high")

    st = _section(d, "start", w, ("x_m", "y_m", "heading_deg"))
    start = (number(st, "x_m", f"{w}.start"), number(st, "y_m", f"{w}.start"), math.radians(number(st, "heading_deg", f"{w}.start", low=-360.0, high=360.0)))
    _inside(start[:2], extent, f"{w}.start")
    raw = required(d, "waypoints_m", w)
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{w}.waypoints_m = {raw!r}: must be a non-empty list of [x, y] points")
    waypoints = tuple(_point(p, f"{w}.waypoints_m[{i}]") for i, p in enumerate(raw))
    for i, p in enumerate(waypoints):
        _inside(p, extent, f"{w}.waypoints_m[{i}]")

    g = _section(d, "guidance", w, _GUIDANCE_KEYS)
    gw, pos = f"{w}.guidance", {"low": 0.0, "low_open": True}
    guidance = Guidance(
        target_speed=number(g, "target_speed_mh", gw, **pos) * MH,
        v_min=number(g, "v_min_mh", gw, **pos) * MH,
        waypoint_radius=number(g, "waypoint_radius_m", gw, **pos),
        approach_radius=number(g, "approach_radius_m", gw, **pos),
        approach_steer_gain=number(g, "approach_steer_gain", gw, **pos),
        arrival_tolerance=number(g, "arrival_tolerance_m", gw, **pos),
        line_gains=PathGains(number(g, "line_gain_distance_radpm", gw, **pos, high=10.0), number(g, "line_gain_heading", gw, **pos, high=10.0)),
        max_steer=math.radians(number(g, "max_steer_deg", gw, low=0.0, high=30.0, low_open=True)),
        control_period=number(g, "control_period_s", gw, **pos, high=3600.0),
        max_duration=number(g, "max_duration_h", gw, **pos, high=100.0) * 3600.0,
    )
    if guidance.v_min > guidance.target_speed:
        raise ConfigError(f"{gw}.v_min_mh = {g['v_min_mh']!r}: must not exceed target_speed_mh = {g['target_speed_mh']!r}")

    route = np.array([start[:2], *waypoints])
    spec = None
    if d.get("hazards") is not None:
        h = _section(d, "hazards", w, _HAZARD_KEYS)
        hw = f"{w}.hazards"
        radius = number_list(h, "radius_m", hw, 2)
        if not 0.0 < radius[0] <= radius[1]:
            raise ConfigError(f"{hw}.radius_m = {list(radius)!r}: must be [low, high] with 0 < low <= high")
        spec = HazardSpec(_integer(h, "count", hw, 0, 100_000), radius,  # type: ignore[arg-type]
                          number(h, "clearance_m", hw, low=0.0), number(h, "rover_half_width_m", hw, low=0.0))
        hazards = draw_hazards([seed, HAZARD_STREAM], spec.count, spec.radius, extent, spec.clearance, route, recorded_seed=seed)
    else:
        hazards = Hazards(np.zeros((0, 2)), np.zeros(0), seed)

    field = unit_height_field(seed, modes, wavelength, azimuth)
    steepest = steepest_gradient(field, extent, min(resolution, wavelength[0] / 40.0))
    field = field.scaled(math.tan(math.radians(max_slope_deg)) / steepest)
    grid = soil_classes(seed, shape, resolution, patch, fractions)
    grid.flags.writeable = False
    return World(
        name=w, seed=seed, description=str(d.get("description", "")), class_names=tuple(str(c) for c in classes),
        soil_grid=grid, resolution=resolution, origin=(x_min, y_min), height_field=field,
        max_slope=math.radians(max_slope_deg), start=start, waypoints=waypoints,
        steering=steering_keys(d, w), guidance=guidance, hazards=hazards, hazard_spec=spec, area_fractions=fractions,
    )
