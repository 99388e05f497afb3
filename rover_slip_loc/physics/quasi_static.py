"""Quasi-static reduction of the rover dynamics (METHOD §4).

The velocity states (u, v, r) relax in milliseconds while a manoeuvre lasts hours, so between
control updates they sit on the slow manifold where Eqs. 10–11 give ``du/dt = dv/dt = dr/dt = 0``
for the current wheel rates, steering and gravity. This module solves that force balance by
Newton's method (finite-difference Jacobian, reused between calls while it still converges
fast, with a backtracking line search), warm-started from the previous solution.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.physics.config import Rover
from rover_slip_loc.physics.rover_model import PAPER, RoverModel, WheelState, batch_accelerations

# m/s^2 (and rad/s^2 for dr/dt): Newton stops when no acceleration is larger. With force
# gradients of ~400 1/s per unit velocity this is a velocity error of ~3e-10 m/s (3e-8 of the speed: 15 µm over a 13 h traverse).
ACCELERATION_TOL = 1e-7
FD_STEP = 1e-8  # m/s (and rad/s for r): finite-difference step for the Jacobian
BICYCLE_WHEELS = np.array([0, 1, 4, 5])  # front and rear wheels: the axles of the bicycle model (METHOD §4)


def kinematic_velocity(rover: Rover, omega: np.ndarray, delta: np.ndarray, vehicle_model: str = PAPER) -> np.ndarray:
    """Body velocity (u, v, r) [m/s, m/s, rad/s] of the rover rolling without slip, shape (3,),
    for wheel rates ``omega`` [rad/s] (scalar or (6,)) and steering ``delta`` [rad] (6,); for
    ``omega`` and ``delta`` of shape (B, 6), the (B, 3) of each row.

    Its direction is the bicycle model of METHOD §4: the rigid motion per unit forward speed
    whose front and rear wheels have the least sideslip (least squares over their lateral
    velocities; exact for Ackermann angles about one centre). The middle wheels are left out:
    unsteered, they cannot roll without sideslip in a turn (the over-constraint the lateral
    forces resolve), and steered about the same centre they agree anyway. Its size is where
    the vehicle model's slip is zero (Eq. 5): ``paper``, ``hypot(u, v) = R mean(omega)``;
    ``per_wheel``, the least-squares fit of the six rim speeds to ``R omega``.
    """
    delta = np.asarray(delta, dtype=float)
    return _kinematic_velocity(rover, omega, np.cos(delta), np.sin(delta), vehicle_model)


def _kinematic_velocity(rover: Rover, omega, c: np.ndarray, s: np.ndarray, vehicle_model: str) -> np.ndarray:
    """:func:`kinematic_velocity` from the cosines ``c`` and sines ``s`` (..., 6) of the steering angles."""
    x, y = rover.wheel_x, rover.wheel_y
    rim = rover.wheel_radius * np.broadcast_to(np.asarray(omega, dtype=float), c.shape)
    # v_lat = -s (u - r y) + c (v + r x) = 0 at u = 1, for (v, r):  c v + (s y + c x) r = s.
    k = BICYCLE_WHEELS
    a = np.stack([c[..., k], s[..., k] * y[k] + c[..., k] * x[k]], axis=-1)  # (..., 4, 2)
    v, r = np.moveaxis(np.linalg.pinv(a) @ s[..., k, None], -2, 0)[..., 0]  # least squares, as lstsq
    direction = np.stack([np.ones_like(v), v, r], axis=-1)
    if vehicle_model == PAPER:
        return direction * (np.mean(rim, axis=-1) / np.hypot(1.0, v))[..., None]
    # v_long = c (u - r y) + s (v + r x) per unit forward speed, fitted to the rim speeds.
    along = c * (1.0 - r[..., None] * y) + s * (v[..., None] + r[..., None] * x)
    return direction * (np.sum(along * rim, axis=-1) / np.sum(along * along, axis=-1))[..., None]


def rigid_wheel_rates(rover: Rover, omega: np.ndarray, delta: np.ndarray, vehicle_model: str = PAPER) -> np.ndarray:
    """The wheel rates (6,) [rad/s] nearest to ``omega`` that the vehicle model drives a rover
    rolling without slip or sideslip with: ``paper``, one rate for all, their mean (Eq. 13);
    ``per_wheel``, the rim speeds of :func:`kinematic_velocity`'s motion over R. Noisy encoder
    rates projected this way no longer make the model's wheels fight. ``omega`` and ``delta``
    (B, 6): (B, 6)."""
    delta = np.asarray(delta, dtype=float)
    omega = np.broadcast_to(np.asarray(omega, dtype=float), delta.shape)
    if vehicle_model == PAPER:
        return np.repeat(np.mean(omega, axis=-1, keepdims=True), 6, axis=-1)
    c, s = np.cos(delta), np.sin(delta)
    u, v, r = np.moveaxis(_kinematic_velocity(rover, omega, c, s, vehicle_model), -1, 0)
    v_long = c * (u[..., None] - r[..., None] * rover.wheel_y) + s * (v[..., None] + r[..., None] * rover.wheel_x)
    return v_long / rover.wheel_radius


@dataclass(frozen=True)
class QuasiStaticState:
    """The balanced velocity state and the wheels' slip and loads in it."""

    u: float  # forward speed [m/s]
    v: float  # lateral speed [m/s]
    r: float  # yaw rate [rad/s]
    omega: np.ndarray  # wheel rates used [rad/s], shape (6,)
    wheels: WheelState
    residual: float  # largest |acceleration| left [m/s^2]
    converged: bool


