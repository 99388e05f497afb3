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
from collections.abc import Callable, Sequence

import numpy as np

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.soil_bank import CHANNELS, SoilBankOdometry, SoilPrediction


TiltCovariance = Callable[[Measurement, Measurement], np.ndarray]
"""``(previous, m) -> (2, 2)``: the true covariance of a period's tilt error (roll, pitch
[rad]) in the gravity the model is given, as the accelerometer makes it."""


def expected_log_density(prediction: SoilPrediction, bias_covariance: np.ndarray, tilt_covariance: np.ndarray | None = None,
                         actual_bias_covariance: np.ndarray | None = None) -> float:
    """``E[log N(e; 0, S)]`` [nats] for ``e ~ N(measured - predicted, C)``, ``prediction`` made
    from noise-free measurements; ``C = G N_a G^T + R + s^2 H_s H_s^T + H P_a H^T`` (module doc;
    ``s^2 H_s H_s^T`` the torque scale errors' spread, which the truth draws with the specification's
    sigma): ``N_a`` the
    true covariance of the white inputs, the wheel-rate scale's as the bank assumes it (the
    sensor specification) and the tilt's ``tilt_covariance`` (2, 2) (default: as the bank
    assumes), ``P_a`` (m, m) the bias states' true spread (default: none)."""
    s = prediction.residual_covariance(bias_covariance)
    g = prediction.input_jacobian
    n_a = np.diag(prediction.input_variance)
    if tilt_covariance is not None:
        n_a[1:, 1:] = tilt_covariance
    c = g @ n_a @ g.T + np.diag(prediction.sensor_variance) + prediction.scale_covariance  # the scale errors' true spread: s
    if actual_bias_covariance is not None:
        c = c + prediction.jacobian @ actual_bias_covariance @ prediction.jacobian.T
    mean = prediction.measured - prediction.predicted
    chol = np.linalg.cholesky(s)
    log_det = 2.0 * float(np.sum(np.log(np.diag(chol))))
    return -0.5 * (len(mean) * math.log(2.0 * math.pi) + log_det + float(np.trace(np.linalg.solve(s, c)))
                   + float(mean @ np.linalg.solve(s, mean)))


def period_predictions(bank: SoilBankOdometry, measurements: Sequence[Measurement], torques: bool) -> list[list[SoilPrediction]]:
    """Each soil's prediction of every period of ``measurements``, in order, from the bank's
    prior (the bank is reset): bias estimate zero, bias covariance ``bank.bias_covariance``, the
    rim speed (where the filter has that state) the period's encoders' mean with their variance."""
    bank.reset()
    bias = np.zeros(len(bank.biases))
    out = []
    rim = bank._bias_index.get("rim_speed")
    for previous, m in zip(measurements[:-1], measurements[1:]):
        m.validate()
        if rim is not None:  # a rim-speed state: from the period's encoders, as the filter starts it
            bank._start_rim_speed([m])
        out.append([bank.predict(i, m, previous, bias, torques=torques) for i in range(len(bank.names))])
    return out


def _check(channels: Sequence[str]) -> None:
    for channel in channels:
        if channel not in CHANNELS:
            raise ConfigError(f"channel = {channel!r}: allowed values are {', '.join(CHANNELS)}")


def expected_log_likelihoods(bank: SoilBankOdometry, perfect: Sequence[Measurement], channels: Sequence[str] = ("gyro",),
                             tilt_covariance: TiltCovariance | None = None,
                             actual_bias_covariance: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Analytic: per channel, ``sum_k E[log l_i]`` [nats] over the periods of ``perfect``
    (noise-free measurements of the truth, with its torques for the torque channels), per soil
    of ``bank.names`` (n,). ``P_b`` is the bank's prior bias covariance; ``tilt_covariance``
    and ``actual_bias_covariance`` as :func:`expected_log_density`."""
    _check(channels)
    periods = period_predictions(bank, perfect, any(c != "gyro" for c in channels))
    p_b = bank.bias_covariance
    tilts = [None if tilt_covariance is None else tilt_covariance(previous, m) for previous, m in zip(perfect[:-1], perfect[1:])]
    return {c: np.sum([[expected_log_density(p.channel(c), p_b, n_t, actual_bias_covariance) for p in ps]
                       for ps, n_t in zip(periods, tilts)], axis=0) for c in channels}


def sampled_log_likelihoods(bank: SoilBankOdometry, measurements: Sequence[Measurement],
                            channels: Sequence[str] = ("gyro",)) -> dict[str, np.ndarray]:
    """Monte Carlo: per channel, ``sum_k log l_i`` [nats] over the periods of one noisy
    measurement series, per soil (n,)."""
    _check(channels)
    periods = period_predictions(bank, measurements, any(c != "gyro" for c in channels))
    p_b = bank.bias_covariance
    return {c: np.sum([[p.channel(c).log_likelihood(p_b) for p in ps] for ps in periods], axis=0) for c in channels}
