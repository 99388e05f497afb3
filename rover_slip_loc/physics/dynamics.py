"""Integration of the rover dynamics that respects their stiffness (METHOD §4).

Two methods share the force model of :class:`RoverModel`:

* :func:`integrate_stiff` — the full dynamics, Eqs. 10–11 plus the wheel-rate state of the
  speed controller (Eq. 12), with an implicit integrator (``solve_ivp``, Radau by default).
  The velocity states relax in milliseconds; implicit steps grow to minutes once they have.
* :func:`propagate_quasi_static` — the quasi-static reduction: (u, v, r) sit on the force
  balance of :mod:`rover_slip_loc.physics.quasi_static`, and only the pose (X, Y, psi) is integrated,
  by Heun's rule (trapezoidal) in ``substeps`` steps over an interval of constant inputs.

State order of the full dynamics: ``[X, Y, psi, u, v, r, Omega]``; Omega is the reference wheel
rate [rad/s] (``Vbar = Omega R`` is the commanded speed); each wheel turns at
``ratio_ij * Omega`` (:meth:`RoverModel.rate_ratios`: all ones in the ``paper`` vehicle model,
the electronic differential in ``per_wheel``).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, QuasiStaticState
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body, world_velocity
from rover_slip_loc.physics.steering import Turn

# (t, state, du/dt, dv/dt) -> dOmega/dt; ``None`` keeps the wheel rate constant.
WheelRateLaw = Callable[[float, np.ndarray, float, float], float]
# (t, state) -> the turn steered at that time.
TurnSchedule = Callable[[float, np.ndarray], Turn]


def full_rhs(model: RoverModel, slope: float, t: float, state: np.ndarray, turn: Turn, wheel_rate_law: WheelRateLaw | None) -> np.ndarray:
    """d/dt of ``state = [X, Y, psi, u, v, r, Omega]`` (Eqs. 10, 11, 12), shape (7,): [m/s, m/s,
    rad/s, m/s^2, m/s^2, rad/s^2, rad/s^2] at time ``t`` [s] on a plane inclined by ``slope`` [rad]."""
    x_pos, y_pos, psi, u, v, r, omega = state
    rover = model.rover
    omega_wheels = model.rate_ratios(turn) * omega
    acc, _ = model.accelerations(u, v, r, omega_wheels, turn.wheel_angles(rover), gravity_in_body(slope, psi, rover.gravity))
    dx, dy = world_velocity(u, v, psi)
    domega = 0.0 if wheel_rate_law is None else wheel_rate_law(t, state, acc[0], acc[1])
    return np.array([dx, dy, r, acc[0], acc[1], acc[2], domega])


def integrate_stiff(
    model: RoverModel,
    slope: float,
    state0: np.ndarray,
    t_eval: np.ndarray,
    turn: Turn | TurnSchedule,
    wheel_rate_law: WheelRateLaw | None = None,
    *,
    method: str = "Radau",
    rtol: float = 1e-8,
    atol: float | np.ndarray | None = None,
    max_step: float = np.inf,
):
    """Integrate the full dynamics from ``state0`` over ``t_eval`` [s] with a stiff method.

    ``turn`` is a fixed :class:`Turn` or a schedule ``(t, state) -> Turn``. Returns the
    ``solve_ivp`` result (``.t``, ``.y`` of shape (7, len(t_eval))). The Jacobian is
    estimated by finite differences by the solver.
    """
    schedule = turn if callable(turn) else (lambda _t, _s, fixed=turn: fixed)
    if atol is None:
        # Positions to 1e-9 m, heading 1e-11 rad, velocities 1e-12 m/s, wheel rate 1e-10 rad/s.
        atol = np.array([1e-9, 1e-9, 1e-11, 1e-12, 1e-12, 1e-13, 1e-10])
    t_eval = np.asarray(t_eval, dtype=float)
    return solve_ivp(
        lambda t, y: full_rhs(model, slope, t, y, schedule(t, y), wheel_rate_law),
        (float(t_eval[0]), float(t_eval[-1])),
        np.asarray(state0, dtype=float),
        method=method,
        t_eval=t_eval,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
    )


@dataclass(frozen=True)
class PoseStep:
    """Result of one quasi-static interval: the pose at its end and the velocity states."""

    x: float
    y: float
    psi: float
    start: QuasiStaticState  # balanced velocities at the interval's start
    end: QuasiStaticState  # ... and at its end


def propagate_quasi_static(
    solver: QuasiStaticSolver,
    x: float,
    y: float,
    psi: float,
    duration: float,
    omega: np.ndarray,
    delta: np.ndarray,
    gravity_of_heading: Callable[[float], np.ndarray],
    *,
    substeps: int = 1,
    start: QuasiStaticState | None = None,
) -> PoseStep:
    """Integrate the pose over ``duration`` [s] of constant wheel rates ``omega`` (6,) and
    steering ``delta`` (6,), with (u, v, r) on the quasi-static balance (METHOD §4).

    Heun's rule per substep: the balance is solved at the substep's start and at its Euler-
    predicted end (gravity in the body frame changes with the heading), and the world velocity
    and yaw rate are averaged. ``start``: the balance at the interval's start, when the caller
    has already solved it.
    """
    return propagate_on_terrain(lambda _x, _y: solver, lambda _x, _y, heading: gravity_of_heading(heading),
                                x, y, psi, duration, omega, delta, substeps=substeps, start=start)


def propagate_on_terrain(
    solver_at: Callable[[float, float], QuasiStaticSolver],
    gravity_at: Callable[[float, float, float], np.ndarray],
    x: float,
    y: float,
    psi: float,
    duration: float,
    omega: np.ndarray,
    delta: np.ndarray,
    *,
    substeps: int = 1,
    start: QuasiStaticState | None = None,
) -> PoseStep:
    """:func:`propagate_quasi_static` where the ground changes with the position: the balance at
    each substep's start and at its Euler-predicted end (position and heading) is solved with
    ``solver_at(x, y)`` (the soil there) under ``gravity_at(x, y, psi)`` [m/s^2] (3,) (the local
    slope in the body frame). A soil boundary inside a substep is met by the trapezoidal average."""
    h = duration / substeps
    first = state = start if start is not None else solver_at(x, y).solve(omega, delta, gravity_at(x, y, psi))
    for _ in range(substeps):
        vx0, vy0 = world_velocity(state.u, state.v, psi)
        psi_end = psi + h * state.r
        x_end, y_end = x + h * vx0, y + h * vy0
        end = solver_at(x_end, y_end).solve(omega, delta, gravity_at(x_end, y_end, psi_end))
        vx1, vy1 = world_velocity(end.u, end.v, psi_end)
        x += 0.5 * h * (vx0 + vx1)
        y += 0.5 * h * (vy0 + vy1)
        psi = psi + 0.5 * h * (state.r + end.r)
        state = end
    return PoseStep(x, y, psi, first, state)
