"""The estimator's period measurements from simulated sensor-rate samples (METHOD §7, last bullet).

:func:`sensor_rate_measurements` is the one path by which the localization study
(``localization_study --sensor-rates J,I``) feeds its estimators from sensor-rate streams: the
``joint_states`` and ``imu/data`` samples of :class:`~rover_sim.world.sensors.SensorStreamSampler` (each
stream at its own rate with its own random phase and jittered stamps, the per-sample white noise
``sigma sqrt(f T)`` so that a period mean keeps METHOD §7's sigma, the encoder angles the
integral of the noisy rate), fed one sample at a time in stamp order to the estimator's own
:class:`~rover_slip_loc.estimation.periods.PeriodIntegrator` (rules R1-R12 there) configured
with the ``slip_estimator`` node's defaults. Its period means replace the 60 s epochs of
:func:`~rover_sim.world.sensors.sample_measurements`: one :class:`Measurement` per trajectory row,
stamped as the row.
"""
from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np

from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.estimation.parameters import DEFAULTS
from rover_slip_loc.estimation.periods import PeriodIntegrator
from rover_sim.world.runner import Trajectory
from rover_sim.world.sensors import SensorNoise, SensorStreams, SensorStreamSampler

CHUNK_PERIODS = 10  # periods sampled and integrated at a time (memory: ~150k samples at 50 + 200 Hz)


def held_ends(trajectory: Trajectory) -> Trajectory:
    """``trajectory`` (n rows, period T) with one period added at each end (n + 2 rows): before
    ``t_0`` the rover drives with row 0's inputs and velocities, after ``t_end`` with the last
    row's. Every per-row array repeats its end row; the added poses are ``X_0 - T w_0``,
    ``psi_0 - T r_0`` and ``X_end + T w_end``, ``psi_end + T r_end`` (``w`` the row's world
    velocity, ``(u cos psi - v sin psi, u sin psi + v cos psi)`` [m/s]).

    The 60 s contract assumes the same for its first epoch (row 0's rates held over
    ``(t_0 - T, t_0]``, yaw rate ``r_0``): here the sensor-rate streams get that period, the one
    the estimators initialise from, and the samples after ``t_end`` that close the last period
    (R6 of :mod:`~rover_slip_loc.estimation.periods`)."""
    tr = trajectory
    n = len(tr.t)

    def pose_step(k: int, dt: float) -> tuple[float, float, float]:
        c, s = math.cos(tr.psi[k]), math.sin(tr.psi[k])
        return (tr.x[k] + dt * (tr.u[k] * c - tr.v[k] * s), tr.y[k] + dt * (tr.u[k] * s + tr.v[k] * c), tr.psi[k] + dt * tr.r[k])

    T = float(tr.t[1] - tr.t[0])
    before, after = pose_step(0, -T), pose_step(n - 1, T)
    rows = np.concatenate([[0], np.arange(n), [n - 1]])
    extended = {f.name: getattr(tr, f.name)[rows] for f in fields(tr)
                if isinstance(getattr(tr, f.name), np.ndarray) and len(getattr(tr, f.name)) == n}
    extended["t"] = np.concatenate([[tr.t[0] - T], tr.t, [tr.t[-1] + T]])
    for i, name in enumerate(("x", "y", "psi")):
        extended[name] = np.concatenate([[before[i]], getattr(tr, name), [after[i]]])
    return replace(tr, **extended)


def integrate_samples(integrator: PeriodIntegrator, streams: SensorStreams) -> list[Measurement]:
    """Feed ``streams`` to ``integrator`` one sample at a time in stamp order (both topics merged;
    a wheel sample first on a tie); the Measurements it closed. Each call gets the sample's numpy
    rows (the integrator's fastest input: about 4 us per sample on this machine)."""
    w, m = streams.wheels, streams.imu
    nw = len(w)
    order = np.argsort(np.concatenate([w.stamp, m.stamp]), kind="stable").tolist()
    wheel_stamps, imu_stamps, yaw_rates = w.stamp.tolist(), m.stamp.tolist(), m.yaw_rate.tolist()
    torques = w.torque if w.torque is not None else [None] * nw
    headings = [None if math.isnan(h) else h for h in m.heading.tolist()]
    add_wheels, add_imu = integrator.add_wheels, integrator.add_imu
    out: list[Measurement] = []
    for i in order:
        if i < nw:
            result = add_wheels(wheel_stamps[i], w.angle[i], w.velocity[i], w.steer[i], torques[i])
        else:
            i -= nw
            result = add_imu(imu_stamps[i], yaw_rates[i], m.specific_force[i], headings[i])
        if result.measurements:
            out.extend(result.measurements)
    return out


def sensor_rate_measurements(trajectory: Trajectory, noise: SensorNoise, seed: int, wheel_radius: float, gravity: float, *,
                             joint_rate_hz: float, imu_rate_hz: float, stamp_jitter_s: float) -> tuple[list[Measurement], dict]:
    """The period Measurements of ``trajectory`` (one per row, stamped ``t_k``, describing
    ``(t_k - T, t_k]``) from its sensor-rate streams drawn with ``seed`` at ``joint_rate_hz`` /
    ``imu_rate_hz`` [Hz] (> 0 each) with stamp jitter ``stamp_jitter_s`` [s], integrated by
    :class:`PeriodIntegrator` (``sample_period_s`` = the trajectory's period T, the node's
    ``sensor_timeout_s``, ``reorder_window_s`` and ``max_bridged_gap_periods``). The streams run
    over :func:`held_ends` of the trajectory. What each period carries (R2-R5): the wheel rates as
    angle increments / T (the first period: the velocities' mean), the steering, yaw rate,
    specific force and torques as means over the period, the latest heading fix in it.

    Returns the Measurements and a record: the streams' ``meta`` (seed, stream seeds
    ``[seed, id]`` of :data:`~rover_sim.world.sensors.STREAM_IDS`, phases, per-sample sigmas) and the
    integrator's sample counts per topic. Raises ``RuntimeError`` when a row gets no Measurement
    (a rate too low for T, or the integrator refused a period)."""
    if noise.commanded_rate_sigma_rel is not None:
        raise ValueError(f"sensor set {noise.name}: the sensor-rate streams carry no commanded wheel rate")
    extended = held_ends(trajectory)
    T = float(trajectory.t[1] - trajectory.t[0])
    sampler = SensorStreamSampler(extended, noise, seed, wheel_radius, gravity, joint_rate_hz=joint_rate_hz, imu_rate_hz=imu_rate_hz,
                                  stamp_jitter_s=stamp_jitter_s, epochs=trajectory)
    integrator = PeriodIntegrator(T, sensor_timeout_s=DEFAULTS["sensor_timeout_s"], reorder_window_s=DEFAULTS["reorder_window_s"],
                                  max_gap_s=DEFAULTS["max_bridged_gap_periods"] * T)
    measurements: list[Measurement] = []
    for until in extended.t[CHUNK_PERIODS::CHUNK_PERIODS].tolist() + [math.inf]:
        measurements += integrate_samples(integrator, sampler.take(until))
    measurements = [m for m in measurements if m.stamp <= trajectory.t[-1]]
    stamps = np.array([m.stamp for m in measurements])
    if len(stamps) != len(trajectory.t) or not np.array_equal(stamps, trajectory.t):
        raise RuntimeError(f"seed {seed}: {len(stamps)} period measurements for {len(trajectory.t)} rows "
                           f"(integrator counts {integrator.counts})")
    record = {**sampler.meta,
              "samples": {topic: integrator.topic_counts(topic) for topic in integrator.received}}
    return measurements, record
