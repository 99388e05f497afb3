"""Sensor-rate streams that reproduce the 60 s contract's period means (issue 19's exactness check).

Given the contract's measurements ``m_0 .. m_{n-1}`` (stamped ``t_k``, each describing
``(t_k - T, t_k]``), :func:`contract_streams` draws what a rover stack at ``joint_hz`` /
``imu_hz`` would have published for them: in each period the wheel angles linear (the cumulative
contract angles, slope the period's rate), the velocities, steering and gyro yaw rate constant,
the specific force linear between the epochs; stamps at each rate with a random phase and
jitter, none within 0.1 ms of a period boundary. :func:`integrate_streams` feeds them to the
estimator's :class:`~rover_slip_loc.estimation.periods.PeriodIntegrator` in stamp order, by the
study's own :func:`~rover_sim.world.sensor_rate_periods.integrate_samples`. The
period means then equal the contract's up to the straddling samples (a change at a boundary
between two samples, held back over the sample interval: periods R2) and the specific force
(the period's mean, not its end value: R5).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.inputs import contract_wheel_angles
from rover_slip_loc.estimation.periods import PeriodIntegrator
from rover_sim.world.sensor_rate_periods import integrate_samples
from rover_sim.world.sensors import ImuSamples, SensorStreams, WheelSamples


def _stamps(rate_hz: float, start: float, end: float, period: float, rng: np.random.Generator) -> np.ndarray:
    dt = 1.0 / rate_hz
    t = start + np.arange(rng.uniform(0.0, 1.0) * dt, end - start, dt)
    t = np.round(t + rng.uniform(-0.3, 0.3, t.size) * dt, 9)
    off = np.abs(t / period - np.round(t / period)) * period > 1e-4
    return np.unique(t[off & (t > start) & (t < end)])


def contract_streams(measurements: Sequence[Measurement], joint_hz: float, imu_hz: float, seed: int) -> SensorStreams:
    """The two sample streams (no torques, no heading). They cover ``(t_0 - T, t_{n-1} + T/2]``:
    the last period closes on a sample beyond it, which holds the last epoch's values."""
    ms = list(measurements)
    t = np.array([m.stamp for m in ms])
    period = float(t[1] - t[0])
    rates = np.array([m.wheel_rates for m in ms])
    steer = np.array([m.steer for m in ms])
    yaw = np.array([m.yaw_rate for m in ms])
    force = np.array([m.specific_force for m in ms])
    angles = contract_wheel_angles(ms)
    rng = np.random.default_rng(seed)
    start, end = t[0] - period, t[-1] + 0.5 * period

    def period_of(s: np.ndarray) -> np.ndarray:  # the epoch whose period (t_k - T, t_k] holds s
        return np.minimum(np.searchsorted(t, s, side="left"), len(t) - 1)

    tw = _stamps(joint_hz, start, end, period, rng)
    kw = period_of(tw)
    wheels = WheelSamples(tw, angles[kw] + rates[kw] * (tw - t[kw])[:, None], rates[kw], steer[kw], None)
    ti = _stamps(imu_hz, start, end, period, rng)
    k = period_of(ti)
    # the specific force linear from epoch k-1 to epoch k over (t_k - T, t_k] (held before t_0)
    previous = force[np.maximum(k - 1, 0)]
    weight = np.clip((ti - (t[k] - period)) / period, 0.0, 1.0)[:, None]
    f = np.where((k == 0)[:, None], force[0], previous + (force[k] - previous) * weight)
    return SensorStreams(wheels, ImuSamples(ti, yaw[k], f, np.full(len(ti), np.nan)), {"seed": seed})


def integrate_streams(streams: SensorStreams, period: float, *, sensor_timeout_s: float = 1.0) -> list[Measurement]:
    """The period Measurements of :func:`contract_streams`' samples through a PeriodIntegrator."""
    integrator = PeriodIntegrator(period, sensor_timeout_s=sensor_timeout_s, reorder_window_s=0.0, max_gap_s=5 * period)
    return integrate_samples(integrator, streams)
