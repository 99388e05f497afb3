"""Compiled kernel of the wheel–soil contact model (paper Eqs. 1–9, METHOD §1), with numba.

:class:`rover_slip_loc.physics.terramechanics.ContactModel` packs its constants into a parameter vector
(:func:`pack_parameters`) and its Gauss–Legendre rule into a table of node pairs
(:func:`pack_rule`) and calls :func:`solve_wheels`, which loops over the wheels in compiled
code. Per wheel it

* sanitises the inputs as ``ContactModel.solve`` documents it (a non-finite load is 0, slip is
  clipped to [-1, 1] and sideslip to (-pi/2, pi/2), NaN to 0);
* solves the vertical balance, Eq. 2, for the entry angle ``theta0`` by a bracketed
  (safeguarded) Newton iteration on [0, pi/2]: ``load <= 0`` gives 0, a load the soil cannot
  carry even at pi/2 gives pi/2, otherwise ``|W(theta0) - load| <= rtol * load``;
* integrates Eqs. 3, 6 and 9 and the drive torque with the model's Gauss–Legendre nodes on the
  rigid arc ``[theta1, theta0]`` and on the flat part ``[-theta1, theta1]``, in the same pass over
  the nodes as the last evaluation of Eq. 2.

Why compiled: in numpy the same computation costs ~55 µs per evaluation of Eq. 2 whatever the
number of wheels (per-call overhead), ~0.7 ms per 6-wheel solve; the goal (issue 2, point 7) is
100x faster than the adaptive reference (~2 ms), i.e. ~20 µs. See benchmarks/RESULTS_contact.md.

Equations, all as in METHOD §1 (angles from the downward vertical, positive forwards):

* geometry: ``h1 = (p_gr/k)^(1/n)``, ``cos theta1 = cos theta0 + h1/R`` (theta1 = 0 while
  ``R(1 - cos theta0) <= h1``, and always for the rigid option, where ``h1`` is infinite);
  sinkage ``h1`` when the tyre flattens, ``R(1 - cos theta0)`` when it does not;
* Eq. 1: ``sigma = k h^n``, ``h = R(cos theta - cos theta0)`` on the arc, ``p_gr`` on the flat part;
* Eq. 4: ``tau_x = sgn(j)(c + sigma tan phi)(1 - exp(-|j|/Kx))`` with ``j = R s (theta0 - theta)``
  ("paper") or ``j = R[(theta0 - theta) - (1 - s)(sin theta0 - sin theta)]`` ("janosi");
* Eq. 8: ``tau_y = sgn(alpha)(c + sigma tan phi)(1 - exp(-R(1 - |s|)(theta0 - theta)|tan alpha|/Ky))``;
* Eq. 2: ``W = R b ∫[θ1,θ0](σ cos θ + τx sin θ)dθ + 2 b R sin(θ1) p_gr``;
* Eq. 3: ``Fx = R b ∫[θ1,θ0](-σ sin θ + τx cos θ)dθ + R b ∫[-θ1,θ1] τx dθ`` (flat part in R dθ, as printed);
* Eqs. 6 (Ishigami's form), 7: ``Fy = -∫[-θ1,θ0](R b τy + tanh(α/α_b) F_yb(h)(R - h cos θ))dθ``,
  ``F_yb(h) = D1 (c h + D2 ρ g h²/2)``, ``h = h1`` on the flat part;
* Eq. 9: ``Mz = -R² b ∫[-θ1,θ0] τy sin θ dθ``;
* drive torque about the axle (Wong's ``T = R² b ∫ τ dθ``, METHOD §1 has no equation for it):
  ``T = R² b ∫[θ1,θ0] τx dθ + R² b ∫[-θ1,θ1] τx dθ``, the flat part in R dθ with lever arm R,
  as Eq. 3's shear term is integrated (so ``T = R Fx`` of the shear terms on the flat part). The
  normal stress of the arc is radial and that of the flat part symmetric about the axle: neither
  has a moment about it.

Two ways of evaluating the same expressions with fewer ``sin``/``cos``/``exp`` calls than one
per node (exact in exact arithmetic; the rounding differs by ~1e-14 relative):

* Gauss–Legendre nodes come in pairs ``±xi``. On the arc a node is ``theta = theta0 - d``,
  ``d = half (1 ∓ xi)``, ``half = (theta0 - theta1)/2``: ``sin(d/2)`` and ``cos(d/2)`` follow by
  angle addition from those of ``half/2`` and ``half xi/2`` (one sin/cos pair per node pair), then
  ``cos theta``, ``sin theta`` and the depth ``R(cos theta - cos theta0) = R(sin theta0 sin d -
  cos theta0 (1 - cos d))`` with ``1 - cos d = 2 sin^2(d/2)``: no division, and the depth keeps
  its relative precision at the tiny angles of a very light load (a difference of cosines does not).
* Where the exponent of the shear build-up is linear in the node (the paper's ``j``, the lateral
  ``j_y``), ``1 - exp(-(a0 ∓ a1 xi))`` at ``±xi`` comes from ``expm1(-a0)``, ``exp(-a0)`` and one
  ``expm1(a1 xi)`` per pair.

The Newton iteration runs in a variable ``psi`` that equals ``theta0`` while the tyre stays round
and ``theta_on + theta1`` once it flattens (``theta_on``: the entry angle where it starts to,
``R(1 - cos theta_on) = h1``): W(theta0) has an infinite slope at ``theta_on`` (theta1 grows like
the square root of ``theta0 - theta_on``), W(psi) only a kink. From a small-angle first guess it
converges on a 6-node rule (cheap; its last Newton step is taken without checking), then on the
model's rule to ``rtol``, which usually takes a single evaluation, the one that also yields the
forces. theta1 is reported as the solve found it, ``psi - theta_on``, which satisfies
``cos theta1 = cos theta0 + h1/R`` to rounding.

Compiled with ``cache=True``: the first call in a fresh environment compiles (seconds, see
RESULTS_contact.md); later processes load the machine code from numba's cache, in the package's
``__pycache__`` when that is writable, else in a per-user directory (``~/.cache/numba``), or in
``NUMBA_CACHE_DIR`` when set. Where no cache directory is writable at all, :func:`compiled` falls
back to compiling in every process, with a warning, instead of failing at import.
"""
from __future__ import annotations

