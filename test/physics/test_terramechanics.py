"""The wheel–soil contact model (paper Eqs. 1–9, METHOD §1), checked against physics it must obey
and against the slow adaptive-quadrature reference of :mod:`rover_slip_loc.physics.terramechanics_reference`.

Loads are in N, slips dimensionless, sideslips in rad (degrees only where the name says so).
"""
from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy.special import gamma

from rover_slip_loc.physics.config import Soil, load_rover, load_soils
from rover_slip_loc.physics.terramechanics import ContactModel, ContactOptions, ContactSolution
from rover_slip_loc.physics.terramechanics_reference import reference_solve, reference_vertical_load

ROVER = load_rover()
SOILS = load_soils()
PAPER_SOILS = ("cloddy", "mixed", "drift")  # Table 2; all have n = 1
STATIC_LOAD = ROVER.static_wheel_load()  # m g / n_w = 191.7 N
FIELDS = ("theta0", "theta1", "sinkage", "fx", "fy", "mz", "torque")
OPTION_SETS = {
    "paper": ContactOptions(),
    "janosi": ContactOptions(shear_displacement="janosi"),
    "rigid": ContactOptions(rigid=True),
}


def contact(soil: Soil | str, options: ContactOptions | None = None, *, tyre_pressure: float | None = None) -> ContactModel:
    """A fresh contact model of the rover's wheel on ``soil``."""
    soil = SOILS[soil] if isinstance(soil, str) else soil
    pressure = ROVER.tyre_pressure if tyre_pressure is None else tyre_pressure
    return ContactModel(soil, ROVER.wheel_radius, ROVER.wheel_width, pressure, ROVER.gravity, options)


def soil_with_exponent(n: float) -> Soil:
    """Drift soil with sinkage exponent ``n``, kphi rescaled so the pressure at 5 cm is unchanged."""
    drift = SOILS["drift"]
    return dataclasses.replace(drift, name=f"drift-n{n}", n=n, kphi=drift.kphi * 0.05 ** (1.0 - n))


def grid(*axes) -> tuple[np.ndarray, ...]:
    """Cartesian product of the axes, as one flat array per axis."""
    return tuple(np.array(column, dtype=float) for column in zip(*itertools.product(*axes)))


def all_finite(solution: ContactSolution) -> bool:
    return all(np.all(np.isfinite(getattr(solution, field))) for field in FIELDS)


# --- the model's constants -------------------------------------------------------------------


def test_pressure_constant_and_flat_depth_of_table_2():
    """Eq. 1 worked by hand for Table 2's soils (kc = 1400, kphi = 820 000, n = 1) on the
    0.12 m wide wheel: k = 1400/0.12 + 820 000 = 831 666.7 N/m^3, and the flattened tyre's depth,
    where the soil pressure reaches p_gr = 14.6 kPa, h1 = 14 600 / 831 666.7 = 17.555 mm."""
    for name in PAPER_SOILS:
        model = contact(name)
        assert model.k == pytest.approx(831_666.67, rel=1e-8)
        assert model.flat_depth == pytest.approx(0.0175551, rel=1e-5)
    # Any exponent: pressure continuity at A, k h1^n = p_gr; the rigid wheel never flattens.
    for n in (0.7, 1.4):
        model = contact(soil_with_exponent(n))
        assert model.k * model.flat_depth**n == pytest.approx(ROVER.tyre_pressure, rel=1e-13)
    assert math.isinf(contact("drift", OPTION_SETS["rigid"]).flat_depth)


