"""The wheel's drive torque ``ContactSolution.torque`` (T = R² b ∫ tau_x dθ, METHOD §1; see
:mod:`rover_slip_loc.physics.terramechanics_kernel`), checked against physics it must obey: the
power balance of a driven wheel, the sign and monotony that tau_x's sgn(s) gives it, and the
similarity of wheels of other sizes. Agreement with the adaptive reference over the grids of
slip, sideslip, load, soil and option is in test_terramechanics.py (``torque`` is one of the
fields compared there).

Loads in N, slips dimensionless, sideslips in rad, torques in N m.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover, load_soils
from rover_slip_loc.physics.rover_model import PER_WHEEL, RoverModel
from rover_slip_loc.physics.terramechanics import ContactModel, ContactOptions
from rover_slip_loc.physics.terramechanics_reference import ReferenceWheel, integrate, reference_solve

ROVER = load_rover()
SOILS = load_soils()
STATIC_LOAD = ROVER.static_wheel_load()  # m g / n_w = 191.7 N
OPTION_SETS = {
    "paper": ContactOptions(),
    "janosi": ContactOptions(shear_displacement="janosi"),
    "rigid": ContactOptions(rigid=True),
}
LOADS = [1.0, 20.0, STATIC_LOAD, 400.0]
SIDESLIPS = np.radians([0.0, 3.0, -12.0])


def contact(name: str, options: ContactOptions | None = None) -> ContactModel:
    return ContactModel(SOILS[name], ROVER.wheel_radius, ROVER.wheel_width, ROVER.tyre_pressure, ROVER.gravity, options)


def speed_ratio(slip: float) -> float:
    """V / (R Omega) that the slip of Eq. 5 stands for: ``1 - s`` when driving (s >= 0), ``1/(1 + s)``
    when braking (s < 0, ``s = (R Omega - V)/V``)."""
    return 1.0 - slip if slip >= 0.0 else 1.0 / (1.0 + slip)


def dissipated(model: ContactModel, slip: float, theta0: float, theta1: float) -> float:
    """R² b [kappa ∫arc σ sin θ dθ + ∫arc τx (1 - kappa cos θ) dθ + (1 - kappa) ∫flat τx dθ] [N m],
    kappa = V/(R Omega): the power the wheel dissipates per unit wheel rate (compaction, then the
    shear stress times the rim's slip velocity ``R Omega - V cos θ``, which on the flat part,
    integrated in R dθ as Eq. 3's shear term, is ``R Omega - V``). By scipy's adaptive quadrature
    of the reference's stresses (Eqs. 1, 4), independently of both the kernel's T and Fx."""
    wheel = ReferenceWheel(model, slip, 0.0)
    kappa = speed_ratio(slip)

    def arc(theta: float) -> float:
        sigma = wheel.arc_pressure(theta, theta0)
        return kappa * sigma * math.sin(theta) + wheel.shear_x(theta, theta0, sigma) * (1.0 - kappa * math.cos(theta))

    flat = integrate(lambda theta: wheel.shear_x(theta, theta0, model.tyre_pressure), -theta1, theta1)
    return model.radius**2 * model.width * (integrate(arc, theta1, theta0) + (1.0 - kappa) * flat)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", ["cloddy", "mixed", "drift"])
def test_motor_power_is_drawbar_power_plus_dissipation(name, options):
    """Power balance of a wheel turning at Omega whose centre moves at V (steady rotation):

        T Omega - Fx V = Omega R² b [kappa ∫arc σ sin θ + ∫arc τx (1 - kappa cos θ) + (1 - kappa) ∫flat τx] ,

    kappa = V/(R Omega) from the slip's definition (Eq. 5): ``1 - s`` driving, ``1/(1 + s)``
    braking. The motor's power T Omega covers the drawbar power Fx V, the compaction power
    (V times the arc's ∫ σ sin θ of Eq. 3) and the shear stress's work on the rim's slip velocity.
    It follows from T = R² b ∫ τx and Eq. 3 term by term, so it holds as an identity for any
    slip and shear displacement; for driving every term on the right is >= 0 (τx >= 0 with the
    paper's j, and 1 - (1 - s) cos θ >= 0), hence T Omega >= Fx V, tested on a finer grid below.

    V here is the speed the slip is taken against: the wheel centre's own speed along its
    heading in the per_wheel vehicle model, the rover's speed in the paper model (there the
    per-wheel balance holds with V, not with each wheel's v_long in a turn).

    Checked on the fast solution and on the adaptive reference's. The reference holds it to
    quadrature tolerance (1e-8); the kernel's 16 fixed nodes to 1e-8 too where tau_x is smooth, but
    only to ~1e-5 with the Janosi displacement when braking (j changes sign inside the contact,
    and tau_x jumps with sgn(j)), so 1e-4 there."""
    model = contact(name, options)
    for slip in (-0.6, -0.1, 0.0, 0.03, 0.2, 0.7, 1.0):
        kappa = speed_ratio(slip)
        fast_rtol = 1e-4 if options.shear_displacement == "janosi" and slip < 0.0 else 1e-8
        for solution, rtol in ((model.solve(LOADS, slip, math.radians(4.0)), fast_rtol),
                               (reference_solve(model, LOADS, slip, math.radians(4.0)), 1e-8)):
            for i, load in enumerate(LOADS):
                balance = solution.torque[i] - kappa * model.radius * solution.fx[i]  # (T Omega - Fx V) / Omega
                expected = dissipated(model, slip, float(solution.theta0[i]), float(solution.theta1[i]))
                scale = abs(solution.torque[i]) + model.radius * abs(solution.fx[i])
                assert balance == pytest.approx(expected, rel=rtol, abs=1e-10 * scale + 1e-12), (slip, load)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", sorted(SOILS))
def test_driving_motor_power_covers_the_drawbar_power(name, options):
    """For driving (0 <= s <= 1, V = R Omega (1 - s)): T Omega >= Fx V, i.e. T >= (1 - s) R Fx,
    strictly once the wheel sinks (compaction costs power even at s = 0)."""
    model = contact(name, options)
    slips = np.linspace(0.0, 1.0, 41)
    for load in LOADS:
        for sideslip in SIDESLIPS:
            solution = model.solve(load, slips, sideslip)
            excess = solution.torque - (1.0 - slips) * model.radius * solution.fx
            assert np.all(excess > 0.0), (load, sideslip, slips[excess <= 0.0])


def test_each_wheel_of_a_turning_per_wheel_rover_draws_more_power_than_it_delivers():
    """The same inequality in the rover model (per_wheel: each wheel's slip against its own
    centre's speed v_long): in a steady left turn with every wheel driven 15 % faster than its
    centre moves, T_i omega_i >= Fx_i v_long_i on each wheel, with T_i > 0."""
    model = RoverModel(ROVER, SOILS["drift"], vehicle_model=PER_WHEEL)
    u, v, r = 0.011, -0.0004, 0.004
    delta = np.radians([12.0, 9.0, 0.0, 0.0, -8.0, -6.0])
    loads = np.full(6, STATIC_LOAD)
    v_long = model.wheel_state(u, v, r, np.ones(6), delta, loads).v_long
    omega = 1.15 * v_long / ROVER.wheel_radius
    wheels = model.wheel_state(u, v, r, omega, delta, loads)
    np.testing.assert_allclose(wheels.slip, 1.0 - 1.0 / 1.15, rtol=1e-6)
    assert np.all(wheels.contact.torque > 0.0)
    assert np.all(wheels.contact.torque * omega > wheels.contact.fx * wheels.v_long)


@pytest.mark.parametrize("options", [OPTION_SETS["paper"], OPTION_SETS["rigid"]], ids=["paper", "rigid"])
@pytest.mark.parametrize("name", sorted(SOILS))
def test_no_slip_no_torque_and_the_torque_has_the_sign_of_the_slip(name, options):
    """With the paper's j = R |s| (θ0 - θ), tau_x carries sgn(s): T = 0 exactly at s = 0 (whatever
    the load and sideslip), T > 0 driving, T < 0 braking."""
    model = contact(name, options)
    for load in LOADS:
        zero = model.solve(load, 0.0, SIDESLIPS)
        np.testing.assert_array_equal(zero.torque, 0.0)
        signed = model.solve(load, [-1.0, -0.3, -1e-4, 1e-4, 0.3, 1.0], 0.05)
        np.testing.assert_array_equal(np.sign(signed.torque), [-1, -1, -1, 1, 1, 1])


def test_janosi_shear_needs_a_torque_even_without_slip():
    """The full Janosi–Hanamoto displacement j = R[(θ0 - θ) - (1 - s)(sin θ0 - sin θ)] is >= 0 at
    s = 0 (θ0 - θ >= sin θ0 - sin θ): a rolling wheel shears the soil forwards, T > 0."""
    assert np.all(contact("drift", OPTION_SETS["janosi"]).solve(LOADS, 0.0, 0.0).torque > 0.0)


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("name", sorted(SOILS))
def test_torque_grows_monotonically_with_slip(name, options):
    """More slip, more shear displacement, more shear stress at every point of the contact:
    T strictly increasing over s in [-1, 1], at light, static and heavy loads."""
    model = contact(name, options)
    slips = np.linspace(-1.0, 1.0, 201)
    for load in LOADS:
        torque = model.solve(load, slips, math.radians(3.0)).torque
        assert np.all(np.diff(torque) > 0.0), f"T not increasing at load {load} N"


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
def test_torque_scales_as_r_squared_b_for_similar_wheels(options):
    """Similarity: a wheel lambda times larger (R and the shear moduli Kx, Ky scaled by lambda)
    and mu times wider, on a soil whose k = kc/b + kphi is scaled by lambda^-n (so that the
    stresses, Eqs. 1, 4, 8, are the same functions of θ and h1/R is unchanged), carrying lambda mu
    times the load (Eq. 2 scales as R b), has the same theta0 and theta1 and the same tau_x(θ);
    so T = R² b ∫ tau_x dθ scales by lambda² mu and Fx (Eq. 3, R b) by lambda mu."""
    lam, mu = 1.7, 0.6
    soil = SOILS["drift"]
    n = soil.n
    similar = dataclasses.replace(soil, name="drift-similar", kc=soil.kc * mu * lam**-n, kphi=soil.kphi * lam**-n,
                                  kx=soil.kx * lam, ky=soil.ky * lam)
    base = ContactModel(soil, ROVER.wheel_radius, ROVER.wheel_width, ROVER.tyre_pressure, ROVER.gravity, options)
    scaled = ContactModel(similar, lam * ROVER.wheel_radius, mu * ROVER.wheel_width, ROVER.tyre_pressure, ROVER.gravity, options)
    slips = np.array([-0.5, -0.05, 0.02, 0.1, 0.4, 1.0])
    loads = np.array([20.0, STATIC_LOAD, 350.0])[:, None] * np.ones_like(slips)
    slips = np.broadcast_to(slips, loads.shape).ravel()
    one = base.solve(loads.ravel(), slips, 0.0)
    other = scaled.solve(lam * mu * loads.ravel(), slips, 0.0)
    np.testing.assert_allclose(other.theta0, one.theta0, rtol=1e-9)
    np.testing.assert_allclose(other.theta1, one.theta1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(other.torque, lam**2 * mu * one.torque, rtol=1e-8)
    np.testing.assert_allclose(other.fx, lam * mu * one.fx, rtol=1e-8)


def test_wheel_forces_reports_the_torque(capsys):
    """``wheel_forces --json`` carries ``torque_nm``, the model's T at each slip."""
    import json

    from rover_slip_loc.cli.wheel_forces import main

    assert main(["--soil", "cloddy", "--slip", "-1", "0", "0.3", "1", "--sideslip-deg", "0", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    expected = contact("cloddy").solve(STATIC_LOAD, [-1.0, 0.0, 0.3, 1.0], 0.0).torque
    np.testing.assert_allclose([row["torque_nm"] for row in rows], expected, rtol=1e-12)
