"""Compliant wheel on compliant ground: the wheel–soil contact model (paper Eqs. 1–9, METHOD §1).

Angles ``theta`` are measured at the wheel centre from the downward vertical, positive towards
the direction of travel; ``theta0`` is the entry angle, ``theta1`` bounds the flattened part of
the tyre (``[-theta1, theta1]``). Everything is vectorised over wheels: inputs broadcast to a
common shape ``(m,)`` and every output has that shape. SI units throughout.

The integrals are computed with fixed Gauss–Legendre nodes on the rigid arc ``[theta1, theta0]``
and on the flat part ``[-theta1, theta1]``; ``theta0`` comes from a bracketed (Illinois) solve of
the vertical balance, Eq. 2. :mod:`rover_slip_loc.terramechanics_reference` computes the same
quantities with adaptive quadrature, for tests and the benchmark.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.config import Soil
from rover_slip_loc.errors import ConfigError

SHEAR_DISPLACEMENTS = ("paper", "janosi")
MAX_ENTRY_ANGLE = 0.5 * math.pi  # a sinkage of one wheel radius: the wheel is buried


@dataclass(frozen=True)
class ContactOptions:
    """Model options a terramechanics user may want to change.

    rigid: a rigid wheel, no tyre flattening (as if ``p_gr`` were infinite).
    shear_displacement: ``"paper"``, the paper's ``j = R s (theta0 - theta)``, or ``"janosi"``,
        the full Janosi–Hanamoto ``j = R[(theta0 - theta) - (1 - s)(sin theta0 - sin theta)]``.
    bulldozing_sideslip_rad: the bulldozing term of Eq. 6 carries ``sgn(alpha)``; it is replaced
        by ``tanh(alpha / bulldozing_sideslip_rad)`` so that it fades in continuously over a
        sideslip of this size instead of jumping at ``alpha = 0`` (which makes the dynamics chatter).
    nodes: Gauss–Legendre nodes on each of the two contact segments.
    """

    rigid: bool = False
    shear_displacement: str = "paper"
    bulldozing_sideslip_rad: float = math.radians(0.5)
    nodes: int = 16

    def __post_init__(self) -> None:
        if self.shear_displacement not in SHEAR_DISPLACEMENTS:
            raise ConfigError(
                f"shear_displacement = {self.shear_displacement!r}: allowed values are {', '.join(SHEAR_DISPLACEMENTS)}"
            )
        if not self.bulldozing_sideslip_rad > 0.0:
            raise ConfigError(f"bulldozing_sideslip_rad = {self.bulldozing_sideslip_rad!r}: must be > 0")
        if not 2 <= self.nodes <= 200:
            raise ConfigError(f"nodes = {self.nodes!r}: allowed range is [2, 200]")


@dataclass(frozen=True)
class ContactSolution:
    """The contact state and wheel-frame loads of each wheel, every field of shape (m,)."""

    theta0: np.ndarray  # entry angle [rad]
    theta1: np.ndarray  # half-angle of the flattened part [rad] (0: the tyre stays round)
    sinkage: np.ndarray  # depth of the wheel's lowest point below the undisturbed surface [m]
    fx: np.ndarray  # longitudinal force (drawbar pull), along the wheel heading [N]
    fy: np.ndarray  # lateral force, to the wheel's left [N]
    mz: np.ndarray  # aligning moment about the vertical [N m]


class ContactModel:
    """Wheel–soil contact of one wheel type on one soil (Eqs. 1–9)."""

    def __init__(
        self,
        soil: Soil,
        wheel_radius: float,
        wheel_width: float,
        tyre_pressure: float,
        gravity: float,
        options: ContactOptions | None = None,
    ) -> None:
        self.soil = soil
        self.options = options or ContactOptions()
        self.radius = float(wheel_radius)
        self.width = float(wheel_width)
        self.tyre_pressure = math.inf if self.options.rigid else float(tyre_pressure)
        self.gravity = float(gravity)
        self.k = soil.kc / self.width + soil.kphi  # Eq. 1: k = kc/b + kphi
        # Pressure continuity at A: depth of the flattened part, h1 = (p_gr/k)^(1/n).
        self.flat_depth = (self.tyre_pressure / self.k) ** (1.0 / soil.n)
        self.tan_phi = math.tan(soil.phi)
        # Bulldozing coefficients (Eq. 7, Ishigami 2007).
        xc = 0.25 * math.pi - 0.5 * soil.phi
        cot_xc = 1.0 / math.tan(xc)
        self.d1 = cot_xc + math.tan(xc + soil.phi)
        self.d2 = cot_xc + cot_xc**2 * self.tan_phi  # cot^2(Xc) / cot(phi)
        nodes, weights = np.polynomial.legendre.leggauss(self.options.nodes)
        self._x = nodes  # on [-1, 1]
        self._w = weights
        # Warm start of entry_angle: the last solution and slope dW/dtheta0 (no effect on results
        # beyond the solver tolerance).
        self._hint: np.ndarray | None = None
        self._hint_slope = np.zeros(0)

    # --- pieces of the model -------------------------------------------------------------

    def flat_half_angle(self, theta0: np.ndarray) -> np.ndarray:
        """theta1 from ``cos theta1 = cos theta0 + h1/R``; 0 while ``R(1 - cos theta0) <= h1``."""
        cos_theta1 = np.cos(theta0) + self.flat_depth / self.radius
        return np.arccos(np.clip(cos_theta1, -1.0, 1.0))

    def sinkage(self, theta0: np.ndarray, theta1: np.ndarray) -> np.ndarray:
        """Depth of the lowest point: h1 when the tyre flattens, ``R(1 - cos theta0)`` when rigid."""
        rigid_sinkage = self.radius * (1.0 - np.cos(theta0))
        return np.where(theta1 > 0.0, np.minimum(self.flat_depth, rigid_sinkage), rigid_sinkage)

    def bulldozing_per_width(self, depth: np.ndarray) -> np.ndarray:
        """F_yb(h) = D1 (c h + D2 rho g h^2 / 2) [N/m] (Eq. 7)."""
        soil = self.soil
        return self.d1 * (soil.c * depth + 0.5 * self.d2 * soil.rho * self.gravity * depth**2)

    def _nodes(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gauss–Legendre abscissae (m, N) and weights (m, N) on [lower, upper] per wheel."""
        half = 0.5 * (upper - lower)[:, None]
        theta = 0.5 * (upper + lower)[:, None] + half * self._x
        return theta, half * self._w

    def _shear_x(self, theta: np.ndarray, theta0: np.ndarray, slip: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """tau_x [Pa] (Eq. 4): Mohr–Coulomb with Janosi–Hanamoto build-up along the shear displacement."""
        t0 = theta0[:, None]
        s = slip[:, None]
        if self.options.shear_displacement == "paper":
            j = self.radius * s * (t0 - theta)
        else:
            j = self.radius * ((t0 - theta) - (1.0 - s) * (np.sin(t0) - np.sin(theta)))
        # sgn(j)(1 - exp(-|j|/Kx)) is smooth through j = 0: its magnitude vanishes there.
        return np.sign(j) * (self.soil.c + sigma * self.tan_phi) * -np.expm1(-np.abs(j) / self.soil.kx)

    def _shear_y(self, theta: np.ndarray, theta0: np.ndarray, slip: np.ndarray, sideslip: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """tau_y [Pa] (Eq. 8)."""
        j = self.radius * (1.0 - np.abs(slip))[:, None] * (theta0[:, None] - theta) * np.abs(np.tan(sideslip))[:, None]
        return np.sign(sideslip)[:, None] * (self.soil.c + sigma * self.tan_phi) * -np.expm1(-j / self.soil.ky)

    def _arc_pressure(self, theta: np.ndarray, theta0: np.ndarray) -> np.ndarray:
        """sigma_z = k h^n, h = R(cos theta - cos theta0), on the rigid arc (Eq. 1)."""
        depth = np.maximum(self.radius * (np.cos(theta) - np.cos(theta0)[:, None]), 0.0)
        return self.k * depth**self.soil.n

    # --- Eq. 2 and its solution ------------------------------------------------------------

    def vertical_load(self, theta0: np.ndarray, slip: np.ndarray) -> np.ndarray:
        """W(theta0, s) = R b ∫[θ1,θ0](σ cos θ + τx sin θ)dθ + 2 b x_A p_gr [N] (Eq. 2)."""
        theta0 = np.asarray(theta0, dtype=float)
        slip = np.asarray(slip, dtype=float)
        theta1 = self.flat_half_angle(theta0)
        theta, w = self._nodes(theta1, theta0)
        sigma = self._arc_pressure(theta, theta0)
        tau_x = self._shear_x(theta, theta0, slip, sigma)
        arc = self.radius * self.width * np.sum(w * (sigma * np.cos(theta) + tau_x * np.sin(theta)), axis=1)
        flat = 2.0 * self.width * self.radius * np.sin(theta1) * np.where(theta1 > 0.0, self.tyre_pressure, 0.0)
        return arc + flat

    def entry_angle(self, load: np.ndarray, slip: np.ndarray, *, rtol: float = 1e-11, max_iter: int = 100) -> np.ndarray:
        """theta0 solving Eq. 2, ``vertical_load(theta0, slip) = load``.

        Warm start: from the previous call's solution (same shape), a few secant steps seeded
        with the last slope dW/dtheta0. Where they do not converge, and on a cold start, the
        bracketed Illinois method on [0, pi/2]. A load the soil cannot carry even at
        ``theta0 = pi/2`` gives ``pi/2`` (a buried wheel); a load ``<= 0`` gives 0.
        """
        load = np.asarray(load, dtype=float)
        slip = np.asarray(slip, dtype=float)
        tol = rtol * np.maximum(np.abs(load), 1e-300)
        theta0 = np.where(load <= 0.0, 0.0, MAX_ENTRY_ANGLE)
        todo = load > 0.0
        if self._hint is not None and self._hint.shape == load.shape and todo.any():
            a = self._hint.copy()
            fa = self.vertical_load(a, slip) - load
            b = np.clip(a - fa / self._hint_slope, 1e-9, MAX_ENTRY_ANGLE)
            for _ in range(4):
                fb = self.vertical_load(b, slip) - load
                done = np.abs(fb) <= tol
                if done[todo].all():
                    break
                denom = fb - fa
                c = np.where(denom != 0.0, b - fb * (b - a) / np.where(denom != 0.0, denom, 1.0), b)
                a, fa, b = b, fb, np.clip(c, 1e-9, MAX_ENTRY_ANGLE)
            ok = todo & done & np.isfinite(b)
            theta0 = np.where(ok, b, theta0)
            slope = (fb - fa) / np.where(b != a, b - a, np.inf)
            self._hint_slope = np.where(ok & (slope > 0.0) & np.isfinite(slope), slope, self._hint_slope)
            todo = todo & ~ok
        if todo.any():
            idx = np.flatnonzero(todo)
            theta0[idx], slope = self._illinois(load[idx], slip[idx], tol[idx], max_iter)
            if self._hint is not None and self._hint.shape == load.shape:
                self._hint_slope[idx] = slope
            else:
                self._hint_slope = np.full(load.shape, 1.0)
                self._hint_slope[idx] = slope
        self._hint = theta0.copy()
        return theta0

    def _illinois(self, load: np.ndarray, slip: np.ndarray, tol: np.ndarray, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
        """Bracketed (Illinois) solve of Eq. 2 on [0, pi/2]; returns theta0 and the last secant
        slope dW/dtheta0 of each wheel (positive loads only)."""
        lo = np.zeros_like(load)
        hi = np.full_like(load, MAX_ENTRY_ANGLE)
        f_lo = -load  # W(0) = 0
        f_hi = self.vertical_load(hi, slip) - load
        theta0 = np.full_like(load, MAX_ENTRY_ANGLE)  # where even pi/2 cannot carry the load
        active = f_hi > 0.0
        for _ in range(max_iter):
            if not active.any():
                break
            idx = np.flatnonzero(active)
            a, b, fa, fb = lo[idx], hi[idx], f_lo[idx], f_hi[idx]
            c = b - fb * (b - a) / (fb - fa)
            c = np.where(np.isfinite(c) & (c > np.minimum(a, b)) & (c < np.maximum(a, b)), c, 0.5 * (a + b))
            fc = self.vertical_load(c, slip[idx]) - load[idx]
            crossed = fc * fb < 0.0
            # Illinois step: keep the bracket; halve the retained end's value when it is kept twice.
            lo[idx] = np.where(crossed, b, a)
            f_lo[idx] = np.where(crossed, fb, 0.5 * fa)
            hi[idx], f_hi[idx] = c, fc
            theta0[idx] = c
            done = (np.abs(fc) <= tol[idx]) | (np.abs(b - a) <= 1e-15)
            active[idx[done]] = False
        slope = (f_hi - f_lo) / np.where(hi != lo, hi - lo, np.inf)
        return theta0, np.where(slope > 0.0, slope, load / np.maximum(theta0, 1e-9))

    # --- Eqs. 3, 6, 9 ----------------------------------------------------------------------

    def solve(self, load, slip, sideslip) -> ContactSolution:
        """Contact solution for ``load`` [N], ``slip`` [-] in [-1, 1] and ``sideslip`` [rad].

        Inputs broadcast to one shape (m,); non-finite or out-of-range values are clipped so
        that the result is always finite (slip to [-1, 1], sideslip to (-pi/2, pi/2)).
        """
        load, slip, sideslip = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (load, slip, sideslip))
        load, slip, sideslip = np.broadcast_arrays(load, slip, sideslip)
        load = np.nan_to_num(load, nan=0.0, posinf=0.0, neginf=0.0)
        slip = np.clip(np.nan_to_num(slip, nan=0.0), -1.0, 1.0)
        sideslip = np.clip(np.nan_to_num(sideslip, nan=0.0), -0.5 * math.pi + 1e-9, 0.5 * math.pi - 1e-9)

        theta0 = self.entry_angle(load, slip)
        theta1 = self.flat_half_angle(theta0)
        r, b = self.radius, self.width

        # Rigid front arc [theta1, theta0].
        th_a, w_a = self._nodes(theta1, theta0)
        sigma_a = self._arc_pressure(th_a, theta0)
        depth_a = np.maximum(r * (np.cos(th_a) - np.cos(theta0)[:, None]), 0.0)
        tau_xa = self._shear_x(th_a, theta0, slip, sigma_a)
        tau_ya = self._shear_y(th_a, theta0, slip, sideslip, sigma_a)

        # Flattened part [-theta1, theta1]: sigma = p_gr, depth h1.
        th_f, w_f = self._nodes(-theta1, theta1)
        # A rigid wheel (p_gr infinite) has theta1 = 0: the flat part has zero weight.
        flat = np.broadcast_to((theta1 > 0.0)[:, None], th_f.shape)
        sigma_f = np.where(flat, self.tyre_pressure, 0.0)
        depth_f = np.where(flat, self.flat_depth, 0.0)
        tau_xf = self._shear_x(th_f, theta0, slip, sigma_f)
        tau_yf = self._shear_y(th_f, theta0, slip, sideslip, sigma_f)

        # Eq. 3: the flat part's shear is integrated in R dtheta, as printed (METHOD §1).
        fx = r * b * np.sum(w_a * (-sigma_a * np.sin(th_a) + tau_xa * np.cos(th_a)), axis=1)
        fx += r * b * np.sum(w_f * tau_xf, axis=1)

        # Eq. 6 in Ishigami's form; sgn(alpha) of the bulldozing term regularised (ContactOptions).
        bulldoze_sign = np.tanh(sideslip / self.options.bulldozing_sideslip_rad)
        lateral_a = r * b * tau_ya + bulldoze_sign[:, None] * self.bulldozing_per_width(depth_a) * (r - depth_a * np.cos(th_a))
        lateral_f = r * b * tau_yf + bulldoze_sign[:, None] * self.bulldozing_per_width(depth_f) * (r - depth_f * np.cos(th_f))
        fy = -(np.sum(w_a * lateral_a, axis=1) + np.sum(w_f * lateral_f, axis=1))

        # Eq. 9: aligning moment.
        mz = -(r**2) * b * (np.sum(w_a * tau_ya * np.sin(th_a), axis=1) + np.sum(w_f * tau_yf * np.sin(th_f), axis=1))

        return ContactSolution(theta0, theta1, self.sinkage(theta0, theta1), fx, fy, mz)