import math
import warnings

import numba
import numpy as np

MAX_ENTRY_ANGLE = 0.5 * math.pi  # theta0 of a buried wheel
SIDESLIP_LIMIT = 0.5 * math.pi - 1e-9  # |alpha| is clipped below pi/2
COARSE_NODES = 6  # Gauss–Legendre nodes of the first (coarse) stage of the theta0 solve
COARSE_RTOL = 1e-5  # relative residual of Eq. 2 at which the coarse stage takes its last step
SPLIT_LIMIT = 300.0  # largest exponent for which expm1 is split into per-pair factors (no overflow)

# Layout of the parameter vector (pack_parameters).
P_RADIUS = 0  # R [m]
P_WIDTH = 1  # b [m]
P_K = 2  # k = kc/b + kphi
P_N = 3  # sinkage exponent n
P_FLAT_DEPTH = 4  # h1 [m] (inf for the rigid option)
P_TYRE_PRESSURE = 5  # p_gr [Pa] (inf for the rigid option)
P_COHESION = 6  # c [Pa]
P_TAN_PHI = 7  # tan(phi)
P_KX = 8  # Kx [m]
P_KY = 9  # Ky [m]
P_D1 = 10  # D1 of Eq. 7
P_D2_RHO_G_HALF = 11  # D2 rho g / 2 of Eq. 7 [N/m^3]
P_BULLDOZING_SIDESLIP = 12  # regularisation width of sgn(alpha) in Eq. 6 [rad]
P_JANOSI = 13  # 1.0: Janosi–Hanamoto shear displacement, 0.0: the paper's
P_ONSET = 14  # theta_on [rad]: entry angle where the tyre starts to flatten (inf: never)
P_PSI_MAX = 15  # psi of theta0 = pi/2
P_BEKKER = 16  # b k sqrt(2R) I_n: the rigid wheel's small-sinkage W = P_BEKKER z^(n + 1/2) [N]
N_PARAMETERS = 17

# Rows of solve_wheels' result.
OUT_THETA0, OUT_THETA1, OUT_SINKAGE, OUT_FX, OUT_FY, OUT_MZ, OUT_TORQUE = range(7)
N_OUT = 7


