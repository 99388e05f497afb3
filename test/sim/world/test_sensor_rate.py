"""Sensor-rate streams (issue 19 item 3, METHOD §7 last bullet): rover_sim.world.sensors.sample_sensor_streams
and the simulator node's joint_states_rate_hz / imu_rate_hz.

Seeds are below 1000. "Within 5 %" is at least three standard errors of the estimated sigma
for the sample sizes used (stated per test)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import FilterNoise
from rover_slip_loc.estimation.periods import PeriodIntegrator
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.dynamics import propagate_quasi_static
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_sim.world.runner import Trajectory
from rover_sim.world.sensors import (NOMINAL_WHEEL_RATE, STREAM_IDS, SensorNoise, SensorStreamSampler, ImuSamples, WheelSamples,
                               heun_stages, load_sensor_set, model_state_at, sample_measurements, sample_sensor_streams,
                               gravity_on_plane, tilted, tilted_many, wheel_angles_at)
from rover_sim.world.traverse import run_traverse

ROVER = load_rover()
R, G = ROVER.wheel_radius, ROVER.gravity
T = 60.0
DEG = math.radians(1.0)


@pytest.fixture(scope="module")
def traverse() -> Trajectory:
    return run_traverse(ROVER).trajectory


def _straight(n: int, rate: float = NOMINAL_WHEEL_RATE, slope: float = 0.0) -> Trajectory:
    """n rows 60 s apart, a constant wheel rate straight along +X (psi = 0), torques 2.2 N m."""
    t = np.arange(n) * T
    z = np.zeros(n)
    speed = rate * R
    return Trajectory(t=t, x=speed * t, y=z, psi=z, u=z + speed, v=z, r=z, commanded_speed=z + speed, target_speed=z + speed,
                      wheel_rates=np.full((n, 6), rate), steer=np.zeros((n, 6)), slip=np.zeros((n, 6)), sideslip=np.zeros((n, 6)),
                      wheel_torques=np.full((n, 6), 2.2), slope=slope)


def _streams(tr, noise, seed=7, **kw):
    kw.setdefault("joint_rate_hz", 10.0)
    kw.setdefault("imu_rate_hz", 20.0)
    return sample_sensor_streams(tr, noise, seed, R, G, **kw)


def _sample_before(stamps: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the last sample at or before each time of ``t``."""
    return np.searchsorted(stamps, t, side="right") - 1


