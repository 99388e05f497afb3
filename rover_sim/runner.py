"""The simulation runner: controllers at a fixed control period over the quasi-static dynamics.

Inputs (wheel rates, steering) are held constant over each control period (zero-order hold);
within it the pose is integrated with the velocity states on the quasi-static balance
(:func:`rover_slip_loc.physics.dynamics.propagate_quasi_static`). The runner records the full time
series at every control instant.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rover_slip_loc.physics.dynamics import propagate_quasi_static
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, solve_for_speed
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_sim.controllers import Command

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
    slope: float = 0.0  # inclination of the plane [rad], rising towards +Y
    meta: dict = field(default_factory=dict)

    @property
    def speed(self) -> np.ndarray:
        return np.hypot(self.u, self.v)

    @property
    def distance(self) -> float:
        """Length of the path [m]."""
        return float(np.sum(np.hypot(np.diff(self.x), np.diff(self.y))))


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
) -> Trajectory:
    """Run ``controller`` for ``duration`` [s] from ``pose0 = (X, Y, psi)`` on a plane of
    inclination ``slope`` [rad]. ``v_min`` [m/s] is the speed loop's lower hold."""
    rover = model.rover
    solver = solver or QuasiStaticSolver(model)
    omega_bounds = (v_min / rover.wheel_radius, rover.v_max / rover.wheel_radius)
    gravity = lambda heading: gravity_in_body(slope, heading, rover.gravity)  # noqa: E731
    x, y, psi = pose0
    rows: list[tuple] = []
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
        if command.target_speed is not None:
            omega_ref, start = solve_for_speed(solver, command.target_speed, ratios, delta, gravity(psi), omega_bounds, omega_ref)
        else:
            omega_ref, start = float(command.wheel_rate), None
        omega = ratios * omega_ref
        dt = min(control_period, duration - t)
        step = propagate_quasi_static(solver, x, y, psi, dt, omega, delta, gravity, substeps=substeps, start=start)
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
    )