_caching = True  # False once numba has found no writable cache directory


def compiled(function):
    """``numba.njit(cache=True)``; without a writable cache directory ``numba.njit`` (warns once)."""
    global _caching
    if _caching:
        try:
            return numba.njit(cache=True)(function)
        except RuntimeError as error:  # numba: "cannot cache function ...: no locator available for file ..."
            _caching = False
            warnings.warn(f"{error}: the contact-model kernel is compiled again in every process (seconds); "
                          "set NUMBA_CACHE_DIR to a writable directory to cache it", RuntimeWarning, stacklevel=2)
    return numba.njit(function)


# --- constants (Python) ------------------------------------------------------------------


def pack_parameters(*, radius: float, width: float, k: float, n: float, flat_depth: float, tyre_pressure: float,
                    cohesion: float, tan_phi: float, kx: float, ky: float, d1: float, d2: float, rho: float,
                    gravity: float, bulldozing_sideslip: float, janosi: bool) -> np.ndarray:
    """The model's constants as the kernel's parameter vector (layout: the ``P_*`` indices)."""
    p = np.zeros(N_PARAMETERS)
    p[P_RADIUS], p[P_WIDTH], p[P_K], p[P_N] = radius, width, k, n
    p[P_FLAT_DEPTH], p[P_TYRE_PRESSURE] = flat_depth, tyre_pressure
    p[P_COHESION], p[P_TAN_PHI], p[P_KX], p[P_KY] = cohesion, tan_phi, kx, ky
    p[P_D1], p[P_D2_RHO_G_HALF] = d1, 0.5 * d2 * rho * gravity
    p[P_BULLDOZING_SIDESLIP], p[P_JANOSI] = bulldozing_sideslip, 1.0 if janosi else 0.0
    if flat_depth < radius:  # the tyre flattens before the wheel is buried
        onset = math.acos(1.0 - flat_depth / radius)
        p[P_ONSET], p[P_PSI_MAX] = onset, onset + math.acos(flat_depth / radius)
    else:
        p[P_ONSET], p[P_PSI_MAX] = math.inf, MAX_ENTRY_ANGLE
    # ∫[0,1](1 - u^2)^n du, the rigid wheel's small-angle shape factor (only seeds the solve).
    shape = math.sqrt(math.pi) * math.gamma(n + 1.0) / (2.0 * math.gamma(n + 1.5))
    p[P_BEKKER] = width * k * math.sqrt(2.0 * radius) * shape
    return p


