"""The simulation runner: controllers at a fixed control period over the quasi-static dynamics.

Inputs (wheel rates, steering) are held constant over each control period (zero-order hold);
within it the pose is integrated with the velocity states on the quasi-static balance
(:func:`rover_slip_loc.physics.dynamics.propagate_quasi_static`). The runner records the full time
series at every control instant.

On a terrain (:class:`Terrain`, e.g. a world of :mod:`rover_sim.world.worlds`) the soil and the slope
change with the position: each balance (each period's start, each substep's start and predicted
end) uses the soil under the rover (one model and solver per soil, built on demand and kept)
and the local gravity in the body frame (incl. the roll of a side slope).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rover_slip_loc.physics.config import Soil
from rover_slip_loc.physics.dynamics import propagate_on_terrain, propagate_quasi_static
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, solve_for_speed
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_sim.world.controllers import Command

# (t, x, y, psi) -> the command for the next period, or None to stop (e.g. target reached).
Controller = Callable[[float, float, float, float], Command | None]


@dataclass
class Trajectory:
    """Time series of a run, one row per control instant (the last row is the end pose, with
    the last period's inputs and end velocities). SI units, angles in radians."""

    t: np.ndarray  # (n,) [s]
    x: np.ndarray  # (n,) east [m]
    y: np.ndarray  # (n,) north [m]
    psi: np.ndarray  # (n,) heading from +X, counter-clockwise, unwrapped [rad]
    u: np.ndarray  # (n,) forward speed [m/s]
    v: np.ndarray  # (n,) lateral speed [m/s]
    r: np.ndarray  # (n,) yaw rate [rad/s]
    commanded_speed: np.ndarray  # (n,) Vbar = Omega R [m/s]
    target_speed: np.ndarray  # (n,) Vd [m/s] (NaN in open loop)
    wheel_rates: np.ndarray  # (n, 6) [rad/s], wheels 1L, 1R, 2L, 2R, 3L, 3R
    steer: np.ndarray  # (n, 6) [rad]
    slip: np.ndarray  # (n, 6) [-]
    sideslip: np.ndarray  # (n, 6) [rad]
    # (n, 6) [N m]: each wheel's drive torque about its axle on the balanced state of the row
    # (ContactSolution.torque), positive driving forwards; None where a trajectory was not simulated.
    wheel_torques: np.ndarray | None = None
    slope: float = 0.0  # inclination of the plane [rad], rising towards +Y (not used where gravity_body is set)
    meta: dict = field(default_factory=dict)
    soil: np.ndarray | None = None  # (n,) name of the soil under the centre of mass (terrain runs; None: the model's soil)
    gravity_body: np.ndarray | None = None  # (n, 3) gravity in the body frame at each row [m/s^2] (terrain runs; None: the plane)

    @property
    def speed(self) -> np.ndarray:
        return np.hypot(self.u, self.v)

    @property
    def distance(self) -> float:
        """Length of the path [m]."""
        return float(np.sum(np.hypot(np.diff(self.x), np.diff(self.y))))


@dataclass(frozen=True)
class Terrain:
    """The ground under the rover by position, as :func:`simulate` needs it."""

    soil_at: Callable[[float, float], Soil]  # (x, y) [m] -> the soil there
    gravity_body: Callable[[float, float, float], np.ndarray]  # (x, y, psi) -> gravity in the body frame (3,) [m/s^2]


class _SoilSolvers:
    """One quasi-static solver per soil of a terrain, built on demand on the model's rover,
    contact options and vehicle model (the given solver serves the model's own soil)."""

    def __init__(self, model: RoverModel, solver: QuasiStaticSolver, terrain: Terrain) -> None:
        self.model, self.terrain = model, terrain
        self.solvers: dict[Soil, QuasiStaticSolver] = {model.soil: solver}

    def __call__(self, x: float, y: float) -> QuasiStaticSolver:
        soil = self.terrain.soil_at(x, y)
        solver = self.solvers.get(soil)
        if solver is None:
            m = self.model
            solver = self.solvers[soil] = QuasiStaticSolver(RoverModel(m.rover, soil, m.contact.options, vehicle_model=m.vehicle_model))
        return solver


def simulate(
    model: RoverModel,
    slope: float,
    pose0: tuple[float, float, float],
    duration: float,
    controller: Controller,
    *,
    control_period: float = 60.0,
    substeps: int = 1,
    v_min: float = 0.001,
    solver: QuasiStaticSolver | None = None,
    progress: Callable[[float], None] | None = None,
    terrain: Terrain | None = None,
) -> Trajectory:
    """Run ``controller`` for ``duration`` [s] from ``pose0 = (X, Y, psi)`` on a plane of
    inclination ``slope`` [rad]. ``v_min`` [m/s] is the speed loop's lower hold.

    ``terrain``: the ground changes with the position instead (``slope`` is then unused and
    ``model`` gives the rover, contact options and vehicle model, its soil only where the
    terrain has it); the trajectory records the soil and the body-frame gravity of every row."""
    rover = model.rover
    solver = solver or QuasiStaticSolver(model)
    omega_bounds = (v_min / rover.wheel_radius, rover.v_max / rover.wheel_radius)
    gravity = lambda heading: gravity_in_body(slope, heading, rover.gravity)  # noqa: E731
    solver_at = None if terrain is None else _SoilSolvers(model, solver, terrain)
    x, y, psi = pose0
    rows: list[tuple] = []
    ground: list[tuple[str, np.ndarray]] = []  # terrain runs: (soil name, body-frame gravity) per row
    omega_ref = None
    n_steps = int(math.ceil(duration / control_period - 1e-9))
    t = 0.0
    end_state = None
    for k in range(n_steps):
        t = k * control_period
        command = controller(t, x, y, psi)
        if command is None:
            break
        ratios = model.rate_ratios(command.turn)
        delta = command.turn.wheel_angles(rover)
        here, g_here = (solver, gravity(psi)) if solver_at is None else (solver_at(x, y), terrain.gravity_body(x, y, psi))
        if command.target_speed is not None:
            omega_ref, start = solve_for_speed(here, command.target_speed, ratios, delta, g_here, omega_bounds, omega_ref)
        else:
            omega_ref, start = float(command.wheel_rate), None
        omega = ratios * omega_ref
        dt = min(control_period, duration - t)
        if solver_at is None:
            step = propagate_quasi_static(solver, x, y, psi, dt, omega, delta, gravity, substeps=substeps, start=start)
        else:
            step = propagate_on_terrain(solver_at, terrain.gravity_body, x, y, psi, dt, omega, delta, substeps=substeps, start=start)
            ground.append((here.model.soil.name, g_here))
        target = command.target_speed if command.target_speed is not None else math.nan
        rows.append((t, x, y, psi, step.start, omega_ref * rover.wheel_radius, target, omega, delta))
        x, y, psi, end_state = step.x, step.y, step.psi, step.end
        t += dt
        if progress is not None:
            progress(t / duration)
    if not rows:
        raise ValueError("the controller stopped before the first control period")
    last = rows[-1]
    rows.append((t, x, y, psi, end_state, last[5], last[6], last[7], last[8]))
    if solver_at is not None:
        ground.append((solver_at(x, y).model.soil.name, terrain.gravity_body(x, y, psi)))
    return Trajectory(
        t=np.array([r[0] for r in rows]),
        x=np.array([r[1] for r in rows]),
        y=np.array([r[2] for r in rows]),
        psi=np.array([r[3] for r in rows]),
        u=np.array([r[4].u for r in rows]),
        v=np.array([r[4].v for r in rows]),
        r=np.array([r[4].r for r in rows]),
        commanded_speed=np.array([r[5] for r in rows]),
        target_speed=np.array([r[6] for r in rows]),
        wheel_rates=np.array([r[7] for r in rows]),
        steer=np.array([r[8] for r in rows]),
        slip=np.array([r[4].wheels.slip for r in rows]),
        sideslip=np.array([r[4].wheels.sideslip for r in rows]),
        wheel_torques=np.array([r[4].wheels.contact.torque for r in rows]),
        slope=slope,
        soil=None if terrain is None else np.array([g[0] for g in ground]),
        gravity_body=None if terrain is None else np.array([g[1] for g in ground]),
    )
