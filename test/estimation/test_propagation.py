"""The odometry between period closes (rover_slip_loc.estimation.propagation): limits, the
kinematics of Eq. 11, the covariance's growth, and the stream's control-rate outputs."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import Estimate
from rover_slip_loc.estimation.propagation import DRIVE_CHANGE_SIGMA, OpenPeriod, propagate

T = 60.0
RATE = 0.078  # rad/s: the reference traverse's drive
RADIUS = 0.125  # m


def estimate(**changes) -> Estimate:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((3, 3))
    b = rng.standard_normal((3, 3))
    base = Estimate(stamp=600.0, x=3.0, y=-1.0, psi=0.7, u=0.0112, v=1e-4, yaw_rate=2e-4,
                    covariance=0.01 * a @ a.T + 1e-6 * np.eye(3), slip=np.full(6, 0.05),
                    twist_covariance=1e-8 * b @ b.T + 1e-10 * np.eye(3))
    return replace(base, **changes)


def open_period(tau: float, rate: float = RATE) -> OpenPeriod:
    return OpenPeriod(start=600.0, wheel_stamp=600.0 + tau, wheel_rates=np.full(6, rate))


def carry(e: Estimate, tau: float, rate: float = RATE, rate_sigma: float = 0.26) -> Estimate:
    return propagate(e, RATE, open_period(tau, rate), wheel_radius=RADIUS, rate_sigma=rate_sigma, period_s=T)


def test_no_time_is_the_estimate_itself():
    e = estimate()
    p = carry(e, 1e-12)
    assert p.x == pytest.approx(e.x, abs=1e-13) and p.y == pytest.approx(e.y, abs=1e-13) and p.psi == pytest.approx(e.psi, abs=1e-15)
    np.testing.assert_allclose(p.covariance, e.covariance, rtol=0, atol=1e-15)


def test_an_unchanged_drive_carries_the_last_twist_along_an_arc():
    """rho = 1: the last period's (u, v, r); Eq. 11 with the trapezoidal rule, which for a
    constant twist is close to the exact arc (second order in r tau)."""
    e = estimate()
    tau = 30.0
    p = carry(e, tau)
    assert (p.u, p.v, p.yaw_rate) == (e.u, e.v, e.yaw_rate)
    assert p.psi == pytest.approx(e.psi + e.yaw_rate * tau, abs=1e-15)
    # the exact arc of a constant body twist
    r = e.yaw_rate
    psi = e.psi + r * tau
    dx = (e.u * (math.sin(psi) - math.sin(e.psi)) + e.v * (math.cos(psi) - math.cos(e.psi))) / r
    dy = (-e.u * (math.cos(psi) - math.cos(e.psi)) + e.v * (math.sin(psi) - math.sin(e.psi))) / r
    assert math.hypot(p.x - e.x - dx, p.y - e.y - dy) < 1e-3 * math.hypot(dx, dy) * (r * tau)


def test_the_covariance_is_the_spread_of_propagated_samples():
    """Monte Carlo: poses ~ N(estimate, P_k) and twists ~ N(w_k, Sigma_k), each carried by the
    same kinematics, spread as the propagated covariance (the linearisation holds for these
    small errors); the position variance grows with tau."""
    rng = np.random.default_rng(11)
    # pose, heading and twist terms of one size at tau (each of them visible in the total)
    e = estimate(covariance=np.array([[2e-5, 5e-6, 1e-6], [5e-6, 1e-5, -2e-6], [1e-6, -2e-6, 1e-4]]))
    tau = 40.0
    p = carry(e, tau, rate_sigma=0.0)
    n = 200_000
    poses = rng.multivariate_normal([e.x, e.y, e.psi], e.covariance, n)
    twists = rng.multivariate_normal([e.u, e.v, e.yaw_rate], e.twist_covariance, n)
    psi0, psi1 = poses[:, 2], poses[:, 2] + twists[:, 2] * tau
    x = poses[:, 0] + 0.5 * tau * (twists[:, 0] * (np.cos(psi0) + np.cos(psi1)) - twists[:, 1] * (np.sin(psi0) + np.sin(psi1)))
    y = poses[:, 1] + 0.5 * tau * (twists[:, 0] * (np.sin(psi0) + np.sin(psi1)) + twists[:, 1] * (np.cos(psi0) + np.cos(psi1)))
    sample = np.cov(np.stack([x, y, psi1]))
    np.testing.assert_allclose(p.covariance, sample, rtol=0.02, atol=2e-3 * np.abs(sample).max())
    traces = [np.trace(carry(e, t).covariance[:2, :2]) for t in (1.0, 10.0, 30.0, 59.0)]
    assert np.all(np.diff(traces) > 0)


def test_precise_encoders_follow_the_wheel_increments():
    """rate_sigma -> 0: the gain is 1, the speed scales with the wheels (a stop stops at once)."""
    e = estimate()
    half = carry(e, 10.0, rate=0.5 * RATE, rate_sigma=0.0)
    assert half.u == pytest.approx(0.5 * e.u, rel=1e-15) and half.yaw_rate == pytest.approx(0.5 * e.yaw_rate, rel=1e-15)
    stopped = carry(e, 10.0, rate=0.0, rate_sigma=0.0)
    assert (stopped.x, stopped.y, stopped.psi) == (e.x, e.y, e.psi)


def test_noisy_encoders_shrink_the_ratio_to_one_by_its_variance():
    """The gain is DRIVE_CHANGE_SIGMA^2 / (DRIVE_CHANGE_SIGMA^2 + sigma^2 / 6 (T / tau + 1))."""
    e, sigma, tau = estimate(), 0.26, 30.0
    p = carry(e, tau, rate=1.2 * RATE, rate_sigma=sigma)
    gain = DRIVE_CHANGE_SIGMA**2 / (DRIVE_CHANGE_SIGMA**2 + sigma**2 / 6.0 * (T / tau + 1.0))
    assert p.u == pytest.approx((1.0 + 0.2 * gain) * e.u, rel=1e-12)
    assert 0.0 < gain < 1.0


def test_after_a_rest_the_rim_speed_less_the_slip():
    e = estimate(u=0.0, v=0.0, yaw_rate=0.0)
    p = propagate(e, 0.0, open_period(10.0), wheel_radius=RADIUS, rate_sigma=0.26, period_s=T)
    assert p.u == pytest.approx(RADIUS * RATE * 0.95, rel=1e-15) and p.v == 0.0 and p.yaw_rate == 0.0
    assert math.hypot(p.x - e.x, p.y - e.y) == pytest.approx(10.0 * p.u, rel=1e-12)