def pack_rule(nodes: int) -> np.ndarray:
    """The ``nodes``-point Gauss–Legendre rule on [-1, 1] as pairs: row 0 the positive abscissae
    ``xi`` (then 0), row 1 their weights (then the weight of the middle node, 0 for even ``nodes``)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    pairs = nodes // 2
    rule = np.zeros((2, pairs + 1))
    rule[0, :pairs] = x[nodes - pairs:]
    rule[1, :pairs] = w[nodes - pairs:]
    if nodes % 2:
        rule[1, pairs] = w[pairs]
    return rule


# --- compiled pieces ---------------------------------------------------------------------


@compiled
def _sign(value):
    """sgn(value) in {-1, 0, 1}."""
    if value > 0.0:
        return 1.0
    if value < 0.0:
        return -1.0
    return 0.0


@compiled
def _build_up_pair(a0, expm1_a0, exp_a0, y):
    """The shear build-up ``1 - exp(-(a0 ∓ y))`` as the pair (at +xi, at -xi), for an exponent
    ``a0 ∓ a1 xi`` linear in the node, ``0 <= y = a1 xi <= a0``: ``expm1(-a0 ± y) = expm1(-a0) +
    exp(-a0) expm1(±y)``, one ``expm1`` for both; node by node where ``expm1(y)`` could overflow."""
    if y <= SPLIT_LIMIT:
        em = math.expm1(y)
        return -(expm1_a0 + exp_a0 * em), -(expm1_a0 - exp_a0 * em / (1.0 + em))
    return -math.expm1(-(a0 - y)), -math.expm1(-(a0 + y))


@compiled
def _flat_half_angle(cos0, p):
    """theta1 from ``cos theta1 = cos theta0 + h1/R`` (0 while ``R(1 - cos theta0) <= h1``)."""
    return math.acos(min(1.0, max(-1.0, cos0 + p[P_FLAT_DEPTH] / p[P_RADIUS])))


@compiled
def _state(psi, p):
    """(theta0, theta1) of the solve variable psi: (psi, 0) up to theta_on; beyond,
    ``theta1 = psi - theta_on`` and ``cos theta0 = cos theta1 - h1/R``; theta0 = pi/2 from psi_max on."""
    onset = p[P_ONSET]
    if psi <= onset:
        return psi, 0.0
    psi_max = p[P_PSI_MAX]
    if psi >= psi_max:
        return MAX_ENTRY_ANGLE, psi_max - onset
    theta1 = psi - onset
    cos0 = math.cos(theta1) - p[P_FLAT_DEPTH] / p[P_RADIUS]
    return math.acos(min(max(cos0, 0.0), 1.0)), theta1


@compiled
def _evaluate(theta0, theta1, slip, sideslip, p, rule, forces):
    """(W, dW/dpsi, Fx, Fy, Mz, T) at (theta0, theta1) with the rule ``rule`` [N, N/rad, N, N, N m, N m]
    (Eqs. 2, 3, 6, 9 and the drive torque T); with ``forces`` False only W and its slope
    (Fx = Fy = Mz = T = 0).

    dW/dpsi by Leibniz's rule: ``R b ∫ dg/dtheta0`` while the tyre stays round (the integrand
    ``g = sigma cos theta + tau_x sin theta`` of Eq. 2 vanishes at theta0); on the flattened branch
    (``dtheta1/dpsi = 1``, ``dtheta0/dpsi = sin theta1 / sin theta0``)
    ``R b (∫ dg/dtheta0 sin theta1 / sin theta0 - g(theta1)) + 2 b R p_gr cos theta1``."""
    r, b, k, n = p[P_RADIUS], p[P_WIDTH], p[P_K], p[P_N]
    c, tan_phi, kx, ky = p[P_COHESION], p[P_TAN_PHI], p[P_KX], p[P_KY]
    h1, p_gr = p[P_FLAT_DEPTH], p[P_TYRE_PRESSURE]
    d1, d2_rho_g_half = p[P_D1], p[P_D2_RHO_G_HALF]
    janosi = p[P_JANOSI] != 0.0
    rb = r * b
    cos0, sin0 = math.cos(theta0), math.sin(theta0)
    half = 0.5 * (theta0 - theta1)
    cos_q, sin_q = math.cos(0.5 * half), math.sin(0.5 * half)
    sign_s = _sign(slip)
    dj = r * (1.0 - (1.0 - slip) * cos0) if janosi else r * slip  # dj/dtheta0 at fixed theta
    dsigma_linear = k * r * sin0  # dsigma/dtheta0 for n = 1
    # Exponents per radian of theta0 - theta: |j_x|/Kx (the paper's j) and |j_y|/Ky.
    rate_x = r * abs(slip) / kx
    ax = rate_x * half
    expm1_ax, exp_ax = math.expm1(-ax), math.exp(-ax)
    sign_a = bulldoze_sign = rate_y = ay = expm1_ay = exp_ay = 0.0
    if forces:
        sign_a = _sign(sideslip)
        bulldoze_sign = math.tanh(sideslip / p[P_BULLDOZING_SIDESLIP])  # sgn(alpha) of Eq. 6, regularised
        rate_y = r * (1.0 - abs(slip)) * abs(math.tan(sideslip)) / ky
        ay = rate_y * half
        expm1_ay, exp_ay = math.expm1(-ay), math.exp(-ay)
    pairs = rule.shape[1] - 1

    # Rigid arc [theta1, theta0]: nodes theta = theta0 - d, d = half (1 ∓ xi).
    load_sum = slope_sum = fx_sum = fy_sum = mz_sum = torque_sum = 0.0
    for i in range(pairs + 1):
        if i < pairs:
            xi, weight = rule[0, i], rule[1, i]
        else:
            xi, weight = 0.0, rule[1, pairs]  # odd rules: the node at x = 0
            if weight == 0.0:
                break
        cos_h, sin_h = math.cos(0.5 * half * xi), math.sin(0.5 * half * xi)
        bx_entry, bx_back = _build_up_pair(ax, expm1_ax, exp_ax, ax * xi)
        by_entry = by_back = 0.0
        if forces:
            by_entry, by_back = _build_up_pair(ay, expm1_ay, exp_ay, ay * xi)
        for side in range(1 if i == pairs else 2):
            entry = side == 0
            if entry:  # d/2 = half/2 - half xi/2
                sin_d2 = sin_q * cos_h - cos_q * sin_h
                cos_d2 = cos_q * cos_h + sin_q * sin_h
                d = half * (1.0 - xi)
            else:
                sin_d2 = sin_q * cos_h + cos_q * sin_h
                cos_d2 = cos_q * cos_h - sin_q * sin_h
                d = half * (1.0 + xi)
            sin_d = 2.0 * sin_d2 * cos_d2
            versine = 2.0 * sin_d2 * sin_d2  # 1 - cos d
            cos_d = 1.0 - versine
            ct = cos0 * cos_d + sin0 * sin_d
            st = sin0 * cos_d - cos0 * sin_d
            depth = max(r * (sin0 * sin_d - cos0 * versine), 0.0)  # R (cos theta - cos theta0)
            if n == 1.0:
                sigma = k * depth
                dsigma = dsigma_linear
            else:
                sigma = k * depth**n
                dsigma = n * sigma / depth * r * sin0 if depth > 0.0 else 0.0
            strength = c + sigma * tan_phi
            if janosi:
                j = r * (d - (1.0 - slip) * (sin0 * versine + cos0 * sin_d))  # sin theta0 - sin theta
                build_x = -math.expm1(-abs(j) / kx)
                sign_x = _sign(j)
            else:
                build_x = bx_entry if entry else bx_back
                sign_x = sign_s
            tau_x = sign_x * strength * build_x
            dtau_x = sign_x * tan_phi * dsigma * build_x + strength * (1.0 - build_x) * dj / kx
            load_sum += weight * (sigma * ct + tau_x * st)
            slope_sum += weight * (dsigma * ct + dtau_x * st)
            if forces:
                tau_y = sign_a * strength * (by_entry if entry else by_back)
                bulldozing = d1 * (c * depth + d2_rho_g_half * depth * depth)  # F_yb(h), Eq. 7
                fx_sum += weight * (-sigma * st + tau_x * ct)
                fy_sum += weight * (rb * tau_y + bulldoze_sign * bulldozing * (r - depth * ct))
                mz_sum += weight * tau_y * st
                torque_sum += weight * tau_x
    load = rb * half * load_sum
    slope = rb * half * slope_sum
    fx = rb * half * fx_sum
    fy_integral = half * fy_sum
    mz_integral = half * mz_sum
    torque = r * rb * half * torque_sum
    if theta1 > 0.0:
        cos1, sin1 = math.cos(theta1), math.sin(theta1)
        # g(theta1), where sigma = k h1^n = p_gr (pressure continuity at A).
        if janosi:
            j1 = r * ((theta0 - theta1) - (1.0 - slip) * (sin0 - sin1))
        else:
            j1 = r * slip * (theta0 - theta1)
        tau1 = _sign(j1) * (c + p_gr * tan_phi) * -math.expm1(-abs(j1) / kx)
        slope = slope * sin1 / sin0 - rb * (p_gr * cos1 + tau1 * sin1) + 2.0 * b * r * cos1 * p_gr
        load += 2.0 * b * r * sin1 * p_gr
        if forces:
            # Flattened part [-theta1, theta1]: theta = theta1 x, sigma = p_gr, depth h1,
            # theta0 - theta = theta0 - theta1 x.
            strength = c + p_gr * tan_phi
            bulldozing = d1 * (c * h1 + d2_rho_g_half * h1 * h1)
            ax, ay = rate_x * theta0, rate_y * theta0
            expm1_ax, exp_ax = math.expm1(-ax), math.exp(-ax)
            expm1_ay, exp_ay = math.expm1(-ay), math.exp(-ay)
            fx_flat = fy_flat = mz_flat = 0.0
            for i in range(pairs + 1):
                if i < pairs:
                    xi, weight = rule[0, i], rule[1, i]
                else:
                    xi, weight = 0.0, rule[1, pairs]
                    if weight == 0.0:
                        break
                ct, sin_x = math.cos(theta1 * xi), math.sin(theta1 * xi)
                bx_ahead, bx_behind = _build_up_pair(ax, expm1_ax, exp_ax, rate_x * theta1 * xi)
                by_ahead, by_behind = _build_up_pair(ay, expm1_ay, exp_ay, rate_y * theta1 * xi)
                for side in range(1 if i == pairs else 2):
                    ahead = side == 0
                    st = sin_x if ahead else -sin_x
                    if janosi:
                        theta = theta1 * xi if ahead else -theta1 * xi
                        j = r * ((theta0 - theta) - (1.0 - slip) * (sin0 - st))
                        tau_x = _sign(j) * strength * -math.expm1(-abs(j) / kx)
                    else:
                        tau_x = sign_s * strength * (bx_ahead if ahead else bx_behind)
                    tau_y = sign_a * strength * (by_ahead if ahead else by_behind)
                    fx_flat += weight * tau_x
                    fy_flat += weight * (rb * tau_y + bulldoze_sign * bulldozing * (r - h1 * ct))
                    mz_flat += weight * tau_y * st
            fx += rb * theta1 * fx_flat  # Eq. 3: the flat part in R dtheta, as printed
            torque += r * rb * theta1 * fx_flat  # the same shear integral, lever arm R
            fy_integral += theta1 * fy_flat
            mz_integral += theta1 * mz_flat
    return load, slope, fx, -fy_integral, -(r * r) * b * mz_integral, torque


@compiled
def vertical_load(theta0, slip, p, rule):
    """W(theta0, s) of Eq. 2 [N] for arrays ``theta0`` and ``slip`` of one shape (m,), theta1 from
    ``cos theta1 = cos theta0 + h1/R``."""
    out = np.empty(theta0.size)
    for i in range(theta0.size):
        t0 = theta0[i]
        out[i] = _evaluate(t0, _flat_half_angle(math.cos(t0), p), slip[i], 0.0, p, rule, False)[0]
    return out


@compiled
def _newton(load, slip, sideslip, p, rule, psi, tol, max_iter, forces, polish):
    """Safeguarded Newton iteration on W(psi) = load over psi in [0, psi_max].

    Returns (psi, carried, Fx, Fy, Mz, T, evaluated): the forces (only with ``forces``) of the
    last evaluation, at ``evaluated`` (which is psi but where ``max_iter`` ran out or ``polish``
    took a step); carried is False when psi_max was reached and cannot carry the load (a buried wheel). The
    bracket [lo, hi] keeps lo with W < load (W(0) = 0) and hi with W > load once found (at first
    hi = psi_max, unevaluated); a Newton step that leaves it, or a non-positive slope, goes to
    psi_max (while that is unevaluated) or bisects. Stops at ``|W - load| <= tol`` (with
    ``polish``, after one more Newton step, unchecked) or at a bracket narrower than 1e-15 rad."""
    psi_max = p[P_PSI_MAX]
    lo = 0.0
    hi = psi_max
    hi_evaluated = False
    fx = fy = mz = torque = 0.0
    evaluated = psi
    for _ in range(max_iter):
        theta0, theta1 = _state(psi, p)
        value, slope, fx, fy, mz, torque = _evaluate(theta0, theta1, slip, sideslip, p, rule, forces)
        evaluated = psi
        excess = value - load
        if excess < 0.0:
            if psi >= psi_max:
                return psi, False, fx, fy, mz, torque, evaluated
            lo = psi
        elif excess > 0.0:
            hi = psi
            hi_evaluated = True
        step = psi - excess / slope if slope > 0.0 else math.nan
        if abs(excess) <= tol:
            if polish and step > lo and step < hi:
                psi = step
            return psi, True, fx, fy, mz, torque, evaluated
        if hi - lo <= 1e-15:
            return psi, True, fx, fy, mz, torque, evaluated
        if not (step > lo and step < hi):
            step = hi if (not hi_evaluated and step >= hi) else 0.5 * (lo + hi)
        psi = step
    return psi, True, fx, fy, mz, torque, evaluated


@compiled
def _first_guess(load, p):
    """psi from small-angle approximations without shear: Bekker's rigid wheel while the tyre
    stays round, then a flat part carrying the rest at about 1.5 b p_gr per metre of x_A."""
    r, n = p[P_RADIUS], p[P_N]
    z = (load / p[P_BEKKER]) ** (2.0 / (2.0 * n + 1.0))
    theta0 = math.acos(max(1.0 - z / r, 0.0))
    onset = p[P_ONSET]
    if theta0 <= onset:
        return theta0
    load_onset = p[P_BEKKER] * p[P_FLAT_DEPTH] ** (n + 0.5)
    x_a = (load - load_onset) / (1.5 * p[P_WIDTH] * p[P_TYRE_PRESSURE])
    return min(onset + math.asin(min(max(x_a / r, 0.0), 1.0)), p[P_PSI_MAX])


@compiled
def _solve_wheel(load, slip, sideslip, p, rule, coarse, rtol, max_iter):
    """(theta0, theta1, sinkage, Fx, Fy, Mz, T, evaluated) of one wheel (sanitised scalars):
    ``evaluated`` the psi at which its forces were evaluated."""
    if not load > 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan  # off the ground
    psi = _first_guess(load, p)
    if coarse.shape[1] < rule.shape[1]:
        psi = _newton(load, slip, sideslip, p, coarse, psi, COARSE_RTOL * load, max_iter, False, True)[0]
    # Not carried (a buried wheel): psi = psi_max, theta0 = pi/2, and the forces are those there.
    psi, _, fx, fy, mz, torque, evaluated = _newton(load, slip, sideslip, p, rule, psi, rtol * load, max_iter, True, False)
    theta0, theta1 = _state(psi, p)
    rigid_sinkage = p[P_RADIUS] * (1.0 - math.cos(theta0))
    sinkage = min(p[P_FLAT_DEPTH], rigid_sinkage) if theta1 > 0.0 else rigid_sinkage
    return theta0, theta1, sinkage, fx, fy, mz, torque, evaluated


@compiled
def solve_wheels(load, slip, sideslip, parameters, which, rule, coarse, rtol, max_iter):
    """Contact solution of every wheel: array (7, m) with rows theta0, theta1, sinkage, Fx, Fy, Mz, T
    (the ``OUT_*`` indices) for inputs of shape (m,), wheel ``i`` on the soil of the parameter
    row ``parameters[which[i]]`` (``parameters`` (k, N_PARAMETERS): one row per model, so that
    the wheels of many models, e.g. a batch of filters each on its own soil, are one call),
    sanitised per wheel: a non-finite load is 0; slip NaN -> 0, clipped to [-1, 1]; sideslip
    NaN -> 0, clipped to ``±SIDESLIP_LIMIT``."""
    m = load.size
    out = np.empty((N_OUT, m))
    w_last = s_last = evaluated = math.nan
    row_last = -1
    for i in range(m):
        w = load[i] if math.isfinite(load[i]) else 0.0
        s = 0.0 if math.isnan(slip[i]) else min(max(slip[i], -1.0), 1.0)
        a = 0.0 if math.isnan(sideslip[i]) else min(max(sideslip[i], -SIDESLIP_LIMIT), SIDESLIP_LIMIT)
        row = which[i]
        p = parameters[row]
        if w > 0.0 and w == w_last and s == s_last and row == row_last:
            # Eq. 2 does not depend on the sideslip, so a wheel of the previous one's load, slip and
            # soil (the six of a point, in the paper's model) takes the same Newton iterates on psi:
            # only its forces differ, one evaluation at the psi the previous wheel's were taken at
            # (the same numbers as its own solve, with a sixth of its cost).
            theta0, theta1, sinkage = out[OUT_THETA0, i - 1], out[OUT_THETA1, i - 1], out[OUT_SINKAGE, i - 1]
            at0, at1 = _state(evaluated, p)
            _, _, fx, fy, mz, torque = _evaluate(at0, at1, s, a, p, rule, True)
        else:
            theta0, theta1, sinkage, fx, fy, mz, torque, evaluated = _solve_wheel(w, s, a, p, rule, coarse, rtol, max_iter)
            w_last, s_last, row_last = w, s, row
        out[OUT_THETA0, i] = theta0
        out[OUT_THETA1, i] = theta1
        out[OUT_SINKAGE, i] = sinkage
        out[OUT_FX, i] = fx
        out[OUT_FY, i] = fy
        out[OUT_MZ, i] = mz
        out[OUT_TORQUE, i] = torque
    return out