def _zoh_means(stamps: np.ndarray, values: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Backward zero-order-hold means between consecutive ``bounds`` (a sample describes
    ``(s_prev, s]``, as PeriodIntegrator R2): needs a sample before the first bound and after the last."""
    assert stamps[0] < bounds[0] and stamps[-1] >= bounds[-1]
    cum = np.concatenate([[0.0], np.cumsum(values[1:] * np.diff(stamps))])  # integral from stamps[0] to each stamp
    j = np.searchsorted(stamps, bounds, side="left")  # the sample whose interval holds each bound
    at = cum[j - 1] + values[j] * (bounds - stamps[j - 1])
    return np.diff(at) / np.diff(bounds)


# -- (a) rates 0: exactly the 60 s contract ----------------------------------------------------------


@pytest.mark.parametrize("sensor_set", ["paper", "paper_torque", "paper_heading", "paper_gyro_bias"])
def test_rates_zero_are_the_60s_epochs_exactly(traverse, sensor_set):
    noise = load_sensor_set(sensor_set)
    ms = sample_measurements(traverse, noise, 5, R, G)
    # the sensor-rate options do not touch a stream at the contract
    s = _streams(traverse, noise, 5, joint_rate_hz=0.0, imu_rate_hz=0.0, stamp_jitter_s=0.01, encoder_ticks_per_rev=64,
                 loss_probability=0.5)
    assert len(s.wheels) == len(s.imu) == len(ms) == len(traverse.t)
    rates = np.array([m.wheel_rates for m in ms])
    angles = np.cumsum(rates * np.concatenate([[0.0], np.diff(traverse.t)])[:, None], axis=0)  # what the node publishes
    for m, w, i, a in zip(ms, s.wheels, s.imu, angles):
        assert w.stamp == i.stamp == m.stamp
        assert np.array_equal(w.velocities, m.wheel_rates) and np.array_equal(w.steer, m.steer) and np.array_equal(w.angles, a)
        assert (w.torques is None) == (m.wheel_torques is None)
        assert w.torques is None or np.array_equal(w.torques, m.wheel_torques)
        assert i.yaw_rate == m.yaw_rate and np.array_equal(i.specific_force, m.specific_force) and i.heading == m.heading
    # one stream at sensor rate: the other stays the contract's, bit for bit
    mixed = _streams(traverse, noise, 5, joint_rate_hz=0.0, imu_rate_hz=5.0)
    assert np.array_equal(mixed.wheels.velocity, s.wheels.velocity) and len(mixed.imu) > 50 * len(ms)


# -- (b) statistics: the 60 s means keep METHOD §7's sigmas ------------------------------------------


@pytest.mark.parametrize("random_phase", [False, True])
def test_period_means_have_the_method_sigmas(random_phase):
    """2000 periods: the wheel rate from the angle increment (6 x 2000 values, SE of sigma 0.65 %),
    the gyro's ZOH mean and the mean tilt (2000 values, SE 1.6 %) have the 60 s sigmas within 5 %;
    per sample the white sigmas are sigma sqrt(f T); the mean specific force keeps g's length."""
    n, fj, fi = 2001, 10.0, 20.0
    tr = _straight(n)
    noise = dataclasses.replace(SensorNoise(), tilt_drift_deg=0.0)
    s = _streams(tr, noise, 11, joint_rate_hz=fj, imu_rate_hz=fi, random_phase=random_phase, end=tr.t[-1] - 1.0)
    sigma_rate = FilterNoise(wheel_rim_sigma=noise.wheel_rim_sigma_mps).wheel_rate_sigma(np.array([NOMINAL_WHEEL_RATE]), R)[0]
    assert sigma_rate == pytest.approx(0.0025 / R)
    bounds = tr.t[1:-1]  # 1999 whole periods
    w = s.wheels
    # wheel: the increment of the angle between the samples at (or just before) the period ends, over their time
    j = _sample_before(w.stamp, bounds)
    if not random_phase:
        np.testing.assert_array_equal(w.stamp[j], bounds)  # samples on the nodes
    mean_rate = np.diff(w.angle[j], axis=0) / np.diff(w.stamp[j])[:, None]
    assert np.std(mean_rate - NOMINAL_WHEEL_RATE) == pytest.approx(sigma_rate, rel=0.05)
    assert abs(np.mean(mean_rate - NOMINAL_WHEEL_RATE)) < 0.05 * sigma_rate
    # white from period to period (METHOD: the period means' noise), as the integral of the noisy
    # rate gives; a white angle noise would correlate consecutive periods at -0.5 (SE here 0.01)
    err = mean_rate - NOMINAL_WHEEL_RATE
    assert abs(np.mean([np.corrcoef(err[:-1, i], err[1:, i])[0, 1] for i in range(6)])) < 0.05
    assert np.std(w.velocity - NOMINAL_WHEEL_RATE) == pytest.approx(sigma_rate * math.sqrt(fj * T), rel=0.02)
    # gyro
    m = s.imu
    sg = noise.yaw_rate_sigma_degps * DEG
    assert np.std(m.yaw_rate) == pytest.approx(sg * math.sqrt(fi * T), rel=0.02)
    gyro_means = _zoh_means(m.stamp, m.yaw_rate, bounds)
    assert np.std(gyro_means) == pytest.approx(sg, rel=0.05) and abs(np.mean(gyro_means)) < 0.1 * sg
    # accelerometer: the roll and the pitch error (on level ground they show on body y and x) per
    # sample and their period means
    for axis in (0, 1):
        tilt = np.arctan2(m.specific_force[:, axis], m.specific_force[:, 2])
        assert np.std(tilt) == pytest.approx(noise.tilt_noise_deg * DEG * math.sqrt(fi * T), rel=0.02)
        assert np.std(_zoh_means(m.stamp, tilt, bounds)) == pytest.approx(noise.tilt_noise_deg * DEG, rel=0.05)
    # The white noise adds to first order in the angle, as an accelerometer's does (on level
    # ground across body x and y): the period means keep gravity's length (a rotation by each
    # sample's ~3.5 deg would shorten them by exp(-sigma^2 / 2): 0.2 % here, 1.8 % at 200 Hz).
    assert np.array_equal(m.specific_force[:, 2], np.full(len(m.stamp), G))
    mean_force = np.stack([_zoh_means(m.stamp, m.specific_force[:, i], bounds) for i in range(3)], axis=-1)
    assert np.allclose(np.linalg.norm(mean_force, axis=1), G, rtol=1e-4)  # 1 + mean tilt^2 / 2
    assert s.meta["per_sample_sigma"]["gyro_radps"] == pytest.approx(sg * math.sqrt(fi * T))


def test_torque_error_is_held_over_each_period():
    """paper_torque at sensor rate: the error is one draw per period (and wheel), sigma as the
    set's for the samples and for the period means alike (2000 x 6 values); the scale factors
    are one per wheel."""
    tr = _straight(2001)
    noise = dataclasses.replace(load_sensor_set("paper_torque"), wheel_torque_scale_error=0.0)
    w = _streams(tr, noise, 3, joint_rate_hz=5.0).wheels
    k = np.searchsorted(tr.t, w.stamp, side="left") - 1
    err = w.torque - 2.2
    first = np.unique(k, return_index=True)[1]
    per_period = err[first]
    assert np.array_equal(err, per_period[np.searchsorted(np.unique(k), k)])  # constant within each period
    assert np.std(per_period) == pytest.approx(noise.wheel_torque_sigma_nm, rel=0.05)
    scaled = _streams(tr, dataclasses.replace(noise, wheel_torque_sigma_nm=0.0, wheel_torque_scale_error=0.03), 3, joint_rate_hz=5.0).wheels
    ratio = scaled.torque / 2.2
    assert np.allclose(ratio, ratio[0]) and not np.allclose(ratio[0], ratio[0][0])  # one factor per wheel


def test_gyro_bias_walks_at_sample_times():
    """paper_gyro_bias, white noise off, 1 Hz for 1 h over 200 seeds: the mean is the constant and
    the variance grows as walk^2 t (as the 60 s sampler's law; SE of a variance of 200: 10 %)."""
    tr = _straight(61)
    noise = dataclasses.replace(load_sensor_set("paper_gyro_bias"), yaw_rate_sigma_degps=0.0)
    degph = DEG / 3600.0
    ends = np.array([_streams(tr, noise, s, imu_rate_hz=1.0, joint_rate_hz=0.0).imu.yaw_rate[[0, -1]] for s in range(200)])
    walk = noise.gyro_bias_walk_degph_rth * degph / math.sqrt(3600.0)
    assert np.mean(ends) == pytest.approx(noise.gyro_bias_degph * degph, rel=0.1)
    assert np.var(ends[:, 1]) == pytest.approx(walk**2 * 3599.0, rel=0.3)
    assert np.var(ends[:, 0]) < 1e-30  # starts at the constant


def test_heading_fix_once_per_heading_period(traverse):
    noise = load_sensor_set("paper_heading")
    m = _streams(traverse, noise, 2, imu_rate_hz=20.0).imu
    fix = ~np.isnan(m.heading)
    stamps = m.stamp[fix]
    assert len(stamps) == pytest.approx(traverse.t[-1] / noise.heading_period_s, abs=1.5)
    slot = np.floor(stamps / noise.heading_period_s)
    assert np.array_equal(slot, np.arange(len(slot)))  # the first sample of each 600 s
    assert np.all(stamps - slot * noise.heading_period_s < 0.05 + 1e-9)  # within one interval of the multiple
    true = model_state_at(traverse, stamps, side="left").psi
    assert np.std(m.heading[fix] - true) == pytest.approx(noise.heading_sigma_deg * DEG, rel=0.35)  # 66 fixes


# -- (c) noise-free: period means equal the trajectory's ---------------------------------------------


@pytest.mark.parametrize("random_phase", [False, True])
def test_noise_free_period_means_are_the_trajectory(traverse, random_phase):
    """Perfect sensors, 10 Hz wheels, 50 Hz IMU over the whole reference traverse: the angle
    increments between samples give the held rates to 1e-9 rad/s; the ZOH mean of the sampled yaw
    rate over each period is the trajectory's (psi_{k+1} - psi_k) / h within the within-period
    bound (|r1 - r0| / 2 + |jump at the period's end|) / (f T) (a ZOH of a ramp, and the one
    interval that straddles the node): at most 1.2e-6 rad/s here, where the steering changes and
    the yaw rate jumps by 3.6e-3 rad/s at a node (0 inside a period: level ground)."""
    fi = 50.0
    s = _streams(traverse, SensorNoise.perfect(), 1, joint_rate_hz=10.0, imu_rate_hz=fi, random_phase=random_phase)
    w, m = s.wheels, s.imu
    k = np.searchsorted(traverse.t, w.stamp, side="left") - 1
    for period in range(0, len(traverse.t) - 1):
        inside = np.nonzero(k == period)[0]
        a, b = inside[0], inside[-1]
        rate = (w.angle[b] - w.angle[a]) / (w.stamp[b] - w.stamp[a])
        np.testing.assert_allclose(rate, traverse.wheel_rates[period], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(w.steer, traverse.steer[np.clip(k, 0, None)])
    np.testing.assert_array_equal(w.velocity, traverse.wheel_rates[np.clip(k, 0, None)])
    st = heun_stages(traverse)
    bounds = traverse.t[1:-1]  # periods 1 .. n-3 (a sample before and after each)
    zoh = _zoh_means(m.stamp, m.yaw_rate, bounds)
    mean = np.diff(traverse.psi)[1:-1] / np.diff(traverse.t)[1:-1]
    jump = np.abs(st["r0"][2:] - st["r1"][1:-1])
    bound = (np.abs(st["r1"] - st["r0"])[1:-1] / 2.0 + jump) / (fi * T) * 1.5 + 1e-13  # + the cumulative sums' rounding
    assert np.all(np.abs(zoh - mean) <= bound)
    assert np.max(bound) < 2e-6 and np.max(np.abs(zoh - mean)) < 1.2e-6
    if not random_phase:  # samples on the nodes: the estimator's integrator reproduces the held rates
        pi = PeriodIntegrator(T, sensor_timeout_s=120.0, reorder_window_s=0.0)
        out = []
        cut = 200 * T  # the first 200 periods: the first leg, the turn's start (the steering changes) and more
        samples = [(t, 0, i) for i, t in enumerate(w.stamp) if t <= cut] + [(t, 1, i) for i, t in enumerate(m.stamp) if t <= cut]
        for x in sorted(samples):
            res = pi.add_wheels(x[0], w.angle[x[2]], w.velocity[x[2]], w.steer[x[2]]) if x[1] == 0 else \
                pi.add_imu(x[0], m.yaw_rate[x[2]], m.specific_force[x[2]])
            out += res.measurements
        assert [meas.stamp for meas in out] == [k * T for k in range(201)]  # 0: the first samples held back (R10)
        for meas in out[1:]:
            kk = int(round(meas.stamp / T))  # the period (t_{kk-1}, t_kk], rows kk-1
            np.testing.assert_allclose(meas.wheel_rates, traverse.wheel_rates[kk - 1], rtol=0, atol=1e-9)
            if 2 <= kk <= len(mean):
                assert abs(meas.yaw_rate - mean[kk - 2]) <= bound[kk - 2] + 1e-12


# -- (d) truth between the nodes: the model ----------------------------------------------------------


def test_truth_at_the_nodes_is_the_row_and_the_stages_are_recovered(traverse):
    m = model_state_at(traverse, traverse.t)
    for f in ("x", "y", "psi", "u", "v", "r"):
        np.testing.assert_array_equal(getattr(m, f), getattr(traverse, f), err_msg=f)
    left = model_state_at(traverse, traverse.t[1:], side="left")  # the step's end: the next row to rounding
    for f in ("x", "y", "psi"):
        np.testing.assert_allclose(getattr(left, f), getattr(traverse, f)[1:], rtol=0, atol=1e-11, err_msg=f)
    st = heun_stages(traverse)  # the last row holds the last step's end stage: the recovery is exact
    assert st["u1"][-1] == pytest.approx(traverse.u[-1], abs=1e-14) and st["r1"][-1] == pytest.approx(traverse.r[-1], abs=1e-15)
    assert st["v1"][-1] == pytest.approx(traverse.v[-1], abs=1e-14)


def test_truth_between_nodes_differs_from_linear_interpolation_by_the_curvature(traverse):
    """Off the nodes the model's path bends: its distance to the chord is at most h |w1 - w0| / 8
    per period (w the step's world velocities), 1.7 cm here; the heading is linear on level ground."""
    t = np.linspace(0.0, traverse.t[-1], 200_000)
    m = model_state_at(traverse, t)
    lin = {f: np.interp(t, traverse.t, getattr(traverse, f)) for f in ("x", "y", "psi")}
    st = heun_stages(traverse)
    k = np.clip(np.searchsorted(traverse.t, t, side="right") - 1, 0, len(traverse.t) - 2)
    c1, s1 = np.cos(traverse.psi[:-1] + st["h"] * st["r0"]), np.sin(traverse.psi[:-1] + st["h"] * st["r0"])
    dw = np.hypot(st["u1"] * c1 - st["v1"] * s1 - st["w0x"], st["u1"] * s1 + st["v1"] * c1 - st["w0y"])
    off = np.hypot(m.x - lin["x"], m.y - lin["y"])
    assert np.all(off <= st["h"][k] * dw[k] / 8.0 * 1.01 + 1e-9)
    assert 0.01 < off.max() < 0.02
    assert np.max(np.abs(m.psi - lin["psi"])) < 1e-9


@pytest.mark.parametrize("scenario", ["reference_traverse", "slope_10_drift"])
def test_truth_between_nodes_is_the_rerun_propagation(traverse, scenario):
    """The documented approximation (model_state_at): the balance linear between the step's two
    stages, against propagate_quasi_static re-run from the period's start to the sample time."""
    if scenario == "reference_traverse":
        tr, slope, soil, bound = traverse, 0.0, "drift", (1e-8, 1e-8, 1e-9)
    else:
        from rover_sim.world.scenarios import load_scenario
        from rover_sim.studies.traversability import run_drive

        sc = load_scenario(scenario)
        tr, slope, soil, bound = run_drive(sc, ROVER).trajectory, sc.slope, sc.soil, (5e-5, 3e-5, 2e-6)
    solver = QuasiStaticSolver(RoverModel(ROVER, load_soil(soil)))
    grav = lambda h: gravity_in_body(slope, h, G)  # noqa: E731
    worst = np.zeros(3)
    for k in range(0, len(tr.t) - 1, max(1, (len(tr.t) - 1) // 40)):
        start = solver.solve(tr.wheel_rates[k], tr.steer[k], grav(tr.psi[k]))
        for tau in (7.0, 30.0, 53.0):
            step = propagate_quasi_static(solver, tr.x[k], tr.y[k], tr.psi[k], tau, tr.wheel_rates[k], tr.steer[k], grav, start=start)
            m = model_state_at(tr, [tr.t[k] + tau])
            worst = np.maximum(worst, [math.hypot(m.x[0] - step.x, m.y[0] - step.y), abs(m.psi[0] - step.psi), abs(m.r[0] - step.end.r)])
    assert np.all(worst <= bound), worst


# -- (e) stamps --------------------------------------------------------------------------------------


def test_stamps_increase_with_independent_phases_and_the_jitter():
    tr = _straight(61)
    sigma = 5e-4  # 1/10 of the 200 Hz interval: the +-0.45/f clip is 4.5 sigma away
    s = _streams(tr, SensorNoise.perfect(), 3, joint_rate_hz=50.0, imu_rate_hz=200.0, stamp_jitter_s=sigma)
    for stream, f in ((s.wheels, 50.0), (s.imu, 200.0)):
        assert np.all(np.diff(stream.stamp) > 0.0)
        assert np.array_equal(stream.stamp, np.round(stream.stamp * 1e9) / 1e9)  # nanoseconds
        phase = s.meta["phase_s"]["joint_states" if f == 50.0 else "imu/data"]
        i = np.round((stream.stamp - phase) * f)
        jitter = stream.stamp - (i / f + phase)
        assert np.std(jitter) == pytest.approx(sigma, rel=0.05) and abs(np.mean(jitter)) < 0.05 * sigma  # 1.8e5 / 7e5 draws
        assert len(stream) == pytest.approx(f * tr.t[-1], abs=2)
    phases = np.array([[_streams(tr, SensorNoise.perfect(), seed, joint_rate_hz=50.0, imu_rate_hz=200.0, end=1.0).meta["phase_s"][k]
                        for k in ("joint_states", "imu/data")] for seed in range(400)])
    scaled = phases * [50.0, 200.0]  # uniform in [0, 1) each
    assert np.all((scaled >= 0.0) & (scaled < 1.0))
    assert np.mean(scaled, axis=0) == pytest.approx([0.5, 0.5], abs=0.05) and abs(np.corrcoef(scaled.T)[0, 1]) < 0.15
    # a jitter as large as the interval is clipped: still strictly increasing
    big = _streams(tr, SensorNoise.perfect(), 3, joint_rate_hz=50.0, imu_rate_hz=200.0, stamp_jitter_s=0.05)
    assert np.all(np.diff(big.wheels.stamp) > 0.0) and np.all(np.diff(big.imu.stamp) > 0.0)


def test_seeded_reproducible_and_the_same_however_the_time_is_cut(traverse):
    noise = load_sensor_set("paper_torque")
    kw = dict(joint_rate_hz=7.0, imu_rate_hz=33.0, stamp_jitter_s=1e-3, loss_probability=0.1, end=1800.0)
    whole = sample_sensor_streams(traverse, noise, 9, R, G, **kw)
    sampler = SensorStreamSampler(traverse, noise, 9, R, G, **kw)
    parts = [sampler.take(u) for u in (0.0, 13.7, 60.0, 61.0, 600.0, 1799.99, 5000.0)]
    wheels = WheelSamples.concatenate([p.wheels for p in parts])
    imu = ImuSamples.concatenate([p.imu for p in parts])
    for f in ("stamp", "velocity", "steer", "torque"):
        assert np.array_equal(getattr(wheels, f), getattr(whole.wheels, f)), f
    # the angles integrate the rate noise: equal up to the round-off of the sum's order
    np.testing.assert_allclose(wheels.angle, whole.wheels.angle, rtol=0, atol=1e-12)
    for f in ("stamp", "yaw_rate", "specific_force"):
        assert np.array_equal(getattr(imu, f), getattr(whole.imu, f)), f
    other = sample_sensor_streams(traverse, noise, 10, R, G, **kw)
    assert not np.array_equal(other.imu.yaw_rate[:10], whole.imu.yaw_rate[:10])
    assert whole.meta["stream_seeds"]["gyro"] == [9, STREAM_IDS["gyro"]]


def test_message_loss_and_encoder_ticks(traverse):
    noise = SensorNoise.perfect()
    kw = dict(joint_rate_hz=20.0, imu_rate_hz=50.0, end=3600.0)
    full = _streams(traverse, noise, 4, **kw)
    lossy = _streams(traverse, noise, 4, loss_probability=0.2, **kw)
    for a, b, topic in ((full.wheels, lossy.wheels, "joint_states"), (full.imu, lossy.imu, "imu/data")):
        kept = np.isin(a.stamp, b.stamp)
        assert np.array_equal(a.stamp[kept], b.stamp) and kept.sum() == len(b)  # a subset, values unmoved
        assert 1.0 - len(b) / len(a) == pytest.approx(0.2, abs=0.01)
        assert lossy.meta["dropped"][topic] == len(a) - len(b)
    assert np.array_equal(full.imu.yaw_rate[np.isin(full.imu.stamp, lossy.imu.stamp)], lossy.imu.yaw_rate)
    ticks = 1024
    q = 2.0 * math.pi / ticks
    enc = _streams(traverse, noise, 4, encoder_ticks_per_rev=ticks, **kw).wheels
    assert np.allclose(enc.angle / q, np.round(enc.angle / q), atol=1e-6)
    assert np.max(np.abs(enc.angle - full.wheels.angle)) <= q / 2 + 1e-12
    assert np.max(np.abs(enc.angle - full.wheels.angle)) > 0.4 * q


def test_vectorised_gravity_helpers_match_the_scalar_ones():
    rng = np.random.default_rng(0)
    slope, azimuth, psi = rng.uniform(0.0, 0.5, 50), rng.uniform(-4, 4, 50), rng.uniform(-4, 4, 50)
    slope[0] = 0.0
    vector = slope[:, None] * np.stack([np.cos(azimuth), np.sin(azimuth)], axis=-1)
    g = gravity_on_plane(vector, psi, G)
    np.testing.assert_allclose(g, [gravity_in_body(a, b, G, uphill_azimuth=c) for a, b, c in zip(slope, psi, azimuth)], rtol=0, atol=1e-14)
    plain = gravity_on_plane(np.stack([np.zeros(50), slope], axis=-1), psi, G)  # rising towards +Y: Eq. 10's form
    np.testing.assert_allclose(plain, [gravity_in_body(a, b, G) for a, b in zip(slope, psi)], rtol=0, atol=1e-14)
    v, roll, pitch = rng.normal(size=(50, 3)), rng.normal(0, 0.2, 50), rng.normal(0, 0.2, 50)
    roll[0] = pitch[0] = 0.0
    np.testing.assert_allclose(tilted_many(v, roll, pitch), [tilted(a, b, c) for a, b, c in zip(v, roll, pitch)], rtol=0, atol=1e-14)


def test_bad_options_are_refused(traverse):
    from rover_slip_loc.errors import ConfigError

    for kw, text in ((dict(joint_rate_hz=-1.0), "joint_rate_hz"), (dict(imu_rate_hz=5000.0), "imu_rate_hz"),
                     (dict(stamp_jitter_s=-1e-3), "stamp_jitter_s"), (dict(encoder_ticks_per_rev=-2), "encoder_ticks"),
                     (dict(loss_probability=1.0), "loss_probability")):
        with pytest.raises(ConfigError, match=text):
            _streams(traverse, SensorNoise(), 1, **kw)


def test_one_hour_at_50_and_200_hz_is_cheap(traverse):
    import time

    start = time.perf_counter()
    s = _streams(traverse, load_sensor_set("paper"), 1, joint_rate_hz=50.0, imu_rate_hz=200.0, stamp_jitter_s=1e-3, end=3600.0)
    assert len(s.imu) == pytest.approx(720_000, abs=2) and len(s.wheels) == pytest.approx(180_000, abs=2)
    assert time.perf_counter() - start < 10.0  # about 0.3 s on one core


# -- (f) the simulator node at sensor rate -----------------------------------------------------------


def _node_listener(context, name, imu_qos=None):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    node = Node(name, context=context)
    got = {"/clock": [], "joint_states": [], "imu/data": [], "ground_truth/odom": []}
    for topic, cls in (("/clock", Clock), ("joint_states", JointState), ("imu/data", Imu), ("ground_truth/odom", Odometry)):
        node.create_subscription(cls, topic, got[topic].append, imu_qos if (topic == "imu/data" and imu_qos is not None) else qos)
    return node, got


def _stamp(msg) -> float:
    from rover_slip_loc.estimation.inputs import seconds_from_time

    return seconds_from_time(msg.clock if hasattr(msg, "clock") else msg.header.stamp)


def _sensor_node(context, name="simulator", **params):
    from rclpy.parameter import Parameter

    from rover_sim.apps.simulator_node import SimulatorNode

    params = {"joint_states_rate_hz": 10.0, "imu_rate_hz": 40.0, "seed": 3, **params}
    return SimulatorNode(node_name=name, context=context, autostart=False,
                         parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_node_publishes_at_the_sensor_rates(ros_context, spin_until):
    """Stepped (publish_next = one 60 s period): joint_states at 10 Hz and imu/data at 40 Hz in sim
    time, per topic in stamp order, /clock before every later stamp, the truth at every joint stamp
    and every period end (the row there), per-sample IMU covariances; the estimator's integrator
    turns them into period means near the truth."""
    from rclpy.executors import SingleThreadedExecutor

    from rover_slip_loc.estimation.inputs import imu_inputs_from_imu, wheel_inputs_from_joint_state

    sim = _sensor_node(ros_context, stamp_jitter_s=1e-3)
    peer, got = _node_listener(ros_context, "sensor_rate_listener")
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(peer)
    try:
        pubs = (sim.clock_pub, sim.joint_pub, sim.imu_pub, sim.truth_pub)
        spin_until(executor, lambda: all(p.get_subscription_count() >= 1 for p in pubs), what="discovery")
        for _ in range(4):  # periods ending at 0, 60, 120, 180 s; a reader holds 5000 per topic between spins
            assert sim.publish_next()
            spin_until(executor, lambda: all(len(got[k]) == n for k, n in sim.published.items()), timeout_s=30.0, what="the messages")
        assert sim.index == 4
        stamps = {k: np.array([_stamp(m) for m in v]) for k, v in got.items()}
        for k, s in stamps.items():
            assert np.all(np.diff(s) > 0.0), k
        js, imu = stamps["joint_states"], stamps["imu/data"]
        assert len(js) == pytest.approx(10.0 * 180.0, abs=1) and len(imu) == pytest.approx(40.0 * 180.0, abs=1)
        assert np.median(np.diff(js)) == pytest.approx(0.1, abs=2e-3) and np.median(np.diff(imu)) == pytest.approx(0.025, abs=2e-3)
        assert js[-1] <= 180.0 and imu[-1] <= 180.0
        assert np.array_equal(stamps["ground_truth/odom"], np.unique(np.concatenate([js, [0.0, 60.0, 120.0, 180.0]])))
        assert np.array_equal(stamps["/clock"], np.unique(np.concatenate([js, imu, [0.0, 60.0, 120.0, 180.0]])))
        truth = {round(_stamp(m), 9): m for m in got["ground_truth/odom"]}
        tr = sim.trajectory
        assert truth[60.0].pose.pose.position.x == float(tr.x[1]) and truth[60.0].twist.twist.angular.z == float(tr.r[1])
        model = model_state_at(tr, js[100:101])
        assert truth[round(js[100], 9)].pose.pose.position.x == pytest.approx(float(model.x[0]), abs=1e-12)
        m = got["imu/data"][5]
        noise = SensorNoise()
        assert m.orientation_covariance[0] == -1.0
        assert m.angular_velocity_covariance[8] == pytest.approx((noise.yaw_rate_sigma_degps * DEG) ** 2 * 40.0 * 60.0)
        # the messages as the estimator reads them, integrated into its periods
        pi = PeriodIntegrator(T, sensor_timeout_s=120.0, reorder_window_s=0.0)
        merged = sorted([(_stamp(x), 0, x) for x in got["joint_states"]] + [(_stamp(x), 1, x) for x in got["imu/data"]],
                        key=lambda e: e[:2])
        out = []
        for _, kind, msg in merged:
            if kind == 0:
                stamp, rates, steer, torques = wheel_inputs_from_joint_state(msg)
                out += pi.add_wheels(stamp, np.array(msg.position[:6]), rates, steer, torques).measurements
            else:
                stamp, yaw, heading, force = imu_inputs_from_imu(msg)
                out += pi.add_imu(stamp, yaw, force, heading).measurements
        assert [x.stamp for x in out] == [60.0, 120.0]
        sigma = FilterNoise(wheel_rim_sigma=noise.wheel_rim_sigma_mps).wheel_rate_sigma(tr.wheel_rates[1], R)
        assert np.all(np.abs(out[1].wheel_rates - tr.wheel_rates[1]) < 5.0 * sigma)
        assert abs(out[1].yaw_rate - (tr.psi[2] - tr.psi[1]) / T) < 5.0 * noise.yaw_rate_sigma_degps * DEG
    finally:
        executor.shutdown()
        sim.destroy_node()
        peer.destroy_node()


def test_node_timer_ticks_spread_or_batch_the_messages(ros_context):
    """real_time_factor 600: each 10 ms tick advances sim time 6 s and publishes up to it;
    real_time_factor 0: at most SENSOR_BATCH messages per tick, period after period."""
    from rover_sim.apps.simulator_node import SENSOR_BATCH

    sim = _sensor_node(ros_context, real_time_factor=600.0)
    fast = _sensor_node(ros_context, name="simulator_fast")
    try:
        sim._sensor_tick()
        assert sim.index == 1 and 58 <= sim.published["joint_states"] <= 61 and sim._clock_s <= 6.0
        for _ in range(10):
            sim._sensor_tick()
        assert sim.index == 2 and sim._clock_s <= 66.0 and sim.published["joint_states"] == pytest.approx(660, abs=2)
        counts = []
        for _ in range(8):
            fast._sensor_tick()
            counts.append(sum(n for topic, n in fast.published.items() if topic != "/clock"))
        assert np.all(np.diff([0] + counts) <= SENSOR_BATCH) and fast.index >= 2
        assert fast.published["joint_states"] == pytest.approx(10.0 * fast._clock_s, abs=2)
    finally:
        sim.destroy_node()
        fast.destroy_node()


def test_node_window_by_period_cannot_deadlock(ros_context, spin_until):
    """max_in_flight 1, a stand-in estimator that answers when told: period k counts only once
    period k+1 is out (the estimator can close k then), so one answer per period keeps it going."""
    import time

    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from rover_sim.apps.simulator_node import SimulatorNode
    from rclpy.parameter import Parameter

    sim = SimulatorNode(context=ros_context, parameter_overrides=[
        Parameter("joint_states_rate_hz", value=2.0), Parameter("imu_rate_hz", value=4.0), Parameter("max_in_flight", value=1)])
    answers_node = Node("stand_in_estimator", context=ros_context)
    answers = answers_node.create_publisher(Odometry, "odometry/slip_corrected", 1000)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(answers_node)
    peer = None
    try:
        spin_until(executor, lambda: sim.window._subscription.get_publisher_count() >= 1, what="the answers' discovery")
        peer, got = _node_listener(ros_context, "window_listener")
        executor.add_node(peer)
        spin_until(executor, lambda: sim.index >= 2, what="two periods")

        def settle():
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.02)

        settle()
        assert sim.index == 2 and sim.window.in_flight == 1  # period 0 (closable) unanswered: the window is full
        for expected in (3, 4, 5):
            answers.publish(Odometry())
            spin_until(executor, lambda: sim.index >= expected, what=f"period {expected - 1}")
            settle()
            assert sim.index == expected
    finally:
        executor.shutdown()
        sim.destroy_node()
        answers_node.destroy_node()
        if peer is not None:
            peer.destroy_node()


def test_node_best_effort_imu_qos(ros_context, spin_until):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from rover_slip_loc.errors import ConfigError

    sim = _sensor_node(ros_context, imu_qos="best_effort")
    reliable, got_reliable = _node_listener(ros_context, "reliable_listener")
    best_effort = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    best, got_best = _node_listener(ros_context, "best_effort_listener", imu_qos=best_effort)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (sim, reliable, best):
        executor.add_node(n)
    try:
        assert sim.imu_pub.qos_profile == qos_profile_sensor_data
        assert sim.joint_pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        spin_until(executor, lambda: sim.imu_pub.get_subscription_count() >= 1 and sim.joint_pub.get_subscription_count() >= 2,
                   what="discovery")
        for _ in range(10):
            executor.spin_once(timeout_sec=0.02)
        assert sim.imu_pub.get_subscription_count() == 1  # a reliable subscription does not match a best-effort publisher
        sim.index = 1
        sim._load()
        sim._publish_until(2.0)  # a few samples, slowly enough for best effort
        n = sim.published["imu/data"]
        assert 60 <= n <= 81
        spin_until(executor, lambda: len(got_best["imu/data"]) >= n - 5, what="best-effort IMU messages")
        assert got_reliable["imu/data"] == []
    finally:
        executor.shutdown()
        for n in (sim, reliable, best):
            n.destroy_node()
    with pytest.raises(ConfigError, match="imu_qos = 'fast': allowed values are reliable, best_effort"):
        _sensor_node(ros_context, name="simulator_bad_qos", imu_qos="fast")
