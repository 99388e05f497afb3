"""Odometry between period closes: the last period's estimate carried forward on the open period's
sensor increments (no rclpy).

The filters step once per period ``T`` (60 s, METHOD §7); a controller, nav2 or
robot_localization wants ``odom -> base_link`` at tens of Hz. Between two closes the node
publishes the last estimate propagated over the part ``(t_k, t]`` of the open period that the
sensors have reported, with the current slip model:

* body twist: the last period's ``(u_k, v_k, r_k)`` scaled by ``s``, the ratio of the open
  period's mean wheel rate so far to the last period's, ``rho = mean(omega(t)) / mean(omega_k)``,
  shrunk towards 1 by its noise: ``s = 1 + K (rho - 1)``, ``K = c^2 / (c^2 + var(rho))`` with
  ``c`` = :data:`DRIVE_CHANGE_SIGMA` and ``var(rho)`` from the filter's wheel noise (the mean of
  six wheels over ``tau`` has the relative variance ``sigma^2 / 6 T / tau``). The twist per wheel
  rate is the slip-corrected one the filter estimated last (METHOD's slip included), so a change
  of the drive shows as soon as it outweighs the encoders' noise (at once with precise
  encoders), a change of slip at the next close. After a period at rest (``|mean(omega_k)|``
  below :data:`REST_RATE_RADPS`) no ratio exists: the rim speed ``r mean(omega(t))`` reduced by
  the estimate's mean slip, no lateral speed or turn. (The gyro is not read between closes: with
  METHOD's noise its mean over a part of a period is noisier than the model's yaw rate.)
* pose: Eq. 11 over ``tau = t - t_k`` with the trapezoidal rule, as the filter's step 3;
* covariance: ``P(tau) = F P_k F^T + G (s^2 Sigma_k + var(s) w_k w_k^T) G^T`` (the Jacobians of
  that step; ``Sigma_k`` the last period's velocity covariance, ``w_k`` its twist): it grows with
  ``tau`` from the last estimate's and stays symmetric PSD by construction.

At the close the filter's own estimate replaces the propagated one (its jump is measured in
docs/pipeline.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rover_slip_loc.estimation.estimators import Estimate

REST_RATE_RADPS = 1e-6
"""A mean wheel rate [rad/s] below which a period is at rest: no speed per wheel rate from it."""

DRIVE_CHANGE_SIGMA = 0.1
"""Prior sigma [-] of the relative change of the drive (the mean wheel rate) from one period to
the next: what the wheel increments of the open period must outweigh to change the speed. Chosen
on the reference traverse, tuning seed 1, among 0.03, 0.1, 0.3 (the largest jump at a close,
docs/pipeline.md)."""


@dataclass(frozen=True)
class OpenPeriod:
    """What the wheels have reported of the open period ``(start, ...]`` so far.

    ``start`` [s]: its start (the last period's end); ``wheel_stamp`` [s]: the newest wheel
    sample integrated; ``wheel_rates`` (6,) [rad/s]: the drive wheels' mean rate over
    ``(start, wheel_stamp]``."""

    start: float
    wheel_stamp: float
    wheel_rates: np.ndarray


def propagate(estimate: Estimate, period_wheel_rate: float, open_period: OpenPeriod, *, wheel_radius: float,
              rate_sigma: float, period_s: float) -> Estimate:
    """``estimate`` (at ``open_period.start``) carried to ``open_period.wheel_stamp`` (module docstring).

    ``period_wheel_rate`` [rad/s]: the mean of the six drive rates of the period that gave
    ``estimate``; ``wheel_radius`` [m]; ``rate_sigma`` [-]: the relative sigma of one wheel's
    period-mean rate (the filter's wheel noise, METHOD §7); ``period_s`` [s]: the period ``T``.
    The result's twist is the propagated one; its slip and twist covariance are the estimate's."""
    tau = open_period.wheel_stamp - open_period.start
    rate = float(np.mean(open_period.wheel_rates))
    if abs(period_wheel_rate) >= REST_RATE_RADPS:
        # The drive ratio rho = mean rate so far / last period's, shrunk towards 1 by its noise:
        # the mean of six wheels over tau has the relative variance sigma^2 / 6 * T / tau (a random
        # walk of the angle), the last period's sigma^2 / 6; the prior change DRIVE_CHANGE_SIGMA.
        rho_variance = rate_sigma**2 / 6.0 * (period_s / tau + 1.0)
        gain = DRIVE_CHANGE_SIGMA**2 / (DRIVE_CHANGE_SIGMA**2 + rho_variance)
        scale = 1.0 + gain * (rate / period_wheel_rate - 1.0)
        scale_variance = gain * rho_variance
        u, v, r = scale * estimate.u, scale * estimate.v, scale * estimate.yaw_rate
    else:  # after a rest: the rim speed less the estimated slip, no lateral speed or turn
        scale, scale_variance = 1.0, 0.0
        u, v, r = wheel_radius * rate * (1.0 - float(np.mean(estimate.slip))), 0.0, 0.0
    # Eq. 11 over tau, trapezoidal rule (the filter's step 3).
    psi0, psi1 = estimate.psi, estimate.psi + r * tau
    c0, s0, c1, s1 = math.cos(psi0), math.sin(psi0), math.cos(psi1), math.sin(psi1)
    x = estimate.x + 0.5 * tau * (u * (c0 + c1) - v * (s0 + s1))
    y = estimate.y + 0.5 * tau * (u * (s0 + s1) + v * (c0 + c1))
    f = np.eye(3)
    f[0, 2] = -0.5 * tau * (u * (s0 + s1) + v * (c0 + c1))
    f[1, 2] = 0.5 * tau * (u * (c0 + c1) - v * (s0 + s1))
    g = np.array([
        [0.5 * tau * (c0 + c1), -0.5 * tau * (s0 + s1), 0.5 * tau * tau * (-u * s1 - v * c1)],
        [0.5 * tau * (s0 + s1), 0.5 * tau * (c0 + c1), 0.5 * tau * tau * (u * c1 - v * s1)],
        [0.0, 0.0, tau],
    ])
    # The velocity (scale w_k): covariance S Sigma_k S plus the ratio's own variance along w_k.
    twist = np.array([estimate.u, estimate.v, estimate.yaw_rate])
    velocity_cov = scale**2 * estimate.twist_covariance + scale_variance * np.outer(twist, twist)
    cov = f @ estimate.covariance @ f.T + g @ velocity_cov @ g.T
    return replace(estimate, stamp=open_period.wheel_stamp, x=float(x), y=float(y), psi=float(psi1),
                   u=float(u), v=float(v), yaw_rate=float(r), covariance=0.5 * (cov + cov.T))