class QuasiStaticSolver:
    """Solves Eqs. 10–11 for the steady (u, v, r) of given wheel rates, steering and gravity;
    many solvers at once (each its own model and warm start): :func:`solve_batch`."""

    def __init__(self, model: RoverModel, *, max_iter: int = 40) -> None:
        self.model = model
        self.max_iter = max_iter
        self._jacobian: np.ndarray | None = None  # the inverse of the balance Jacobian dF/dw (Newton–chord), kept between calls
        self._last: np.ndarray | None = None
        self._last_omega_sum = 0.0

    def reset(self) -> None:
        """Forget the warm start (e.g. after a jump in the inputs)."""
        self._jacobian = None
        self._last = None

    def warm_start(self) -> tuple[np.ndarray | None, np.ndarray | None, float]:
        """What the next :meth:`solve` starts from (never modified in place: kept by reference)."""
        return self._jacobian, self._last, self._last_omega_sum

    def restore_warm_start(self, start: tuple[np.ndarray | None, np.ndarray | None, float]) -> None:
        """Start the next :meth:`solve` from what :meth:`warm_start` returned."""
        self._jacobian, self._last, self._last_omega_sum = start

    def solve(self, omega, delta, gravity_body) -> QuasiStaticState:
        """Balanced (u, v, r) for wheel rates ``omega`` [rad/s] (scalar or (6,)), steering
        ``delta`` [rad] (6,) and body-frame gravity [m/s^2] (3,): the batch of one of
        :func:`solve_batch`, which says how."""
        omega = np.broadcast_to(np.asarray(omega, dtype=float), (6,))
        return solve_batch([self], omega[None, :], np.asarray(delta, dtype=float)[None, :],
                           np.asarray(gravity_body, dtype=float)[None, :])[0]

    def _newton(self, omega: np.ndarray, delta: np.ndarray):
        """The Newton–chord iteration of one solve as a generator: it yields the velocities (k, 3)
        whose residuals (Eqs. 10–11) it needs and is sent ``(accelerations (k, 3), wheels, first)``,
        the wheel states of those points being ``wheels.point(first + j)``; it returns the state."""
        # Forces depend on slip and sideslip only (ratios of speeds), so the balance is
        # homogeneous: velocities scale with the wheel rates and the Jacobian inversely. A scale
        # that is not positive (the wheels reversed, or stopped, since the last call) has no
        # warm start: Newton from the old direction of travel converges to nonsense or not at
        # all (a forward solution for backward wheels gave u = -1e9 m/s), so it starts afresh.
        scale = float(np.sum(omega)) / self._last_omega_sum if self._last is not None and self._last_omega_sum != 0.0 else 0.0
        if scale > 0.0:
            x = self._last * scale
            if self._jacobian is not None:
                self._jacobian = self._jacobian * scale  # the inverse Jacobian: J scales as 1 / scale
        else:
            self._jacobian = None
            x = kinematic_velocity(self.model.rover, omega, delta, self.model.vehicle_model)
        acc, wheels, first = yield x[None, :]
        f, at = acc[0], (wheels, first)
        norm = _largest(f)
        fresh = False
        for _ in range(self.max_iter):
            if norm <= ACCELERATION_TOL:
                break
            if self._jacobian is None:
                steps = x + FD_STEP * np.eye(3)  # row k: x nudged in component k
                acc_fd = (yield steps)[0]
                try:  # kept inverted: a chord step is then one product, not a solve
                    self._jacobian = np.linalg.inv(((acc_fd - f) / FD_STEP).T)
                except np.linalg.LinAlgError:
                    self._jacobian = np.full((3, 3), np.nan)
                fresh = True
            dx = -(self._jacobian @ f)
            if not np.all(np.isfinite(dx)):
                if fresh:
                    break  # singular at this point: keep the best iterate
                self._jacobian = None
                continue
            step = 1.0
            x_new = x + dx
            acc, wheels, first = yield x_new[None, :]
            f_new, at_new = acc[0], (wheels, first)
            norm_new = _largest(f_new)
            # A fresh Jacobian that overshoots: backtrack along the Newton direction.
            while fresh and not norm_new < norm and step > 1e-3:
                step *= 0.5
                x_new = x + step * dx
                acc, wheels, first = yield x_new[None, :]
                f_new, at_new = acc[0], (wheels, first)
                norm_new = _largest(f_new)
            if norm_new < norm:
                contraction = norm_new / norm
                x, f, at, norm = x_new, f_new, at_new, norm_new
                if contraction > 0.1:
                    self._jacobian = None  # converging too slowly: refresh
                fresh = False
            elif fresh:
                break  # no descent even with a fresh Jacobian: the best iterate stands
            else:
                self._jacobian = None  # stale Jacobian: refresh and retry from the same point
        self._last = x.copy()
        self._last_omega_sum = float(np.sum(omega))
        return QuasiStaticState(x[0], x[1], x[2], omega.copy(), at[0].point(at[1]), norm, norm <= ACCELERATION_TOL)


