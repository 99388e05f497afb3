"""How much the gyro and the wheel torques tell about the soil class (issue 13 item 4).

The evidence for the true soil ``t`` against an alternative ``j`` is the expected
log-likelihood ratio of the bank's residuals, ``E_t[log l_t - log l_j]`` [nats], summed over
sample periods (the table reports it per hour). Each soil's residual in a period is
``e_i = z - h_i`` with the covariance the bank assumes, ``S_i = H_i P_b H_i^T + W_i``
(:meth:`SoilBankOdometry.predict`). Two independent ways to get it:

* **analytic** (:func:`expected_log_likelihoods`): with the sensors' true inputs (no noise),
  ``h_i`` is what soil ``i`` predicts and ``m_i = y_true - h_i`` the residual's mean; the
  sensor and input noise give it the covariance ``C_i = W_i + H_i P_a H_i^T`` (``P_a``: the
  spread of the bias states that the truth really has, e.g. the tilt drift but no soil error),
  so ``E[log N(e_i; 0, S_i)] = -1/2 (k log 2 pi + log det S_i + tr(S_i^-1 C_i) + m_i^T S_i^-1 m_i)``
  (for ``C = S`` and two models this is the Kullback–Leibler divergence, with its
  ``1/2 dmu^2 / var`` term);
* **Monte Carlo** (:func:`sampled_log_likelihoods`): the same likelihoods evaluated on noisy
  measurements, averaged over seeds by the caller.

``channel``: ``gyro`` (the yaw-rate residual), ``torque`` (the six drive torques) or ``both``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.soil_bank import CHANNELS, SoilBankOdometry, SoilPrediction


def expected_log_density(prediction: SoilPrediction, bias_covariance: np.ndarray, actual_bias_covariance: np.ndarray) -> float:
    """``E[log N(e; 0, S)]`` [nats] for ``e ~ N(measured - predicted, W + H P_a H^T)`` (module doc),
    ``prediction`` made from noise-free measurements."""
    s = prediction.residual_covariance(bias_covariance)
    c = prediction.white + prediction.jacobian @ actual_bias_covariance @ prediction.jacobian.T
    mean = prediction.measured - prediction.predicted
    chol = np.linalg.cholesky(s)
    log_det = 2.0 * float(np.sum(np.log(np.diag(chol))))
    s_inv_c = np.linalg.solve(s, c)
    return -0.5 * (len(mean) * math.log(2.0 * math.pi) + log_det + float(np.trace(s_inv_c)) + float(mean @ np.linalg.solve(s, mean)))


def _periods(bank: SoilBankOdometry, measurements: Sequence[Measurement], channel: str) -> list[list[SoilPrediction]]:
    """Each soil's prediction for every period, in order, from the bank's prior (it is reset):
    bias estimate zero, bias covariance ``bank.covariance[3:, 3:]``."""
    if channel not in CHANNELS:
        raise ConfigError(f"channel = {channel!r}: allowed values are {', '.join(CHANNELS)}")
    bank.reset()
    bias = np.zeros(len(bank.biases))
    torques = channel != "gyro"
    out = []
    for previous, m in zip(measurements[:-1], measurements[1:]):
        m.validate()
        out.append([bank.predict(i, m, previous, bias, torques=torques).channel(channel) for i in range(len(bank.names))])
    return out


def expected_log_likelihoods(bank: SoilBankOdometry, perfect: Sequence[Measurement], channel: str,
                             actual_bias_covariance: np.ndarray) -> np.ndarray:
    """Analytic: ``sum_k E[log l_i]`` over the periods of ``perfect`` (noise-free measurements of
    the truth, torques included for the torque channels), per soil of ``bank.names`` (n,) [nats].
    ``P_b`` is the bank's prior bias covariance; ``actual_bias_covariance`` (m, m) the truth's."""
    periods = _periods(bank, perfect, channel)
    p_b = bank.covariance[3:, 3:]
    return np.sum([[expected_log_density(p, p_b, actual_bias_covariance) for p in ps] for ps in periods], axis=0)


def sampled_log_likelihoods(bank: SoilBankOdometry, measurements: Sequence[Measurement], channel: str) -> np.ndarray:
    """Monte Carlo: ``sum_k log l_i`` over the periods of one noisy measurement series, per soil (n,) [nats]."""
    periods = _periods(bank, measurements, channel)
    p_b = bank.covariance[3:, 3:]
    return np.sum([[p.log_likelihood(p_b) for p in ps] for ps in periods], axis=0)
