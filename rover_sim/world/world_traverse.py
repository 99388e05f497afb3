"""The truth simulation on a terrain world (issue 13): waypoint guidance, the run, segment types.

Guidance (:class:`WaypointGuidance`): Eq. 14 (:func:`rover_sim.world.controllers.line_steer`, with the
world's gains ``line_gain_*``: the paper's oscillate under the 60 s hold) on the line of every leg of the world's route (start, waypoints...); a leg ends when the rover is
within ``waypoint_radius_m`` of its waypoint or past the perpendicular to the leg through it;
within ``approach_radius_m`` of the target, a proportional approach that steers at the target and
slows down in proportion to the distance left, as the reference traverse's. Like that traverse's
guidance it reads the TRUE pose: it stands for the rover's own navigation in the truth
simulation, and no estimator sees it. The speed is OPEN LOOP on what the rover knows: one wheel
rate ``Omega = Vd / R`` (``Command(wheel_rate=...)``), never a loop on the true speed, so the
wheel rates carry no trace of the true slip.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.physics.config import Rover, Soil, load_rover, load_soils
from rover_slip_loc.physics.rover_model import RoverModel, check_vehicle, wrap_angle
from rover_slip_loc.physics.steering import turn
from rover_sim.world.controllers import Command, line_steer
from rover_sim.world.runner import Terrain, Trajectory, simulate
from rover_sim.world.traverse import Hazards
from rover_sim.world.worlds import World

SEGMENT_TYPES = ("flat", "up_down", "across")
FLAT_SLOPE_DEG = 2.0  # below this slope a row is "flat" [deg]
UP_DOWN_SECTOR_DEG = 45.0  # within this angle of the uphill or downhill azimuth: "up_down" [deg]; else "across"


class WaypointGuidance:
    """The world's guidance as a runner controller (see the module doc)."""

    def __init__(self, world: World, rover: Rover) -> None:
        self.world, self.rover = world, rover
        route = world.route
        self.legs = [(tuple(a), tuple(b), math.atan2(b[1] - a[1], b[0] - a[0]), float(np.hypot(*(b - a)))) for a, b in zip(route[:-1], route[1:])]
        self.leg = 0
        self.approach = False

    def _turn(self, delta: float):
        s = self.world.steering
        return turn(self.rover, s.mode, delta, s.steered_axles, s.pair_angles)

    def __call__(self, t: float, x: float, y: float, psi: float) -> Command | None:
        g = self.world.guidance
        tx, ty = self.world.target
        distance = math.hypot(tx - x, ty - y)
        if distance <= g.arrival_tolerance:
            return None
        self.approach = self.approach or distance <= g.approach_radius
        if self.approach:
            bearing = math.atan2(ty - y, tx - x)
            delta = float(np.clip(g.approach_steer_gain * wrap_angle(bearing - psi), -g.max_steer, g.max_steer))
            speed = max(g.v_min, g.target_speed * distance / g.approach_radius)
        else:
            while self.leg < len(self.legs) - 1:
                (ax, ay), (bx, by), heading, length = self.legs[self.leg]
                along = (x - ax) * math.cos(heading) + (y - ay) * math.sin(heading)
                if along < length and math.hypot(bx - x, by - y) > g.waypoint_radius:
                    break
                self.leg += 1
            start, _, heading, _ = self.legs[self.leg]
            delta = line_steer(x, y, psi, start, heading, g.line_gains, g.max_steer)
            speed = g.target_speed
        return Command(self._turn(delta), wheel_rate=speed / self.rover.wheel_radius)


def world_terrain(world: World, rover: Rover, soils: dict[str, Soil] | None = None) -> Terrain:
    """The world as the runner's :class:`Terrain`: its soil classes (``soils``, default those of
    ``config/soils.yaml``) and its local gravity on ``rover``'s g."""
    soils = soils or load_soils()
    by_id = [soils[name] for name in world.class_names]
    g = rover.gravity
    return Terrain(soil_at=lambda x, y: by_id[int(world.soil_id_at(x, y))],
                   gravity_body=lambda x, y, psi: world.gravity_body(x, y, psi, g))


@dataclass
class WorldRun:
    """The truth of one world traverse and its figures of merit."""

    world: World
    trajectory: Trajectory

    @property
    def hazards(self) -> Hazards:
        return self.world.hazards

    @property
    def final_distance_to_target(self) -> float:
        tx, ty = self.world.target
        return float(math.hypot(tx - self.trajectory.x[-1], ty - self.trajectory.y[-1]))

    @property
    def target_reached(self) -> bool:
        return self.final_distance_to_target <= self.world.guidance.arrival_tolerance + 1e-9

    @property
    def hazard_clearance(self) -> float:
        """Smallest gap between the rover's side and a hazard [m] (inf without hazards)."""
        half_width = self.world.hazard_spec.rover_half_width if self.world.hazard_spec else 0.0
        return self.hazards.clearance(self.trajectory.x, self.trajectory.y) - half_width


def run_world(world: World, rover: Rover | None = None, *, vehicle_model: str | None = None, soils: dict[str, Soil] | None = None,
              duration: float | None = None, progress=None) -> WorldRun:
    """Simulate the world's traverse (the ground truth) with its vehicle model (or
    ``vehicle_model``), its soils (``soils``: name -> Soil, default ``config/soils.yaml``), for
    at most ``duration`` [s] (default the world's ``max_duration_h``; shorter for tests)."""
    rover = rover or load_rover()
    soils = soils or load_soils()
    model_name = check_vehicle(vehicle_model or world.steering.vehicle_model, world.steering.steered_axles)
    g = world.guidance
    model = RoverModel(rover, soils[world.assumed_soil], vehicle_model=model_name)
    trajectory = simulate(model, 0.0, world.start, g.max_duration if duration is None else duration, WaypointGuidance(world, rover),
                          control_period=g.control_period, v_min=g.v_min, progress=progress, terrain=world_terrain(world, rover, soils))
    trajectory.meta["world"] = world.name
    return WorldRun(world, trajectory)


def segment_types(trajectory: Trajectory, world: World, *, flat_slope_deg: float = FLAT_SLOPE_DEG,
                  sector_deg: float = UP_DOWN_SECTOR_DEG) -> np.ndarray:
    """The segment type of every row (n,) (one of :data:`SEGMENT_TYPES`): ``flat`` where the
    local slope is below ``flat_slope_deg``; else ``up_down`` where the heading is within
    ``sector_deg`` of the uphill or the downhill azimuth, ``across`` otherwise."""
    gx, gy = world.gradient(trajectory.x, trajectory.y)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    off = trajectory.psi - np.arctan2(gy, gx)  # heading from the uphill azimuth
    along = np.abs(np.cos(off)) >= math.cos(math.radians(sector_deg))
    return np.where(slope < flat_slope_deg, "flat", np.where(along, "up_down", "across"))


def segment_shares(trajectory: Trajectory, world: World, **kw) -> dict[str, float]:
    """Share of the traverse's time of each segment type (a row's type holds over the period it starts)."""
    kinds = segment_types(trajectory, world, **kw)[:-1]
    dt = np.diff(trajectory.t)
    total = float(dt.sum())
    return {kind: float(dt[kinds == kind].sum() / total) for kind in SEGMENT_TYPES}