@pytest.mark.parametrize("name", sorted(SOILS))
def test_bulldozing_coefficients_are_rankines_passive_ones(name):
    """Eq. 7's D1 = cot Xc + tan(Xc + phi), D2 = cot Xc + cot^2 Xc / cot phi with Xc = 45 deg - phi/2
    are, since tan(45 deg + phi/2) = sqrt(Kp), Rankine's passive earth pressure coefficient
    Kp = (1 + sin phi)/(1 - sin phi) in disguise: D1 = 2 sqrt(Kp), D2 = sqrt(Kp) + Kp tan phi."""
    phi = SOILS[name].phi
    passive = (1.0 + math.sin(phi)) / (1.0 - math.sin(phi))
    model = contact(name)
    assert model.d1 == pytest.approx(2.0 * math.sqrt(passive), rel=1e-13)
    assert model.d2 == pytest.approx(math.sqrt(passive) + passive * math.tan(phi), rel=1e-13)
    # Frictionless limit: Kp = 1, so D1 = 2 and D2 = 1.
    frictionless = contact(dataclasses.replace(SOILS[name], phi=1e-12))
    assert (frictionless.d1, frictionless.d2) == (pytest.approx(2.0, rel=1e-11), pytest.approx(1.0, rel=1e-11))


# --- checks that follow from the physics (METHOD §1) ------------------------------------------


@pytest.mark.parametrize("soil", [*(SOILS[name] for name in PAPER_SOILS), soil_with_exponent(0.7), soil_with_exponent(1.4)], ids=lambda s: s.name)
def test_zero_slip_drawbar_pull_is_minus_the_compaction_work(soil):
    """At s = 0, alpha = 0 (paper shear: no shear stress at all), Fx = -R b ∫ sigma sin(theta):
    with dh = -R sin(theta) dtheta this is -b ∫[0, h1] k h^n dh = -b k h1^(n+1)/(n+1), whatever
    theta0 is. For n = 1 the integrand is smooth and 16 nodes are exact to rounding; for n != 1,
    h^n is not smooth at theta0 and fixed nodes are good to ~1e-5 (the reference to rounding)."""
    model = contact(soil)
    solution = model.solve(STATIC_LOAD, 0.0, 0.0)
    assert solution.theta1[0] > 0.0, "the tyre must deform for this check"
    h1 = model.flat_depth
    assert solution.sinkage[0] == pytest.approx(h1, rel=1e-12)
    compaction_work = ROVER.wheel_width * model.k * h1 ** (soil.n + 1.0) / (soil.n + 1.0)
    quadrature_tolerance = 1e-9 if soil.n == 1.0 else 1e-4
    assert solution.fx[0] == pytest.approx(-compaction_work, rel=quadrature_tolerance)
    assert reference_solve(model, STATIC_LOAD, 0.0, 0.0).fx[0] == pytest.approx(-compaction_work, rel=1e-9)
    # The same on a rigid wheel, whose depth is its sinkage z = R(1 - cos theta0).
    rigid_model = contact(soil, OPTION_SETS["rigid"])
    for rigid in (rigid_model.solve(STATIC_LOAD, 0.0, 0.0), reference_solve(rigid_model, STATIC_LOAD, 0.0, 0.0)):
        z = rigid.sinkage[0]
        assert rigid.theta1[0] == 0.0
        assert rigid.fx[0] == pytest.approx(-ROVER.wheel_width * model.k * z ** (soil.n + 1.0) / (soil.n + 1.0), rel=quadrature_tolerance)


def bekker_sinkage(load: np.ndarray, model: ContactModel) -> np.ndarray:
    """z = (3 W / ((3 - n) b k sqrt(2R)))^(2/(2n+1)) [m], Bekker's rigid-wheel sinkage."""
    n = model.soil.n
    return (3.0 * load / ((3.0 - n) * model.width * model.k * math.sqrt(2.0 * model.radius))) ** (2.0 / (2.0 * n + 1.0))


