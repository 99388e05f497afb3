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
from functools import cached_property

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
    a0, a1, rhs = c[..., k], s[..., k] * y[k] + c[..., k] * x[k], s[..., k]  # rows (..., 4) of [a0 a1] (v, r) = rhs
    # Least squares by the 2 x 2 normal equations (the columns are far from parallel: cos delta
    # against the wheels' lever arms, which differ in sign front to rear).
    s00, s01, s11 = (a0 * a0).sum(axis=-1), (a0 * a1).sum(axis=-1), (a1 * a1).sum(axis=-1)
    b0, b1 = (a0 * rhs).sum(axis=-1), (a1 * rhs).sum(axis=-1)
    det = s00 * s11 - s01 * s01
    v, r = (s11 * b0 - s01 * b1) / det, (s00 * b1 - s01 * b0) / det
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
    residual: float  # largest |acceleration| left [m/s^2]
    converged: bool
    accelerations: np.ndarray  # (du/dt, dv/dt, dr/dt) left at (u, v, r) [m/s^2, m/s^2, rad/s^2], shape (3,)
    evaluated: tuple[WheelState, int]  # the wheel states (P, 6) of the round that evaluated (u, v, r), and its row

    @cached_property
    def wheels(self) -> WheelState:
        """The wheels in the balance: every field (6,)."""
        return self.evaluated[0].point(self.evaluated[1])

    @property
    def slip(self) -> np.ndarray:
        """The wheels' longitudinal slip (6,) [-] (``wheels.slip``, without the rest of their state)."""
        return self.evaluated[0].slip[self.evaluated[1]]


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

    def keep_inverse_jacobian(self, inverse: np.ndarray) -> None:
        """Take ``inverse`` (3, 3), the inverse of dF/dw of Eqs. 10–11 that the caller measured
        at the last solution, as the chord of the next solve: fresher than the kept one, so that
        the next first step is nearly Newton's. One that is not finite is not kept."""
        if np.all(np.isfinite(inverse)):
            self._jacobian = inverse

    def solve(self, omega, delta, gravity_body) -> QuasiStaticState:
        """Balanced (u, v, r) for wheel rates ``omega`` [rad/s] (scalar or (6,)), steering
        ``delta`` [rad] (6,) and body-frame gravity [m/s^2] (3,): the batch of one of
        :func:`solve_batch`, which says how."""
        omega = np.broadcast_to(np.asarray(omega, dtype=float), (6,))
        return solve_batch([self], omega[None, :], np.asarray(delta, dtype=float)[None, :],
                           np.asarray(gravity_body, dtype=float)[None, :])[0]


# The phases of one problem's Newton–chord iteration in :func:`solve_batch`.
_TOP, _JACOBIAN, _TRIAL, _DONE = 0, 1, 2, 3


