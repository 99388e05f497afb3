"""The reference traverse of the localization study (METHOD §6 item 4, paper §4.1).

From the start, a first straight leg along the initial heading tracked with Eq. 14; then a
constant front steer until the rover heads at the target; then 0° steer; within the approach
radius, a proportional approach that steers at the target and slows down in proportion to
the distance left. The hazard field is drawn from a fixed seed and cleared around the planned
route (the legs and the ideal turn), so the route is free by construction; the truth path is
then checked against the hazards.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from rover_slip_loc.physics.config import MH, Rover, load_soil, load_yaml, number, number_list
from rover_slip_loc.errors import ConfigError
from rover_slip_loc.resources import config_path
from rover_slip_loc.physics.rover_model import RoverModel, check_vehicle, wrap_angle
from rover_slip_loc.physics.steering import Turn, turn
from rover_sim.world.controllers import Command, PathGains, line_steer
from rover_sim.world.runner import Trajectory, simulate
from rover_sim.world.scenarios import steering_keys


@dataclass(frozen=True)
class Hazards:
    """Circular hazards: centres (n, 2) [m] and radii (n,) [m]."""

    centres: np.ndarray
    radii: np.ndarray
    seed: int

    def clearance(self, x: np.ndarray, y: np.ndarray) -> float:
        """Smallest distance from the path's points to a hazard's edge [m] (inf without hazards)."""
        if len(self.radii) == 0:
            return math.inf
        d = np.hypot(x[:, None] - self.centres[:, 0], y[:, None] - self.centres[:, 1]) - self.radii
        return float(d.min())


@dataclass(frozen=True)
class TraverseConfig:
    """The keys of ``config/scenarios/reference_traverse.yaml`` (SI, radians)."""

    soil: str
    slope: float
    vehicle_model: str  # the truth's vehicle model: "paper" or "per_wheel"
    steering_mode: str  # "front" or "front_rear": where the turn centre lies (METHOD §4)
    steered_axles: str  # the mode's own axles, or "all" (per_wheel only)
    pair_angles: str  # "ackermann" or "equal"
    start: tuple[float, float, float]
    target: tuple[float, float]
    target_speed: float
    v_min: float
    first_leg: float
    turn_steer: float
    approach_radius: float
    approach_steer_gain: float
    arrival_tolerance: float
    max_steer: float
    control_period: float
    max_duration: float
    hazard_seed: int
    hazard_count: int
    hazard_radius: tuple[float, float]
    hazard_area: tuple[float, float, float, float]
    hazard_clearance: float
    rover_half_width: float

    @classmethod
    def load(cls, path: str | Path | None = None) -> TraverseConfig:
        """The traverse scenario file ``path`` (default ``config/scenarios/reference_traverse.yaml``)."""
        path = Path(path) if path else config_path("scenarios", "reference_traverse.yaml")
        return cls.from_mapping(load_yaml(path), path.stem)

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], w: str) -> TraverseConfig:
        """A traverse scenario's keys as read from its YAML; ``w`` names it in errors (the file's stem).
        Keys it does not read (e.g. a generated route's ``route`` record) are left alone."""
        if d.get("kind") != "traverse":
            raise ConfigError(f"{w}.kind = {d.get('kind')!r}: expected 'traverse'")
        for key in ("start", "target", "hazards"):
            if not isinstance(d.get(key), dict):
                raise ConfigError(f"{w}: missing key '{key}' (a mapping)")
        s, t, h = d["start"], d["target"], d["hazards"]
        pos = {"low": 0.0, "low_open": True}
        steering = steering_keys(d, w)
        seed = h.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"{w}.hazards.seed = {seed!r}: must be an integer >= 0")
        return cls(
            soil=str(d.get("soil", "")),
            slope=math.radians(number(d, "slope_deg", w, low=0.0, high=30.0)),
            vehicle_model=steering.vehicle_model,
            steering_mode=steering.mode,
            steered_axles=steering.steered_axles,
            pair_angles=steering.pair_angles,
            start=(number(s, "x_m", f"{w}.start"), number(s, "y_m", f"{w}.start"), math.radians(number(s, "heading_deg", f"{w}.start"))),
            target=(number(t, "x_m", f"{w}.target"), number(t, "y_m", f"{w}.target")),
            target_speed=number(d, "target_speed_mh", w, **pos) * MH,
            v_min=number(d, "v_min_mh", w, **pos) * MH,
            first_leg=number(d, "first_leg_m", w, **pos),
            turn_steer=math.radians(number(d, "turn_steer_deg", w, low=0.0, high=30.0, low_open=True)),
            approach_radius=number(d, "approach_radius_m", w, **pos),
            approach_steer_gain=number(d, "approach_steer_gain", w, **pos),
            arrival_tolerance=number(d, "arrival_tolerance_m", w, **pos),
            max_steer=math.radians(number(d, "max_steer_deg", w, low=0.0, high=45.0, low_open=True)),
            control_period=number(d, "control_period_s", w, **pos),
            max_duration=number(d, "max_duration_h", w, **pos) * 3600.0,
            hazard_seed=seed,
            hazard_count=int(number(h, "count", f"{w}.hazards", low=0.0)),
            hazard_radius=number_list(h, "radius_m", f"{w}.hazards", 2),  # type: ignore[arg-type]
            hazard_area=number_list(h, "area_m", f"{w}.hazards", 4),  # type: ignore[arg-type]
            hazard_clearance=number(h, "clearance_m", f"{w}.hazards", low=0.0),
            rover_half_width=number(h, "rover_half_width_m", f"{w}.hazards", low=0.0),
        )

    def turn(self, rover: Rover, delta: float) -> Turn:
        """The configured steering at bicycle angle ``delta`` [rad]."""
        return turn(rover, self.steering_mode, delta, self.steered_axles, self.pair_angles)


