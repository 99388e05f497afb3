"""Slow, independent reference of the wheel–soil contact model (paper Eqs. 1–9, METHOD §1).

:class:`rover_slip_loc.physics.terramechanics.ContactModel` evaluates the contact integrals with fixed
Gauss–Legendre nodes in a compiled kernel, and solves the vertical balance (Eq. 2) for the
entry angle ``theta0`` by a bracketed Newton iteration. This module computes the same
quantities the slow way, one wheel at a time with scalar ``math``:

* every integral by adaptive quadrature (``scipy.integrate.quad``), with tight tolerances;
* ``theta0`` by ``scipy.optimize.brentq`` on the bracket ``[0, pi/2]``.

Only the model's *constants* are read from the :class:`ContactModel` instance (soil, ``radius``,
``width``, ``tyre_pressure``, ``gravity``, ``k``, ``flat_depth``, ``tan_phi``, ``d1``, ``d2``,
``options``); the geometry (``theta1``, sinkage), the stresses (Eqs. 1, 4, 8), the bulldozing
resistance (Eq. 7) and the integrands of Eqs. 2, 3, 6, 9 and of the drive torque are written out again here, so that
a mistake in the compiled kernel does not repeat itself in its check.

It is meant for tests and benchmarks, not for simulation: ~0.3 ms per wheel (about 2 ms for
six wheels), some 150–250 times slower than the compiled model (``benchmarks/bench_contact.py``,
``benchmarks/RESULTS_contact.md``). Where it differs from ``ContactModel`` on purpose, it is
for precision only: ``cos theta - cos theta0`` and ``theta - sin theta`` are written so that they
do not cancel at the tiny angles of a very light load. Angles in radians, SI units throughout.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq

from rover_slip_loc.physics.terramechanics import ContactModel, ContactSolution

MAX_ENTRY_ANGLE = 0.5 * math.pi  # theta0 of a wheel sunk by one radius (a buried wheel)
QUAD_EPSREL = 1e-11  # relative tolerance of every adaptive integral
# Absolute tolerance, relative to the integrand's size times the interval: integrals that cancel
# (e.g. Mz's ∫ tau_y sin(theta) over the symmetric flat part) cannot be had to QUAD_EPSREL of
# their own (near-zero) value, only to rounding of their terms.
QUAD_EPSABS_SCALE = 1e-13
QUAD_LIMIT = 200  # subintervals allowed to quad
SIDESLIP_LIMIT = 0.5 * math.pi - 1e-9  # |alpha| is clipped below pi/2 (as ContactModel.solve does)


def sign(value: float) -> float:
    """sgn(value) in {-1, 0, 1}."""
    return float((value > 0.0) - (value < 0.0))


def x_minus_sin(x: float) -> float:
    """x - sin x, by its Taylor series where the difference would cancel (|x| < 0.1; the first
    term left out is below 2e-15 of the sum there)."""
    if abs(x) < 0.1:
        x2 = x * x
        return x * x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0)))
    return x - math.sin(x)


def integrate(function, lower: float, upper: float) -> float:
    """∫[lower, upper] function(theta) dtheta by adaptive Gauss–Kronrod quadrature (QUADPACK's
    QAGS), to QUAD_EPSREL of the value or QUAD_EPSABS_SCALE of ``max|f| (upper - lower)``,
    with ``max|f|`` sampled at both ends and the middle."""
    if not upper > lower:
        return 0.0
    size = max(abs(function(lower)), abs(function(0.5 * (lower + upper))), abs(function(upper)))
    epsabs = max(QUAD_EPSABS_SCALE * size * (upper - lower), 1e-300)
    value, _error = quad(function, lower, upper, epsabs=epsabs, epsrel=QUAD_EPSREL, limit=QUAD_LIMIT)
    return value


@dataclass(frozen=True)
class ReferenceWheel:
    """One wheel at one slip ``s`` [-] and sideslip ``alpha`` [rad] on the model's soil.

    Every method is a scalar function of scalars; ``theta`` and ``theta0`` in radians.
    """

    model: ContactModel
    slip: float
    sideslip: float

    # --- geometry (METHOD §1, "Geometry") -----------------------------------------------

    def flat_half_angle(self, theta0: float) -> float:
        """theta1 [rad]: ``cos theta1 = cos theta0 + h1/R``, or 0 while ``R(1 - cos theta0) <= h1``
        (the tyre stays round; always for the rigid option, where ``h1`` is infinite)."""
        m = self.model
        if not self.round_sinkage(theta0) > m.flat_depth:
            return 0.0
        return math.acos(min(1.0, math.cos(theta0) + m.flat_depth / m.radius))

    def round_sinkage(self, theta0: float) -> float:
        """R (1 - cos theta0) [m], the sinkage of a wheel that stays round, as ``2 R sin^2(theta0/2)``
        (no cancellation at small angles)."""
        return 2.0 * self.model.radius * math.sin(0.5 * theta0) ** 2

    def sinkage(self, theta0: float, theta1: float) -> float:
        """Depth of the wheel's lowest point below the undisturbed surface [m]: the flat part's
        depth ``h1`` when the tyre flattens, ``R(1 - cos theta0)`` when it stays round."""
        round_sinkage = self.round_sinkage(theta0)
        return min(self.model.flat_depth, round_sinkage) if theta1 > 0.0 else round_sinkage

    def arc_depth(self, theta: float, theta0: float) -> float:
        """h(theta) = R (cos theta - cos theta0) [m] on the rigid front arc, written as
        ``2 R sin((theta0 + theta)/2) sin((theta0 - theta)/2)`` so that it keeps full relative
        precision at the tiny angles of a very light load."""
        depth = 2.0 * self.model.radius * math.sin(0.5 * (theta0 + theta)) * math.sin(0.5 * (theta0 - theta))
        return max(depth, 0.0)

    # --- stresses (Eqs. 1, 4, 8) and bulldozing (Eq. 7) --------------------------------

    def arc_pressure(self, theta: float, theta0: float) -> float:
        """sigma_z = k h(theta)^n [Pa] on the rigid arc (Eq. 1)."""
        return self.model.k * self.arc_depth(theta, theta0) ** self.model.soil.n

    def shear_x(self, theta: float, theta0: float, sigma: float) -> float:
        """tau_x [Pa] (Eq. 4): ``sgn(j)(c + sigma tan phi)(1 - exp(-|j|/Kx))`` with the shear
        displacement ``j = R s (theta0 - theta)`` ("paper") or
        ``j = R[(theta0 - theta) - (1 - s)(sin theta0 - sin theta)]`` ("janosi")."""
        m, s = self.model, self.slip
        if m.options.shear_displacement == "paper":
            # As METHOD writes it: sgn(s) (c + sigma tan phi)(1 - exp(-R |s| (theta0 - theta) / Kx)).
            magnitude = -math.expm1(-m.radius * abs(s) * (theta0 - theta) / m.soil.kx)
            return sign(s) * (m.soil.c + sigma * m.tan_phi) * magnitude
        # (θ0 - θ) - (1 - s)(sin θ0 - sin θ) = s (θ0 - θ) + (1 - s)[g(θ0) - g(θ)], g(x) = x - sin x,
        # which keeps its precision when both angles are small.
        j = m.radius * (s * (theta0 - theta) + (1.0 - s) * (x_minus_sin(theta0) - x_minus_sin(theta)))
        return sign(j) * (m.soil.c + sigma * m.tan_phi) * -math.expm1(-abs(j) / m.soil.kx)

    def shear_y(self, theta: float, theta0: float, sigma: float) -> float:
        """tau_y [Pa] (Eq. 8): ``sgn(alpha)(c + sigma tan phi)(1 - exp(-R(1 - |s|)(theta0 - theta)|tan alpha|/Ky))``."""
        m = self.model
        j = m.radius * (1.0 - abs(self.slip)) * (theta0 - theta) * abs(math.tan(self.sideslip))
        return sign(self.sideslip) * (m.soil.c + sigma * m.tan_phi) * -math.expm1(-j / m.soil.ky)

    def bulldozing(self, depth: float) -> float:
        """F_yb(h) = D1 (c h + D2 rho g h^2 / 2) [N/m] (Eq. 7, Ishigami 2007)."""
        m = self.model
        return m.d1 * (m.soil.c * depth + 0.5 * m.d2 * m.soil.rho * m.gravity * depth * depth)

    def bulldozing_sign(self) -> float:
        """sgn(alpha) of Eq. 6, regularised as ``tanh(alpha / bulldozing_sideslip_rad)``."""
        return math.tanh(self.sideslip / self.model.options.bulldozing_sideslip_rad)

    # --- Eq. 2 and theta0 ----------------------------------------------------------------

    def vertical_load(self, theta0: float) -> float:
        """W(theta0) = R b ∫[θ1,θ0] (σ cos θ + τx sin θ) dθ + 2 b x_A p_gr [N] (Eq. 2)."""
        m = self.model
        theta1 = self.flat_half_angle(theta0)

        def integrand(theta: float) -> float:
            sigma = self.arc_pressure(theta, theta0)
            return sigma * math.cos(theta) + self.shear_x(theta, theta0, sigma) * math.sin(theta)

        arc = m.radius * m.width * integrate(integrand, theta1, theta0)
        flat = 2.0 * m.width * m.radius * math.sin(theta1) * m.tyre_pressure if theta1 > 0.0 else 0.0
        return arc + flat

    def entry_angle(self, load: float) -> float:
        """theta0 [rad] with ``vertical_load(theta0) == load``, by Brent's method on [0, pi/2].

        ``load <= 0`` gives 0 (off the ground); a load the soil cannot carry at pi/2 gives pi/2.
        """
        if not load > 0.0:
            return 0.0
        excess_at_buried = self.vertical_load(MAX_ENTRY_ANGLE) - load
        if excess_at_buried <= 0.0:
            return MAX_ENTRY_ANGLE
        return brentq(lambda theta0: self.vertical_load(theta0) - load, 0.0, MAX_ENTRY_ANGLE,
                      xtol=1e-15, rtol=4.0 * np.finfo(float).eps, maxiter=500)

    # --- Eqs. 3, 6, 9 and the drive torque ---------------------------------------------------

    def loads(self, theta0: float) -> tuple[float, float, float, float, float, float]:
        """(theta1 [rad], sinkage [m], Fx [N], Fy [N], Mz [N m], T [N m]) at entry angle ``theta0``."""
        m = self.model
        r, b = m.radius, m.width
        theta1 = self.flat_half_angle(theta0)
        flat_depth = m.flat_depth
        p_gr = m.tyre_pressure
        bulldoze_sign = self.bulldozing_sign()

        # Eq. 3: rigid arc, then the flat part's shear (in R dtheta, as printed).
        def fx_arc(theta: float) -> float:
            sigma = self.arc_pressure(theta, theta0)
            return -sigma * math.sin(theta) + self.shear_x(theta, theta0, sigma) * math.cos(theta)

        fx = r * b * integrate(fx_arc, theta1, theta0)
        fx += r * b * integrate(lambda theta: self.shear_x(theta, theta0, p_gr), -theta1, theta1)

        # Eq. 6 (Ishigami's form): lateral shear plus regularised bulldozing.
        def fy_arc(theta: float) -> float:
            sigma = self.arc_pressure(theta, theta0)
            depth = self.arc_depth(theta, theta0)
            return r * b * self.shear_y(theta, theta0, sigma) + bulldoze_sign * self.bulldozing(depth) * (r - depth * math.cos(theta))

        def fy_flat(theta: float) -> float:
            return r * b * self.shear_y(theta, theta0, p_gr) + bulldoze_sign * self.bulldozing(flat_depth) * (r - flat_depth * math.cos(theta))

        fy = -(integrate(fy_arc, theta1, theta0) + integrate(fy_flat, -theta1, theta1))

        # Eq. 9: aligning moment.
        def mz_arc(theta: float) -> float:
            return self.shear_y(theta, theta0, self.arc_pressure(theta, theta0)) * math.sin(theta)

        def mz_flat(theta: float) -> float:
            return self.shear_y(theta, theta0, p_gr) * math.sin(theta)

        mz = -(r * r) * b * (integrate(mz_arc, theta1, theta0) + integrate(mz_flat, -theta1, theta1))

        # Drive torque about the axle: the moment of the rim shear, T = R^2 b ∫ tau_x dθ, on the
        # arc and on the flat part (there in R dθ with lever arm R, as Eq. 3's shear term).
        def shear_arc(theta: float) -> float:
            return self.shear_x(theta, theta0, self.arc_pressure(theta, theta0))

        torque = (r * r) * b * (integrate(shear_arc, theta1, theta0)
                                + integrate(lambda theta: self.shear_x(theta, theta0, p_gr), -theta1, theta1))
        return theta1, self.sinkage(theta0, theta1), fx, fy, mz, torque


def sanitise_inputs(load, slip, sideslip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs broadcast to one shape (m,), with the contract of ``ContactModel.solve``: a non-
    finite load counts as 0 (no contact), slip is clipped to [-1, 1] (NaN -> 0) and sideslip to
    (-pi/2, pi/2) (NaN -> 0)."""
    load, slip, sideslip = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (load, slip, sideslip))
    load, slip, sideslip = (np.array(a) for a in np.broadcast_arrays(load, slip, sideslip))
    load = np.where(np.isfinite(load), load, 0.0)
    slip = np.clip(np.where(np.isnan(slip), 0.0, slip), -1.0, 1.0)
    sideslip = np.clip(np.where(np.isnan(sideslip), 0.0, sideslip), -SIDESLIP_LIMIT, SIDESLIP_LIMIT)
    return load.ravel(), slip.ravel(), sideslip.ravel()


def reference_solve(model: ContactModel, load, slip, sideslip) -> ContactSolution:
    """Contact solution by adaptive quadrature and Brent's method, wheel by wheel.

    ``load`` [N], ``slip`` [-] and ``sideslip`` [rad] broadcast to one shape (m,); every field of
    the returned :class:`ContactSolution` has shape (m,). Same equations, options and input
    clipping as ``model.solve``.
    """
    load, slip, sideslip = sanitise_inputs(load, slip, sideslip)
    rows = []
    for w, s, a in zip(load, slip, sideslip):
        wheel = ReferenceWheel(model, float(s), float(a))
        theta0 = wheel.entry_angle(float(w))
        rows.append((theta0, *wheel.loads(theta0)))
    return ContactSolution(*(np.array(column, dtype=float) for column in zip(*rows)))


def reference_vertical_load(model: ContactModel, theta0: float, slip: float) -> float:
    """Eq. 2's W(theta0, s) [N] by adaptive quadrature (scalar), for checking the fast solver's root."""
    return ReferenceWheel(model, float(slip), 0.0).vertical_load(float(theta0))