def solve_batch(solvers: Sequence[QuasiStaticSolver], omega: np.ndarray, delta: np.ndarray,
                gravity_body: np.ndarray) -> list[QuasiStaticState]:
    """Balanced (u, v, r) of B problems, problem ``b`` by ``solvers[b]`` (its model, its warm
    start) for wheel rates ``omega[b]`` [rad/s] (6,), steering ``delta[b]`` [rad] (6,) and
    body-frame gravity ``gravity_body[b]`` [m/s^2] (3,). The problems iterate in lockstep, each
    in its own phase of its own iteration (each iterate is the one it would be alone); each
    round's residuals of all of them are one call of :func:`batch_accelerations` (one kernel
    call for all their wheels).

    Never NaN: if Newton fails to converge, the best iterate is returned with
    ``converged=False``. A solver's first call (and the first after :meth:`QuasiStaticSolver.reset`,
    or after the wheels reversed or stopped) starts from :func:`kinematic_velocity`: the wheels'
    direction of travel at their speed on the bicycle model's turn, a guess from which Newton
    cannot reach a root of the other direction (the over-constrained rover's no-sideslip rows
    cannot all hold, and a guess that insists on them is near standstill); later calls start
    from the previous solution.

    Newton–chord: the Jacobian is kept between iterations and calls while each step at least
    divides the residual by ten, and refreshed (3 extra force evaluations) when it does not; a
    fresh Jacobian's step that does not descend is halved (backtracking) down to 1e-3.
    """
    models = [solver.model for solver in solvers]
    batch = len(solvers)
    omega_sum = omega.sum(axis=1)
    x = np.empty((batch, 3))
    inverse = np.full((batch, 3, 3), np.nan)  # each problem's inverse Jacobian (chord), where has_jacobian
    has_jacobian = np.zeros(batch, dtype=bool)
    cold = np.zeros(batch, dtype=bool)
    for b, solver in enumerate(solvers):
        # Forces depend on slip and sideslip only (ratios of speeds), so the balance is
        # homogeneous: velocities scale with the wheel rates and the Jacobian inversely. A scale
        # that is not positive (the wheels reversed, or stopped, since the last call) has no
        # warm start: Newton from the old direction of travel converges to nonsense or not at
        # all (a forward solution for backward wheels gave u = -1e9 m/s), so it starts afresh.
        scale = omega_sum[b] / solver._last_omega_sum if solver._last is not None and solver._last_omega_sum != 0.0 else 0.0
        if scale > 0.0:
            x[b] = solver._last * scale
            if solver._jacobian is not None:
                inverse[b], has_jacobian[b] = solver._jacobian * scale, True  # the inverse: J scales as 1 / scale
        else:
            cold[b] = True
    if cold.any():
        x[cold] = kinematic_velocity(models[0].rover, omega[cold], delta[cold], models[0].vehicle_model)

    def evaluate(rows: np.ndarray, points: np.ndarray):
        return batch_accelerations(models, rows, points[:, 0], points[:, 1], points[:, 2], omega[rows], delta[rows], gravity_body[rows])

    everyone = np.arange(batch)
    f, wheels = evaluate(everyone, x)
    at = [(wheels, b) for b in range(batch)]  # the wheel state of each problem's best iterate
    norm = np.abs(f).max(axis=1)
    phase = np.full(batch, _TOP)
    iterations = np.zeros(batch, dtype=int)
    max_iter = np.array([solver.max_iter for solver in solvers])
    fresh = np.zeros(batch, dtype=bool)  # the Jacobian was measured at x
    dx = np.zeros((batch, 3))
    step = np.ones(batch)
    x_new = x.copy()

    def newton_steps(rows: np.ndarray) -> None:
        """The Newton–chord step of ``rows``; a step that is not finite ends a fresh Jacobian's
        problem (singular there: its best iterate stands) and drops a stale one."""
        d = -(inverse[rows] @ f[rows, :, None])[:, :, 0]
        finite = np.isfinite(d).all(axis=1)
        if not finite.all():
            singular = rows[~finite]
            phase[singular[fresh[singular]]] = _DONE
            has_jacobian[singular[~fresh[singular]]] = False  # back to the top: refresh it
            rows, d = rows[finite], d[finite]
        dx[rows], phase[rows], step[rows], x_new[rows] = d, _TRIAL, 1.0, x[rows] + d

    while True:
        # At the top of an iteration: stop, or ask for a Jacobian, or take a chord step (a stale
        # Jacobian's step that is not finite goes round again, now asking for a fresh one).
        top = np.flatnonzero(phase == _TOP)
        while len(top):
            stop = (iterations[top] >= max_iter[top]) | (norm[top] <= ACCELERATION_TOL)
            phase[top[stop]] = _DONE
            top = top[~stop]
            iterations[top] += 1
            phase[top[~has_jacobian[top]]] = _JACOBIAN
            newton_steps(top[has_jacobian[top]])
            top = np.flatnonzero(phase == _TOP)
        jacobian, trial = np.flatnonzero(phase == _JACOBIAN), np.flatnonzero(phase == _TRIAL)
        if not len(jacobian) and not len(trial):
            break
        # One round: three nudged points per Jacobian asked for (row k: x nudged in component k), one per trial.
        if len(jacobian):
            rows = np.concatenate([np.repeat(jacobian, 3), trial])
            points = np.concatenate([(x[jacobian, None, :] + FD_STEP * np.eye(3)).reshape(-1, 3), x_new[trial]])
        else:
            rows, points = trial, x_new[trial]
        acc, wheels = evaluate(rows, points)
        if len(jacobian):
            derivative = np.swapaxes((acc[:3 * len(jacobian)].reshape(-1, 3, 3) - f[jacobian, None, :]) / FD_STEP, 1, 2)
            inverse[jacobian] = inverses(derivative)  # kept inverted: a chord step is then one product, not a solve
            has_jacobian[jacobian] = fresh[jacobian] = True
            newton_steps(jacobian)
        if len(trial):
            f_new = acc[3 * len(jacobian):]
            norm_new = np.abs(f_new).max(axis=1)
            descends = norm_new < norm[trial]
            accept = trial[descends]
            # Converging too slowly: refresh the Jacobian.
            has_jacobian[accept[norm_new[descends] > 0.1 * norm[accept]]] = False
            x[accept], f[accept], norm[accept] = x_new[accept], f_new[descends], norm_new[descends]
            for b, k in zip(accept.tolist(), (3 * len(jacobian) + np.flatnonzero(descends)).tolist()):
                at[b] = (wheels, k)
            fresh[accept], phase[accept] = False, _TOP
            if not descends.all():
                # A fresh Jacobian that overshoots: backtrack along the Newton direction (evaluated next round).
                back = fresh[trial] & ~descends & (step[trial] > 1e-3)
                b = trial[back]
                step[b] *= 0.5
                x_new[b] = x[b] + step[b, None] * dx[b]
                rejected = trial[~descends & ~back]
                phase[rejected[fresh[rejected]]] = _DONE  # no descent even with a fresh Jacobian: the best iterate stands
                stale = rejected[~fresh[rejected]]
                has_jacobian[stale] = False  # stale Jacobian: refresh and retry from the same point
                phase[stale] = _TOP
    states = []
    for b, solver in enumerate(solvers):
        solver._last = x[b].copy()
        solver._last_omega_sum = float(omega_sum[b])
        solver._jacobian = inverse[b].copy() if has_jacobian[b] else None
        states.append(QuasiStaticState(float(x[b, 0]), float(x[b, 1]), float(x[b, 2]), omega[b].copy(), float(norm[b]),
                                       bool(norm[b] <= ACCELERATION_TOL), f[b].copy(), at[b]))
    return states


def inverses(jacobians: np.ndarray) -> np.ndarray:
    """The inverses of Jacobians (k, 3, 3); NaN for a singular one (its step is then not finite)."""
    try:
        return np.linalg.inv(jacobians)
    except np.linalg.LinAlgError:
        out = np.full_like(jacobians, np.nan)
        for i, j in enumerate(jacobians):
            try:
                out[i] = np.linalg.inv(j)
            except np.linalg.LinAlgError:
                pass
        return out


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