def planned_route(cfg: TraverseConfig, rover: Rover, samples: int = 400) -> np.ndarray:
    """The ideal (no-slip) route: first leg, the constant-steer turn, then straight at the
    target. Returns (n, 2) points [m]."""
    x0, y0, psi0 = cfg.start
    steer = cfg.turn(rover, cfg.turn_steer)
    radius = math.hypot(1.0 / steer.curvature, steer.centre_x)  # the centre of mass's no-slip turn radius
    leg = np.linspace(0.0, cfg.first_leg, samples // 4)
    pts = [np.column_stack([x0 + leg * math.cos(psi0), y0 + leg * math.sin(psi0)])]
    xa, ya = pts[0][-1]
    cx, cy = xa - radius * math.sin(psi0), ya + radius * math.cos(psi0)
    arc = []
    for psi in np.linspace(psi0, psi0 + math.pi, samples):
        px, py = cx + radius * math.sin(psi), cy - radius * math.cos(psi)
        arc.append((px, py))
        if wrap_angle(math.atan2(cfg.target[1] - py, cfg.target[0] - px) - psi) <= 0.0:
            break
    pts.append(np.array(arc))
    pts.append(np.array([arc[-1], cfg.target]))
    return np.vstack(pts)


def make_hazards(cfg: TraverseConfig, route: np.ndarray) -> Hazards:
    """Hazards drawn from ``cfg.hazard_seed``, minus those within the clearance of the route
    (densely resampled) and of the start and target."""
    return draw_hazards(cfg.hazard_seed, cfg.hazard_count, cfg.hazard_radius, cfg.hazard_area, cfg.hazard_clearance, route)


def draw_hazards(seed, count: int, radius: tuple[float, float], area: tuple[float, float, float, float], clearance: float,
                 route: np.ndarray, recorded_seed: int | None = None) -> Hazards:
    """``count`` hazards uniform over ``area`` = (x_min, x_max, y_min, y_max) [m] with radii
    uniform in ``radius`` [m], from ``numpy.random.default_rng(seed)``, minus those closer than
    ``clearance`` [m] (edge to route) to the polyline ``route`` (n, 2) [m], densely resampled.
    ``recorded_seed``: the seed the result names (default ``seed``)."""
    rng = np.random.default_rng(seed)
    x_min, x_max, y_min, y_max = area
    centres = np.column_stack([rng.uniform(x_min, x_max, count), rng.uniform(y_min, y_max, count)])
    radii = rng.uniform(*radius, count)
    dense = np.vstack([np.linspace(a, b, max(2, int(np.hypot(*(b - a)) / 0.5))) for a, b in zip(route[:-1], route[1:])])
    gap = np.hypot(dense[:, None, 0] - centres[:, 0], dense[:, None, 1] - centres[:, 1]).min(axis=0) - radii
    keep = gap > clearance
    return Hazards(centres[keep], radii[keep], seed if recorded_seed is None else recorded_seed)


class TraverseController:
    """The guidance of the reference traverse as a runner controller (see the module doc)."""

    def __init__(self, cfg: TraverseConfig, rover: Rover) -> None:
        self.cfg = cfg
        self.rover = rover
        self.phase = "first_leg"
        self.gains = PathGains()

    def __call__(self, t: float, x: float, y: float, psi: float) -> Command | None:
        cfg = self.cfg
        x0, y0, psi0 = cfg.start
        tx, ty = cfg.target
        distance = math.hypot(tx - x, ty - y)
        bearing = math.atan2(ty - y, tx - x)
        if distance <= cfg.arrival_tolerance:
            return None
        if distance <= cfg.approach_radius:
            self.phase = "approach"
        elif self.phase == "first_leg" and (x - x0) * math.cos(psi0) + (y - y0) * math.sin(psi0) >= cfg.first_leg:
            self.phase = "turn"
        elif self.phase == "turn" and wrap_angle(bearing - psi) <= 0.0:
            self.phase = "straight"
        if self.phase == "first_leg":
            delta = line_steer(x, y, psi, (x0, y0), psi0, self.gains, cfg.max_steer)
            speed = cfg.target_speed
        elif self.phase == "turn":
            delta, speed = cfg.turn_steer, cfg.target_speed
        elif self.phase == "straight":
            delta, speed = 0.0, cfg.target_speed
        else:
            delta = float(np.clip(cfg.approach_steer_gain * wrap_angle(bearing - psi), -cfg.max_steer, cfg.max_steer))
            speed = max(cfg.v_min, cfg.target_speed * distance / cfg.approach_radius)
        return Command(cfg.turn(self.rover, delta), target_speed=speed)


@dataclass
class TraverseRun:
    """The truth of one traverse with its hazards and the figures of merit."""

    config: TraverseConfig
    trajectory: Trajectory
    hazards: Hazards
    route: np.ndarray

    @property
    def final_distance_to_target(self) -> float:
        return float(math.hypot(self.config.target[0] - self.trajectory.x[-1], self.config.target[1] - self.trajectory.y[-1]))

    @property
    def target_reached(self) -> bool:
        return self.final_distance_to_target <= self.config.arrival_tolerance + 1e-9

    @property
    def hazard_clearance(self) -> float:
        """Smallest gap between the rover's side and a hazard [m]; > 0: no hazard touched."""
        return self.hazards.clearance(self.trajectory.x, self.trajectory.y) - self.config.rover_half_width


def run_traverse(rover: Rover, cfg: TraverseConfig | None = None, *, soil=None, progress=None, vehicle_model: str | None = None) -> TraverseRun:
    """Simulate the reference traverse (the ground truth), with the configuration's vehicle
    model or ``vehicle_model`` (``paper`` or ``per_wheel``) instead."""
    cfg = cfg or TraverseConfig.load()
    if vehicle_model is not None:
        check_vehicle(vehicle_model, cfg.steered_axles)
        cfg = replace(cfg, vehicle_model=vehicle_model)
    model = RoverModel(rover, soil or load_soil(cfg.soil), vehicle_model=cfg.vehicle_model)
    route = planned_route(cfg, rover)
    hazards = make_hazards(cfg, route)
    trajectory = simulate(
        model, cfg.slope, cfg.start, cfg.max_duration, TraverseController(cfg, rover),
        control_period=cfg.control_period, v_min=cfg.v_min, progress=progress,
    )
    return TraverseRun(cfg, trajectory, hazards, route)