def _largest(f: np.ndarray) -> float:
    """max |f_i| of a residual (3,)."""
    a, b, c = f.tolist()
    return max(abs(a), abs(b), abs(c))


def solve_batch(solvers: Sequence[QuasiStaticSolver], omega: np.ndarray, delta: np.ndarray,
                gravity_body: np.ndarray) -> list[QuasiStaticState]:
    """Balanced (u, v, r) of B problems, problem ``b`` by ``solvers[b]`` (its model, its warm
    start) for wheel rates ``omega[b]`` [rad/s] (6,), steering ``delta[b]`` [rad] (6,) and
    body-frame gravity ``gravity_body[b]`` [m/s^2] (3,). Every problem runs its own iteration
    (each iterate is the one it would be alone); each round's residuals of all of them are one
    call of :func:`batch_accelerations` (one kernel call for all their wheels).

    Never NaN: if Newton fails to converge, the best iterate is returned with
    ``converged=False``. A solver's first call (and the first after :meth:`QuasiStaticSolver.reset`,
    or after the wheels reversed or stopped) starts from :func:`kinematic_velocity`: the wheels'
    direction of travel at their speed on the bicycle model's turn, a guess from which Newton
    cannot reach a root of the other direction (the over-constrained rover's no-sideslip rows
    cannot all hold, and a guess that insists on them is near standstill); later calls start
    from the previous solution.

    Newton–chord: the Jacobian is kept between iterations and calls while each step at least
    divides the residual by ten, and refreshed (3 extra force evaluations) when it does not.
    """
    models = [solver.model for solver in solvers]
    running = {b: solver._newton(omega[b], delta[b]) for b, solver in enumerate(solvers)}
    wanted = {b: next(iteration) for b, iteration in running.items()}
    done: dict[int, QuasiStaticState] = {}
    while wanted:
        order = list(wanted)
        points = np.concatenate([wanted[b] for b in order])
        counts = [len(wanted[b]) for b in order]
        which = np.repeat(order, counts)
        acc, wheels = batch_accelerations(models, which, points[:, 0], points[:, 1], points[:, 2], omega[which],
                                          delta[which], gravity_body[which])
        first = 0
        for b, count in zip(order, counts):
            try:
                wanted[b] = running[b].send((acc[first:first + count], wheels, first))
            except StopIteration as result:
                done[b] = result.value
                del wanted[b]
            first += count
    return [done[b] for b in range(len(solvers))]


def solve_for_speed(
    solver: QuasiStaticSolver,
    target_speed: float,
    rate_ratios: np.ndarray,
    delta: np.ndarray,
    gravity_body: np.ndarray,
    omega_bounds: tuple[float, float],
    omega_guess: float | None = None,
    *,
    tol: float = 1e-9,
    max_iter: int = 30,
) -> tuple[float, QuasiStaticState]:
    """The reference wheel rate Omega [rad/s] at which the balanced ground speed
    ``hypot(u, v)`` equals ``target_speed`` [m/s], limited to ``omega_bounds``.

    This is the fixed point of the PD speed loop of Eqs. 12–13, which settles in
    ``1/(R Kp)`` ≈ 35 ms — instantaneous on the quasi-static time scale; the bounds are its
    ``v_min``/``v_max`` holds. Secant iteration on Omega; each wheel turns at
    ``rate_ratios * Omega``.
    """
    lo, hi = omega_bounds
    radius = solver.model.rover.wheel_radius

    def speed_error(omega: float) -> tuple[float, QuasiStaticState]:
        state = solver.solve(rate_ratios * omega, delta, gravity_body)
        return float(np.hypot(state.u, state.v)) - target_speed, state

    # The contact forces depend on slip and sideslip only (no rate terms), so the balanced
    # velocities scale with Omega up to the tiny centripetal terms: V(Omega) ~ c Omega. The
    # update Omega <- Omega Vd / V is therefore Newton's step of that model, then exact.
    omega = float(np.clip(omega_guess if omega_guess is not None else target_speed / radius, lo, hi))
    error, state = speed_error(omega)
    for _ in range(max_iter):
        if abs(error) <= tol:
            break
        speed = error + target_speed
        new = float(np.clip(omega * target_speed / speed, lo, hi)) if speed > 0.0 else hi
        if new == omega:  # held at a bound (the v_min or v_max hold)
            break
        omega = new
        error, state = speed_error(omega)
    return omega, state