@pytest.mark.parametrize("name", ["drift", "cloddy", "hard"])
def test_rigid_wheel_at_zero_slip_sinks_as_bekker_predicts(name):
    """Bekker's formula replaces the rim by a parabola (small angles). For n = 1 the exact
    Eq. 2 is W = k b R^2 (theta0/2 - sin(2 theta0)/4) = k b R^2 theta0^3/3 (1 - theta0^2/5 + ...),
    while Bekker's W at the same z = R(1 - cos theta0) is k b R^2 theta0^3/3 (1 - theta0^2/8 + ...);
    solving for z gives (z - z_Bekker)/z_Bekker = z/(10 R) + O((z/R)^2). So the relative error
    must be about z/(10R): we allow [0.09, 0.12] z/R where z/R < 0.1, and it must shrink with the load."""
    model = contact(name, OPTION_SETS["rigid"])
    loads = np.array([100.0, 30.0, 10.0, 3.0, 1.0, 0.3, 0.1])
    z = model.solve(loads, 0.0, 0.0).sinkage
    relative_error = (z - bekker_sinkage(loads, model)) / bekker_sinkage(loads, model)
    depth_ratio = z / model.radius
    small = depth_ratio < 0.1
    assert small.sum() >= 4
    assert np.all(relative_error[small] >= 0.09 * depth_ratio[small])
    assert np.all(relative_error[small] <= 0.12 * depth_ratio[small])
    assert np.all(np.diff(relative_error) < 0.0), "the error must shrink as the load decreases"
    assert relative_error[-1] < 2e-3


@pytest.mark.parametrize("n", [0.7, 1.4])
def test_rigid_wheel_small_angle_limit_for_any_exponent(n):
    """For n != 1 Bekker's (3 - n)/3 is itself an approximation of ∫[0,1](1 - u^2)^n du =
    sqrt(pi) Gamma(n+1) / (2 Gamma(n+3/2)) (exact at n = 0 and 1 only); with the exact constant,
    z = (W / (b k sqrt(2R) I_n))^(2/(2n+1)) is the model's small-sinkage limit: the error
    vanishes as the load does."""
    soil = soil_with_exponent(n)
    model = contact(soil, OPTION_SETS["rigid"])
    shape_integral = math.sqrt(math.pi) * gamma(n + 1.0) / (2.0 * gamma(n + 1.5))
    loads = np.array([10.0, 1.0, 0.1, 0.01])
    z = model.solve(loads, 0.0, 0.0).sinkage
    limit = (loads / (model.width * model.k * math.sqrt(2.0 * model.radius) * shape_integral)) ** (2.0 / (2.0 * n + 1.0))
    relative_error = np.abs(z - limit) / limit
    assert np.all(np.diff(relative_error) < 0.0)
    assert relative_error[-1] < 1e-3
    assert np.all(relative_error <= 0.2 * z / model.radius + 5e-5)  # O(z/R), plus the 16-node quadrature's ~1e-5


@pytest.mark.parametrize("name", ["drift", "hard"])
def test_very_stiff_tyre_falls_back_to_the_rigid_wheel(name):
    """p_gr -> infinity: h1 -> 0 cannot be reached before theta0 does, theta1 = 0 (METHOD §1)."""
    loads, slips, sideslips = grid([1.0, 10.0, STATIC_LOAD], [-0.5, 0.0, 0.3], np.radians([0.0, 7.0]))
    stiff = contact(name, tyre_pressure=1e15).solve(loads, slips, sideslips)
    rigid = contact(name, OPTION_SETS["rigid"]).solve(loads, slips, sideslips)
    assert np.all(stiff.theta1 == 0.0)
    for field in FIELDS:
        np.testing.assert_allclose(getattr(stiff, field), getattr(rigid, field), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", sorted(SOILS))
def test_drawbar_pull_grows_monotonically_with_slip(name, options):
    slips = np.linspace(-1.0, 1.0, 201)
    model = contact(name, options)
    for load in (10.0, STATIC_LOAD, 350.0):
        fx = model.solve(load, slips, math.radians(3.0)).fx
        assert np.all(np.diff(fx) > 0.0), f"Fx not increasing at load {load} N"
    # Driving pulls forward, braking holds back, at the static load.
    fx = contact(name, options).solve(STATIC_LOAD, [-0.5, 0.5], 0.0).fx
    assert fx[0] < 0.0 < fx[1]


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", sorted(SOILS))
def test_lateral_force_and_aligning_moment_are_odd_in_sideslip(name, options):
    loads, slips, sideslips = grid([5.0, STATIC_LOAD, 350.0], [-0.7, -0.05, 0.0, 0.1, 0.6, 1.0], np.radians([1e-4, 0.3, 2.0, 10.0, 40.0, 85.0]))
    plus = contact(name, options).solve(loads, slips, sideslips)
    minus = contact(name, options).solve(loads, slips, -sideslips)
    scale = np.max(np.abs(plus.fy))
    np.testing.assert_allclose(minus.fy, -plus.fy, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(minus.mz, -plus.mz, rtol=1e-12, atol=1e-12 * scale * ROVER.wheel_radius)
    # Sideslip changes neither the entry angle nor the drawbar pull (Eqs. 2, 3 have no tau_y).
    np.testing.assert_array_equal(minus.theta0, plus.theta0)
    np.testing.assert_array_equal(minus.fx, plus.fx)
    # The lateral force resists the sideslip.
    assert np.all(plus.fy < 0.0)
    zero = contact(name, options).solve(loads, slips, 0.0)
    assert np.all(zero.fy == 0.0) and np.all(zero.mz == 0.0)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", sorted(SOILS))
def test_vertical_balance_of_eq_2_holds(name, options):
    """The solved theta0 carries the load: W(theta0) == load to 1e-6, evaluated by the model's
    own quadrature and by the independent adaptive one (so theta0 itself is right)."""
    model = contact(name, options)
    loads, slips, sideslips = grid([0.5, 20.0, STATIC_LOAD, 320.0], [-1.0, -0.4, -1e-3, 0.0, 0.02, 0.3, 1.0], np.radians([0.0, 6.0]))
    solution = model.solve(loads, slips, sideslips)
    assert np.all(solution.theta0 < 0.5 * math.pi), "none of these loads buries the wheel"
    np.testing.assert_allclose(model.vertical_load(solution.theta0, slips), loads, rtol=1e-6)
    independent = [reference_vertical_load(model, t0, s) for t0, s in zip(solution.theta0, slips)]
    np.testing.assert_allclose(independent, loads, rtol=1e-6)


# --- agreement with the adaptive reference ----------------------------------------------------

AGREEMENT_TOLERANCE = 1e-3  # 0.1 %, relative, per component
ZERO_FLOOR = 1e-9  # N (N m for Mz, T): components that vanish (Fy, Mz at alpha = 0, T at s = 0) must vanish in both


def assert_agrees_with_reference(model: ContactModel, loads, slips, sideslips, *, geometry_rtol: float = 1e-6) -> None:
    """Forces, moment and drive torque to AGREEMENT_TOLERANCE; theta0, theta1 and sinkage to ``geometry_rtol``."""
    fast = model.solve(loads, slips, sideslips)
    reference = reference_solve(model, loads, slips, sideslips)
    np.testing.assert_allclose(fast.theta0, reference.theta0, rtol=geometry_rtol, atol=1e-12)
    np.testing.assert_allclose(fast.theta1, reference.theta1, rtol=geometry_rtol, atol=1e-9)
    np.testing.assert_allclose(fast.sinkage, reference.sinkage, rtol=geometry_rtol, atol=1e-12)
    for field in ("fx", "fy", "mz", "torque"):
        np.testing.assert_allclose(getattr(fast, field), getattr(reference, field), rtol=AGREEMENT_TOLERANCE, atol=ZERO_FLOOR, err_msg=field)


SLIP_AXIS = [-1.0, -0.9, -0.3, -0.02, 0.0, 1e-4, 0.02, 0.1, 0.3, 0.7, 1.0]
SIDESLIP_AXIS = np.radians([-30.0, -5.0, -0.2, 0.0, 0.2, 3.0, 10.0, 45.0, 80.0])
LOAD_AXIS = [1.0, 10.0, STATIC_LOAD, 400.0]  # 400 N: twice the static load, still carried


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", PAPER_SOILS)
def test_fast_quadrature_agrees_with_adaptive_reference(name, options):
    """16 Gauss–Legendre nodes per segment reproduce adaptive quadrature to 0.1 % on Table 2's
    soils over slip [-1, 1], sideslip to 80 deg, loads 1–400 N, for every option (Fx, Fy, Mz and
    the drive torque T)."""
    assert_agrees_with_reference(contact(name, options), *grid(LOAD_AXIS, SLIP_AXIS, SIDESLIP_AXIS))


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("n", [0.6, 1.3])
def test_fast_quadrature_agrees_for_non_integer_sinkage_exponent(n, options):
    """h^n with n < 1 has an unbounded derivative at theta0, the slowest case for fixed nodes:
    Eq. 2's integral, hence theta0, is then good to ~1e-5 only (1e-4 allowed), forces still to 0.1 %."""
    model = contact(soil_with_exponent(n), options)
    assert_agrees_with_reference(model, *grid([1e-3, 1.0, STATIC_LOAD], [-0.9, 0.0, 0.05, 0.5], np.radians([0.0, 4.0, 45.0])), geometry_rtol=1e-4)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
def test_hard_soil_converges_to_the_reference_with_more_nodes(options):
    """The 'hard' test soil has Kx = Ky = 0.5 mm: the shear stress builds up in a layer of
    ~K/(R |s|) or ~K/(R tan alpha) rad at theta0, too thin for 16 nodes over a contact of
    ~0.8 rad (the Janosi displacement also changes sign inside the contact). With 200 nodes the
    fixed quadrature converges to the reference there too."""
    model = contact("hard", dataclasses.replace(options, nodes=200))
    assert_agrees_with_reference(model, *grid([1.0, STATIC_LOAD, 400.0], SLIP_AXIS, SIDESLIP_AXIS))


def test_solution_does_not_depend_on_earlier_calls():
    """solve keeps no state between calls: the stiff integrator needs a function of its inputs."""
    loads, slips, sideslips = grid([3.0, STATIC_LOAD, 380.0], [-0.8, 0.0, 0.05, 0.9], np.radians([0.0, 20.0]))
    warm = contact("drift")
    warm.solve(loads * 0.7, slips[::-1], sideslips)
    warm.solve(loads, np.clip(slips + 0.01, -1.0, 1.0), sideslips)
    again = warm.solve(loads, slips, sideslips)
    fresh = contact("drift").solve(loads, slips, sideslips)
    for field in FIELDS:
        np.testing.assert_allclose(getattr(again, field), getattr(fresh, field), rtol=1e-9, atol=1e-12)


# --- bulldozing regularisation ----------------------------------------------------------------


@pytest.mark.parametrize("name", PAPER_SOILS)
def test_bulldozing_is_continuous_through_zero_sideslip(name):
    """A bare sgn(alpha) would make Fy jump by the whole bulldozing force at alpha = 0;
    tanh(alpha / 0.5 deg) makes Fy Lipschitz there: |Fy(eps)| <= C eps, Fy(-eps) = -Fy(eps)."""
    model = contact(name)
    eps = np.array([1e-3, 1e-4, 1e-5, 1e-6, 1e-9])
    fy_plus = model.solve(STATIC_LOAD, 0.1, eps).fy
    fy_minus = model.solve(STATIC_LOAD, 0.1, -eps).fy
    np.testing.assert_allclose(fy_minus, -fy_plus, rtol=1e-12)
    slope = np.abs(fy_plus) / eps
    assert np.all(slope <= 1.01 * slope[-1]) and np.all(slope >= 0.5 * slope[-1]), "Fy(alpha) must be ~ linear near 0"
    # The jump a bare sign would give: the bulldozing part of Fy well away from zero sideslip.
    # (A regularisation width of 1e6 rad scales the bulldozing term by tanh(alpha/1e6) ~ 1e-7: off.)
    without_bulldozing = contact(name, ContactOptions(bulldozing_sideslip_rad=1e6))
    jump = abs(model.solve(STATIC_LOAD, 0.1, math.radians(5.0)).fy[0]) - abs(without_bulldozing.solve(STATIC_LOAD, 0.1, math.radians(5.0)).fy[0])
    assert jump > 1.0  # N: bulldozing matters ...
    assert abs(fy_plus[3]) < 1e-3 * jump  # ... yet at 1e-6 rad Fy is practically 0: no jump


@pytest.mark.parametrize("name", PAPER_SOILS)
def test_bulldozing_regularisation_width_matters_only_near_zero(name):
    default_width = ContactOptions().bulldozing_sideslip_rad  # 0.5 deg
    wide = contact(name)
    narrow = contact(name, ContactOptions(bulldozing_sideslip_rad=0.1 * default_width))
    far = np.radians([-60.0, -10.0, 5.0, 10.0, 30.0, 80.0])  # >= 10 widths from 0: tanh within 4e-9 of 1
    np.testing.assert_allclose(narrow.solve(STATIC_LOAD, 0.2, far).fy, wide.solve(STATIC_LOAD, 0.2, far).fy, rtol=1e-7)
    near = np.array([0.5, 1.0]) * default_width
    fy_wide, fy_narrow = wide.solve(STATIC_LOAD, 0.2, near).fy, narrow.solve(STATIC_LOAD, 0.2, near).fy
    assert np.all(np.abs(fy_narrow - fy_wide) > 0.05 * np.abs(fy_narrow))
    assert np.all(np.abs(fy_narrow) > np.abs(fy_wide))  # the narrower, the closer to the full sgn()
    np.testing.assert_array_equal(narrow.solve(STATIC_LOAD, 0.2, 0.0).fy, 0.0)


# --- robustness -------------------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")
EXTREME_LOADS = [0.0, -5.0, 1e-12, 1.0, STATIC_LOAD, 1e6, NAN, INF, -INF]
EXTREME_SLIPS = [-1.0, -1e-12, 0.0, 1e-12, 1.0, -2.0, 3.0, NAN, INF, -INF]
EXTREME_SIDESLIPS = [math.radians(89.9), -math.radians(89.9), 0.0, 1e-12, -1e-12, 0.5 * math.pi, -0.5 * math.pi, 3.0, NAN, INF, -INF]


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", sorted(SOILS))
def test_any_input_gives_a_finite_solution_without_floating_point_errors(name, options):
    loads, slips, sideslips = grid(EXTREME_LOADS, EXTREME_SLIPS, EXTREME_SIDESLIPS)
    with np.errstate(invalid="raise", divide="raise", over="raise"):
        fast = contact(name, options).solve(loads, slips, sideslips)
    assert all_finite(fast)
    assert np.all((fast.theta0 >= 0.0) & (fast.theta0 <= 0.5 * math.pi))
    assert np.all((fast.theta1 >= 0.0) & (fast.theta1 <= fast.theta0))
    # Scalars broadcast too, and a single wheel gives shape (1,).
    single = contact(name, options).solve(NAN, INF, -INF)
    assert single.fx.shape == (1,) and all_finite(single)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
def test_reference_is_finite_and_agrees_on_extreme_inputs(options):
    loads, slips, sideslips = grid(EXTREME_LOADS, EXTREME_SLIPS, EXTREME_SIDESLIPS)
    model = contact("drift", options)
    reference = reference_solve(model, loads, slips, sideslips)
    fast = model.solve(loads, slips, sideslips)
    assert all_finite(reference)
    np.testing.assert_allclose(fast.theta0, reference.theta0, rtol=1e-6, atol=1e-9)


def test_no_load_means_no_contact_and_an_overload_buries_the_wheel():
    model = contact("drift")
    off = model.solve([0.0, -10.0, NAN], 0.3, 0.1)
    np.testing.assert_array_equal(off.theta0, 0.0)
    for field in ("sinkage", "fx", "fy", "mz"):
        np.testing.assert_array_equal(getattr(off, field), 0.0)
    buried = model.solve(1e6, 0.3, 0.1)
    assert buried.theta0[0] == pytest.approx(0.5 * math.pi)
    assert model.vertical_load(buried.theta0, np.array([0.3]))[0] < 1e6  # the soil cannot carry it


# --- options: shear displacement, rigid wheel -------------------------------------------------


@pytest.mark.parametrize("name", PAPER_SOILS)
def test_janosi_and_paper_shear_agree_at_small_angles_and_differ_at_large(name):
    """j_janosi - j_paper = R (1 - s)[(theta0 - theta) - (sin theta0 - sin theta)] ~ R (1 - s) theta0^3 / 6:
    relative to j_paper ~ R s theta0 it is O(theta0^2), so the two agree on a lightly loaded wheel
    (small theta0) and part on a heavily loaded one."""
    slips = np.array([0.1, 0.3, 0.6])
    loads = np.array([0.01, 0.1, 1.0, 10.0, STATIC_LOAD, 350.0])
    paper = contact(name, OPTION_SETS["paper"])
    janosi = contact(name, OPTION_SETS["janosi"])
    # Compared as drawbar-pull coefficients Fx/W (Fx itself crosses 0 at small slip).
    differences = np.array([np.max(np.abs(janosi.solve(load, slips, 0.1).fx - paper.solve(load, slips, 0.1).fx)) / load for load in loads])
    theta0 = paper.solve(loads, 0.3, 0.0).theta0
    assert np.all(np.diff(differences) > 0.0), "the difference must grow with the load (with theta0)"
    assert differences[0] < 1e-3 and theta0[0] < 0.03
    assert differences[-1] > 0.05 and theta0[-1] > 0.8


@pytest.mark.parametrize("name", PAPER_SOILS)
def test_rigid_wheel_has_no_flat_part_and_sinks_deeper(name):
    loads, slips, sideslips = grid([1.0, 30.0, STATIC_LOAD, 350.0], [-0.5, 0.0, 0.2, 1.0], np.radians([0.0, 10.0]))
    rigid = contact(name, OPTION_SETS["rigid"]).solve(loads, slips, sideslips)
    compliant = contact(name).solve(loads, slips, sideslips)
    np.testing.assert_array_equal(rigid.theta1, 0.0)
    np.testing.assert_allclose(rigid.sinkage, ROVER.wheel_radius * (1.0 - np.cos(rigid.theta0)), rtol=1e-12)
    flattened = compliant.theta1 > 0.0
    assert flattened.any() and not flattened.all()
    # Where the tyre flattens, its lowest point sits at h1 and the rigid wheel sinks deeper.
    np.testing.assert_allclose(compliant.sinkage[flattened], contact(name).flat_depth, rtol=1e-12)
    assert np.all(rigid.sinkage[flattened] > compliant.sinkage[flattened])
    # Where it does not (light loads: R(1 - cos theta0) <= h1), it *is* the rigid wheel.
    round_ = ~flattened
    for field in FIELDS:
        np.testing.assert_allclose(getattr(compliant, field)[round_], getattr(rigid, field)[round_], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
def test_wheels_sharing_load_slip_and_soil_are_each_wheel_solved_alone(options):
    """The kernel solves Eq. 2 once for consecutive wheels of one load, slip and soil (Eq. 2 does
    not depend on the sideslip) and evaluates each one's forces there: bit for bit each wheel's
    own solve, whatever its sideslip, on either side of the tyre's flattening and buried."""
    model = contact("drift", options)
    for load in (5.0, 190.0, 1500.0, 1e6):  # round, flattened, deep, not carried
        sideslips = np.radians([0.0, 3.0, -7.0, 0.4, 12.0, -0.01])
        together = model.solve(np.full(6, load), np.full(6, 0.2), sideslips)
        for k, alpha in enumerate(sideslips):
            alone = model.solve(load, 0.2, alpha)
            for name in ("theta0", "theta1", "sinkage", "fx", "fy", "mz", "torque"):
                assert getattr(together, name)[k] == getattr(alone, name)[0], (load, k, name)
