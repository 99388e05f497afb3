"""Estimators: exactness without noise, dead reckoning on hard ground, robustness, and the
filter's arithmetic: a closed-form covariance, the gyro/model fusion, no heading without a
heading sensor, a covariance that stays symmetric positive definite, and a Monte-Carlo NEES."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.errors import ConfigError, FilterStepError, MeasurementError
from rover_slip_loc.estimation.estimators import (
    approach_set_point_rate,
    filter_options,
    INITIAL_POSE_SIGMA,
    VELOCITY_FLOOR,
    DeadReckoning,
    Estimate,
    FilterNoise,
    Measurement,
    ModelUncertainty,
    SlipCorrectedOdometry,
    SteeringOdometry,
    StaleMeasurementError,
)
from rover_slip_loc.physics.quasi_static import kinematic_velocity
from rover_slip_loc.physics.steering import front_rear_turn
from rover_sim.world.runner import Trajectory
from rover_sim.world.sensors import SensorNoise, load_sensor_set, sample_measurements
from rover_sim.world.traverse import TraverseConfig, run_traverse

ROVER = load_rover()


@pytest.fixture(scope="module")
def drift_truth():
    cfg = dataclasses.replace(TraverseConfig.load(), max_duration=4 * 3600.0)  # leg, turn and part of the straight
    return run_traverse(ROVER, cfg)


def _final_error(estimator, truth, measurements) -> float:
    for m in measurements:
        estimate = estimator.step(m)
    tr = truth.trajectory
    return math.hypot(estimate.x - tr.x[-1], estimate.y - tr.y[-1])


def _pose(truth):
    tr = truth.trajectory
    return (tr.x[0], tr.y[0], tr.psi[0])


def test_exact_model_without_noise_follows_the_truth(drift_truth):
    ms = sample_measurements(drift_truth.trajectory, SensorNoise.perfect(), 0, ROVER.wheel_radius, ROVER.gravity)
    corrected = _final_error(SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth)), drift_truth, ms)
    dead = _final_error(DeadReckoning(ROVER, _pose(drift_truth)), drift_truth, ms)
    assert corrected < 0.01
    assert dead > 100 * corrected  # the slip is real: ignoring it costs metres


def test_dead_reckoning_matches_truth_on_hard_ground():
    cfg = dataclasses.replace(TraverseConfig.load(), max_duration=2 * 3600.0)
    truth = run_traverse(ROVER, cfg, soil=load_soil("hard"))
    ms = sample_measurements(truth.trajectory, SensorNoise.perfect(), 0, ROVER.wheel_radius, ROVER.gravity)
    error = _final_error(DeadReckoning(ROVER, _pose(truth)), truth, ms)
    assert error < 1e-3 * truth.trajectory.distance


def test_mismodelled_soil_still_beats_dead_reckoning(drift_truth):
    ms = sample_measurements(drift_truth.trajectory, SensorNoise.perfect(), 0, ROVER.wheel_radius, ROVER.gravity)
    corrected = _final_error(SlipCorrectedOdometry(ROVER, load_soil("drift").scaled(0.1), _pose(drift_truth)), drift_truth, ms)
    dead = _final_error(DeadReckoning(ROVER, _pose(drift_truth)), drift_truth, ms)
    assert 0.0 < corrected < dead / 3


def _make(name: str, pose, noise: FilterNoise | None = None, soil=None, **kwargs):
    if name == "dead_reckoning":
        return DeadReckoning(ROVER, pose, noise=noise, **kwargs)
    if name == "steering_odometry":
        return SteeringOdometry(ROVER, pose, noise=noise, **kwargs)
    return SlipCorrectedOdometry(ROVER, soil or load_soil("drift"), pose, noise=noise, **kwargs)


METHODS = ["dead_reckoning", "steering_odometry", "slip_corrected"]


@pytest.mark.parametrize("cls", METHODS)
def test_dropped_repeated_stale_and_bad_measurements(drift_truth, cls):
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 7, ROVER.wheel_radius, ROVER.gravity)[:40]
    estimator = _make(cls, _pose(drift_truth))
    for k, m in enumerate(ms):
        if k % 7 == 3:
            continue  # dropped
        first = estimator.step(m)
        again = estimator.step(m)  # repeated: unchanged
        assert again is first
        for e in (first,):
            assert all(math.isfinite(v) for v in (e.x, e.y, e.psi, e.u, e.v, e.yaw_rate))
            assert np.all(np.isfinite(e.covariance))
    before = estimator.estimate
    with pytest.raises(StaleMeasurementError):
        estimator.step(ms[5])
    bad = dataclasses.replace(ms[-1], stamp=ms[-1].stamp + 60.0, wheel_rates=np.array([np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(MeasurementError, match="wheel_rates"):
        estimator.step(bad)
    with pytest.raises(MeasurementError, match="steer"):
        estimator.step(dataclasses.replace(bad, wheel_rates=ms[-1].wheel_rates, steer=np.zeros(4)))
    assert estimator.estimate is before


def test_covariance_grows_with_distance(drift_truth):
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 3, ROVER.wheel_radius, ROVER.gravity)
    estimator = SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth))
    traces = [np.trace(estimator.step(m).covariance[:2, :2]) for m in ms]
    assert np.all(np.diff(traces) >= -1e-12)
    assert traces[-1] > 10 * traces[1]


def test_reset_returns_to_initial_pose(drift_truth):
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 3, ROVER.wheel_radius, ROVER.gravity)
    estimator = SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth))
    first = [estimator.step(m) for m in ms[:20]][-1]
    estimator.reset()
    again = [estimator.step(m) for m in ms[:20]][-1]
    assert again.x == pytest.approx(first.x, abs=1e-9) and again.y == pytest.approx(first.y, abs=1e-9)


# -- the filter's arithmetic ---------------------------------------------------------------------

DT = 60.0
# The filters' closed forms take each period's rates as measured (white): no rim-speed state.
PER_PERIOD = ModelUncertainty(set_point_change_probability=None)


def _straight_measurements(n: int, rate: float, yaw_rate: float = 0.0, heading=None) -> list[Measurement]:
    force = np.array([0.0, 0.0, ROVER.gravity])
    return [Measurement(k * DT, np.full(6, rate), np.zeros(6), yaw_rate, heading, force) for k in range(n + 1)]


def test_straight_line_covariance_equals_the_hand_derived_one():
    """Dead reckoning on a straight line at heading psi0 with known noise. Along track the
    speed noise (white, sigma_u per period) and the unmodelled-slip bias (sigma_b of the speed)
    add n dt^2 sigma_u^2 + (n dt u sigma_b)^2. Across track, the heading error after k periods is
    dt (e_1 + ... + e_k) (gyro noise e, sigma_g) and the trapezoidal rule integrates it as
    e_cross = dt^2 u sum_k (n - k + 1/2) e_k, so var = dt^4 u^2 sigma_g^2 (n^3/3 - n/12) and
    cov(cross, psi) = dt^3 u sigma_g^2 n^2 / 2; var(psi) = n dt^2 sigma_g^2. The known initial
    pose's tiny variances ride along (position: added; heading: times the lever n dt u), and
    the unmodelled sideslip (white, sigma_b u) adds n dt^2 (sigma_b u)^2 across track."""
    n, rate, psi0 = 40, 0.08, 0.5
    noise, unc = FilterNoise(), PER_PERIOD
    estimator = DeadReckoning(ROVER, (3.0, -2.0, psi0), noise=noise, uncertainty=unc)
    for m in _straight_measurements(n, rate):
        e = estimator.step(m)
    u = ROVER.wheel_radius * rate
    sigma_u = ROVER.wheel_radius * noise.wheel_rim_sigma / ROVER.wheel_radius * rate / noise.nominal_wheel_rate / math.sqrt(6.0)
    sg, sb = noise.gyro_sigma, unc.unmodelled_slip
    s_pos, _, s_psi = INITIAL_POSE_SIGMA
    length = n * DT * u
    along = s_pos**2 + n * DT**2 * (sigma_u**2 + VELOCITY_FLOOR[0] ** 2) + (length * sb) ** 2
    sigma_v = sb * u  # the sideslip dead reckoning does not model, white
    cross = (s_pos**2 + n * DT**2 * (sigma_v**2 + VELOCITY_FLOOR[1] ** 2)
             + DT**4 * u**2 * (sg**2 + VELOCITY_FLOOR[2] ** 2) * (n**3 / 3.0 - n / 12.0) + length**2 * s_psi**2)
    cross_psi = DT**3 * u * (sg**2 + VELOCITY_FLOOR[2] ** 2) * n**2 / 2.0 + length * s_psi**2
    psi = s_psi**2 + n * DT**2 * (sg**2 + VELOCITY_FLOOR[2] ** 2)
    local = np.array([[along, 0.0, 0.0], [0.0, cross, cross_psi], [0.0, cross_psi, psi]])
    c, s = math.cos(psi0), math.sin(psi0)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # (along, cross, psi) -> (x, y, psi)
    np.testing.assert_allclose(e.covariance, rot @ local @ rot.T, rtol=1e-9, atol=1e-15)
    assert e.x == pytest.approx(3.0 + length * c, rel=1e-12) and e.y == pytest.approx(-2.0 + length * s, rel=1e-12)


def test_gyro_and_model_yaw_rates_fuse_by_their_variances(drift_truth):
    """One period in the turn: the published yaw rate is the variance-weighted mean of the
    model's and the gyro's, and its variance the harmonic combination (a scalar Kalman update)."""
    tr = drift_truth.trajectory
    k = int(np.argmax(np.abs(tr.r))) + 5  # in the turn (sample k holds the inputs of row k - 1)
    ms = sample_measurements(tr, SensorNoise.perfect(), 0, ROVER.wheel_radius, ROVER.gravity)
    estimator = SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth), uncertainty=PER_PERIOD)
    for m in ms[:k]:
        estimator.step(m)
    prior = estimator.velocity_prior(ms[k], ms[k - 1], estimator.state[3:])
    bias_cov = estimator.covariance[3:, 3:]
    var_model = prior.noise[2, 2] + prior.bias_jacobian[2] @ bias_cov @ prior.bias_jacobian[2]
    var_gyro = estimator.noise.gyro_sigma**2
    gyro = prior.mean[2] + 3.0 * math.sqrt(var_gyro)  # a gyro reading three sigmas away
    e = estimator.step(dataclasses.replace(ms[k], yaw_rate=gyro))
    expected = (prior.mean[2] / var_model + gyro / var_gyro) / (1.0 / var_model + 1.0 / var_gyro)
    assert abs(prior.mean[2]) > 1e-5  # turning: the model predicts a yaw rate
    assert e.yaw_rate == pytest.approx(expected, rel=1e-9)
    assert e.twist_covariance[2, 2] == pytest.approx(1.0 / (1.0 / var_model + 1.0 / var_gyro), rel=1e-9)
    assert var_model < var_gyro  # in the paper's set the model knows the yaw rate better than the gyro


@pytest.mark.parametrize("cls", METHODS)
def test_no_heading_sensor_means_no_heading_can_influence(drift_truth, cls):
    """Without a heading sensor configured, whatever heading values the measurements carry
    change nothing (bit for bit); with one configured, they do (so this test can fail)."""
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 4, ROVER.wheel_radius, ROVER.gravity)[:60]
    rng = np.random.default_rng(0)
    junk = [dataclasses.replace(m, heading=float(rng.uniform(-math.pi, math.pi))) for m in ms]
    for fused, expect_equal in ((FilterNoise(), True), (FilterNoise(heading_sigma=math.radians(0.1)), False)):
        runs = []
        for series in (ms, junk):
            estimator = _make(cls, _pose(drift_truth), fused)
            runs.append([_step_or_keep(estimator, m) for m in series])
        same = all(a.x == b.x and a.y == b.y and a.psi == b.psi and np.array_equal(a.covariance, b.covariance) for a, b in zip(*runs))
        assert same is expect_equal


def _step_or_keep(estimator, m):
    """The estimate after ``m``: the previous one where the filter refuses the step (random
    headings fused at 0.1 deg can drive the slip model where its balance does not converge)."""
    try:
        return estimator.step(m)
    except FilterStepError:
        return estimator.estimate


@pytest.mark.parametrize("cls", METHODS)
def test_no_commanded_rate_configured_means_no_command_can_influence(drift_truth, cls):
    """Like the heading: without ``commanded_rate_sigma`` the commands the measurements carry
    change nothing (bit for bit); with it, they do."""
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 4, ROVER.wheel_radius, ROVER.gravity)[:60]
    rng = np.random.default_rng(1)
    junk = [dataclasses.replace(m, commanded_wheel_rate=float(rng.uniform(0.0, 0.2))) for m in ms]
    for fused, expect_equal in ((FilterNoise(), True), (FilterNoise(commanded_rate_sigma=0.01), False)):
        runs = []
        for series in (ms, junk):
            estimator = _make(cls, _pose(drift_truth), fused)
            runs.append([estimator.step(m) for m in series])
        same = all(a.x == b.x and a.y == b.y and a.psi == b.psi and np.array_equal(a.covariance, b.covariance) for a, b in zip(*runs))
        assert same is expect_equal


def test_commanded_rate_fuses_with_the_encoders_by_their_variances():
    """The period's rate is the inverse-variance weighted mean of the encoders' mean and the
    command; its relative variance is the parallel sum (closed form)."""
    noise = FilterNoise(commanded_rate_sigma=0.02)
    estimator = DeadReckoning(ROVER, (0.0, 0.0, 0.0), noise=noise, uncertainty=PER_PERIOD)
    encoders = np.array([0.070, 0.080, 0.075, 0.085, 0.078, 0.072])
    m = Measurement(60.0, encoders, np.zeros(6), 0.0, None, np.array([0.0, 0.0, ROVER.gravity]), commanded_wheel_rate=0.081)
    # One call for a batch of two runs: this period with the command and without it.
    both, both_var = estimator.period_wheel_rates([m, dataclasses.replace(m, commanded_wheel_rate=None)])
    rates, rel_var = both[0], both_var[0]
    sigma = noise.wheel_rate_sigma(encoders, ROVER.wheel_radius)
    mean = encoders.mean()
    v_enc = np.sum(sigma**2) / np.sum(encoders) ** 2
    v_cmd = 0.02**2
    expected = (mean / v_enc + 0.081 / v_cmd) / (1.0 / v_enc + 1.0 / v_cmd)
    assert rates.mean() == pytest.approx(expected, rel=1e-12)
    assert np.allclose(rates / rates.mean(), encoders / mean)  # the wheels keep their ratios
    assert rel_var == pytest.approx(1.0 / (1.0 / v_enc + 1.0 / v_cmd), rel=1e-12)
    # Without the command in the measurement: the encoders as measured.
    rates, rel_var = both[1], both_var[1]
    assert np.array_equal(rates, encoders) and rel_var == pytest.approx(v_enc)
    with pytest.raises(MeasurementError, match="commanded_wheel_rate"):
        dataclasses.replace(m, commanded_wheel_rate=math.nan).validate()


def _rim_measurements(rates) -> list[Measurement]:
    force = np.array([0.0, 0.0, ROVER.gravity])
    return [Measurement(k * DT, np.full(6, w), np.zeros(6), 0.0, None, force) for k, w in enumerate(rates)]


def test_held_rim_speed_is_the_mean_of_every_period_and_follows_a_set_point_change():
    """With set-point changes all but excluded, the rim-speed state is the inverse-variance
    mean of all the periods' encoder means so far (closed form: equal variances, so their mean,
    with the variance of one period over N). Its changing mode follows a halving of the rate
    within 30 periods; without a set-point rate it would not."""
    rate, n = 0.08, 40
    wiggle = rate * (1.0 + 0.05 * np.cos(np.arange(n)))  # the encoders' means, period by period
    held = DeadReckoning(ROVER, (0.0, 0.0, 0.0), uncertainty=ModelUncertainty(set_point_change_probability=1e-12))
    for m in _rim_measurements(wiggle):
        held.step(m)
    estimate, sigma = held.bias("rim_speed")
    assert estimate == pytest.approx(ROVER.wheel_radius * np.mean(wiggle), rel=1e-3)
    k = FilterNoise().wheel_rim_sigma / (ROVER.wheel_radius * FilterNoise().nominal_wheel_rate)
    assert sigma == pytest.approx(k * estimate / math.sqrt(6.0 * n), rel=2e-2)
    # The position covariance knows the rate's error is common to every period: the along-track
    # variance is (n dt sigma_rim)^2 (one error for all periods), not n (dt sigma_period)^2.
    assert held.covariance[0, 0] > 0.5 * (n - 1) ** 2 * DT**2 * sigma**2
    step = np.concatenate([np.full(30, rate), np.full(30, 0.5 * rate)])
    for set_point_rate, follows in ((ModelUncertainty.set_point_rate, True), (1e-12, False)):
        uncertainty = ModelUncertainty(set_point_change_probability=0.0001, set_point_rate=set_point_rate)
        estimator = DeadReckoning(ROVER, (0.0, 0.0, 0.0), uncertainty=uncertainty)
        for m in _rim_measurements(step):
            estimator.step(m)
        settled = estimator.bias("rim_speed")[0] / ROVER.wheel_radius
        assert (abs(settled / (0.5 * rate) - 1.0) < 0.05) is follows


@pytest.mark.parametrize("sensor_set", ["paper", "paper_heading", "paper_gyro_bias", "paper_commanded_rate"])
@pytest.mark.parametrize("cls", METHODS)
@pytest.mark.parametrize("change", [None, 0.0001])
def test_covariance_stays_symmetric_positive_definite(drift_truth, cls, sensor_set, change):
    noise = load_sensor_set(sensor_set)
    ms = sample_measurements(drift_truth.trajectory, noise, 5, ROVER.wheel_radius, ROVER.gravity)
    estimator = _make(cls, _pose(drift_truth), noise.filter_noise(), uncertainty=ModelUncertainty(set_point_change_probability=change))
    for m in ms:
        estimator.step(m)
        p = estimator.covariance
        assert np.array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() > 0.0
        assert np.linalg.eigvalsh(estimator.estimate.twist_covariance).min() > 0.0


def test_monte_carlo_nees_of_the_slip_correction_on_a_short_run(drift_truth):
    """40 noise seeds on the first 4 h (leg, turn, straight) with the exact soil: the filter
    then knows every error source's statistics, so the mean NEES must fall in the 95 % band of
    the mean of 40 chi-square variables, position (2 dof) and heading (1 dof), at mid-run and
    at the end. Dead reckoning's heading (integrated gyro) must pass too."""
    from scipy.stats import chi2

    tr = drift_truth.trajectory
    seeds = 40
    exact = ModelUncertainty(soil_error_tolerance=1e-4)  # the soil is exact here
    points = [len(tr.t) // 2, len(tr.t) - 1]
    pos, head, dr_head = [], [], []
    for seed in range(seeds):
        ms = sample_measurements(tr, SensorNoise(), 100 + seed, ROVER.wheel_radius, ROVER.gravity)
        slip = SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth), uncertainty=exact)
        dead = DeadReckoning(ROVER, _pose(drift_truth))
        rows = [(slip.step(m), dead.step(m)) for m in ms]
        for k in points:
            e, d = rows[k]
            err = np.array([e.x - tr.x[k], e.y - tr.y[k]])
            pos.append(err @ np.linalg.solve(e.covariance[:2, :2], err))
            head.append((e.psi - tr.psi[k]) ** 2 / e.covariance[2, 2])
            dr_head.append((d.psi - tr.psi[k]) ** 2 / d.covariance[2, 2])
    for values, dof in ((pos, 2), (head, 1), (dr_head, 1)):
        means = np.array(values).reshape(seeds, len(points)).mean(axis=0)
        low, high = chi2.ppf(0.025, seeds * dof) / seeds, chi2.ppf(0.975, seeds * dof) / seeds
        assert np.all((means > low) & (means < high)), (dof, means, (low, high))


# -- integration and coverage (dead reckoning) ---------------------------------------------------

PERIOD_S = 60.0


def _circle_error(dt: float, duration: float) -> float:
    """Dead reckoning of a circle driven at the kinematic velocity of a 5 deg front-rear turn,
    noise-free, sampled every dt: distance from the exact circle at the end [m]."""
    turn = front_rear_turn(ROVER, math.radians(5.0))
    omega = turn.wheel_rate_ratios(ROVER) * ROVER.v_nominal / ROVER.wheel_radius
    delta = turn.wheel_angles(ROVER)
    u, v, r = kinematic_velocity(ROVER, omega, delta)
    psi0 = 0.4
    estimator = DeadReckoning(ROVER, (0.0, 0.0, psi0))
    steps = int(round(duration / dt))
    gravity = np.array([0.0, 0.0, ROVER.gravity])
    for k in range(steps + 1):
        estimate = estimator.step(Measurement(k * dt, omega, delta, r, psi0 + r * k * dt, gravity))
    psi1 = psi0 + r * duration
    # Body velocity (u, v) constant, heading turning at r: integrate Eq. 11 in closed form.
    x = (u * (math.sin(psi1) - math.sin(psi0)) + v * (math.cos(psi1) - math.cos(psi0))) / r
    y = (-u * (math.cos(psi1) - math.cos(psi0)) + v * (math.sin(psi1) - math.sin(psi0))) / r
    assert estimate.psi == pytest.approx(psi1, abs=1e-12)
    return math.hypot(estimate.x - x, estimate.y - y)


def test_position_integration_on_a_circle_is_second_order():
    """The trapezoidal rule over each period's heading change: on a circle (R_turn ~ 7.7 m,
    ~0.09 rad per 60 s) the end error is O(dt^2): halving the period quarters it."""
    duration = 3600.0
    coarse, fine = _circle_error(PERIOD_S, duration), _circle_error(0.5 * PERIOD_S, duration)
    assert coarse < 0.01  # m (5 mm), after 40 m driven
    assert 3.9 < coarse / fine < 4.1


def test_covariance_covers_the_error_over_seeds():
    """Monte Carlo over 200 fixed noise seeds (0-199): dead reckoning of a 2 h straight drive on
    ground without slip, sensors as METHOD §7. Across the track the error comes from the heading
    alone and the covariance models it fully: the normalised squared error has mean 1
    (chi-square, 1 dof; the mean of 200 is within +-0.1 at 1 sigma). Along the track the
    covariance also holds the unmodelled-slip bias (5 % of the distance) that this ground does
    not have, so its normalised error is about the noise's share of the along-track variance,
    n dt^2 sigma_u^2 / (n dt^2 sigma_u^2 + (5 % of the distance)^2), far below 1: conservative,
    by design (slip is a bias dead reckoning cannot see). 95 % ellipses cover >= 95 %."""
    n, speed, psi0 = 121, ROVER.v_nominal, math.radians(30.0)
    t = np.arange(n) * PERIOD_S
    zeros, straight = np.zeros(n), np.zeros((n, 6))
    truth = Trajectory(t=t, x=speed * t * math.cos(psi0), y=speed * t * math.sin(psi0), psi=np.full(n, psi0),
                       u=np.full(n, speed), v=zeros, r=zeros, commanded_speed=np.full(n, speed), target_speed=np.full(n, speed),
                       wheel_rates=np.full((n, 6), speed / ROVER.wheel_radius), steer=straight, slip=straight, sideslip=straight)
    track, normal = np.array([math.cos(psi0), math.sin(psi0)]), np.array([-math.sin(psi0), math.cos(psi0)])
    across, along, inside = [], [], []
    for seed in range(200):
        estimator = DeadReckoning(ROVER, (0.0, 0.0, psi0))
        for m in sample_measurements(truth, SensorNoise(), seed, ROVER.wheel_radius, ROVER.gravity):
            estimate = estimator.step(m)
        error = np.array([estimate.x - truth.x[-1], estimate.y - truth.y[-1]])
        cov = estimate.covariance[:2, :2]
        across.append((error @ normal) ** 2 / (normal @ cov @ normal))
        along.append((error @ track) ** 2 / (track @ cov @ track))
        inside.append(error @ np.linalg.solve(cov, error) <= 5.991)  # chi-square 2 dof, 95 %
    noise = FilterNoise()
    sigma_u = speed * (noise.wheel_rim_sigma / (ROVER.wheel_radius * noise.nominal_wheel_rate)) / math.sqrt(6.0)
    white, bias = (n - 1) * (PERIOD_S * sigma_u) ** 2, (ModelUncertainty().unmodelled_slip * speed * t[-1]) ** 2
    assert 0.8 < np.mean(across) < 1.2
    # The noise's share is a floor: the heading error (~9 deg after 2 h) shortens the track by
    # L (1 - cos e) ~ 0.4 m on top, a second-order term the linearised covariance leaves out.
    assert 0.7 * white / (white + bias) < np.mean(along) < 0.5
    assert np.mean(inside) >= 0.95


def test_heading_update_is_the_inverse_variance_weighted_mean():
    """With an absolute heading configured, one sample off by 1 deg: the heading estimate is the
    mean of the prediction (its variance from the filter) and the measurement weighted by their
    inverse variances, and the variance their harmonic combination."""
    sigma = math.radians(0.1)
    estimator = DeadReckoning(ROVER, (0.0, 0.0, 0.3), noise=FilterNoise(heading_sigma=sigma))
    first, second = _straight_measurements(1, 0.05)
    estimator.step(first)
    predicted_var = INITIAL_POSE_SIGMA[2] ** 2 + (DT * estimator.noise.gyro_sigma) ** 2 + (DT * VELOCITY_FLOOR[2]) ** 2
    offset = math.radians(1.0)
    e = estimator.step(dataclasses.replace(second, heading=0.3 + offset))
    weights = np.array([1.0 / predicted_var, 1.0 / sigma**2])
    assert e.psi == pytest.approx((weights @ [0.3, 0.3 + offset]) / weights.sum(), abs=1e-12)
    assert e.covariance[2, 2] == pytest.approx(1.0 / weights.sum(), rel=1e-9)


def test_soil_error_bias_covers_a_mismodelled_soil(drift_truth):
    """Perfect sensors, the soil 10 % off (METHOD §7): the whole error is the soil bias, which
    the filter carries as constant bias states of 10 % (1 sigma per parameter). The error then
    sits inside the 99 % ellipse and is not negligible against it (the bias is about 1 sigma)."""
    tr = drift_truth.trajectory
    ms = sample_measurements(tr, SensorNoise.perfect(), 0, ROVER.wheel_radius, ROVER.gravity)
    noise = FilterNoise(wheel_rim_sigma=0.0, tilt_sigma=0.0, tilt_drift_sigma=1e-9)
    estimator = SlipCorrectedOdometry(ROVER, load_soil("drift").scaled(0.1), _pose(drift_truth), noise=noise)
    for m in ms:
        e = estimator.step(m)
    err = np.array([e.x - tr.x[-1], e.y - tr.y[-1]])
    nees = err @ np.linalg.solve(e.covariance[:2, :2], err)
    assert np.hypot(*err) > 0.3  # the soil error costs decimetres over 4 h
    assert 0.2 < nees < 9.21  # chi-square(2) 99 %


@pytest.mark.parametrize("cls", METHODS)
def test_hold_bridges_a_long_gap_without_integrating_stale_rates(drift_truth, cls):
    """After a gap of an hour the pose is held (no stale rates integrated) and its position
    variance has grown by at least (v_max gap)^2 / 2 per axis; the filter goes on from there."""
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 2, ROVER.wheel_radius, ROVER.gravity)
    estimator = _make(cls, _pose(drift_truth))
    for m in ms[:20]:
        before = estimator.step(m)
    late = dataclasses.replace(ms[20], stamp=ms[19].stamp + 3600.0)
    held = estimator.hold(late)
    assert (held.x, held.y, held.psi) == pytest.approx((before.x, before.y, before.psi), abs=1e-12)
    grown = np.diag(held.covariance)[:2] - np.diag(before.covariance)[:2]
    assert np.all(grown > 0.5 * (ROVER.v_max * 3600.0) ** 2)
    assert np.linalg.eigvalsh(estimator.covariance).min() > 0.0
    after = estimator.step(dataclasses.replace(ms[21], stamp=late.stamp + 60.0))
    assert math.hypot(after.x - held.x, after.y - held.y) < 1.0  # one period's drive


def test_tilt_drift_oscillator_rotates_with_the_drift_period():
    """No information over a quarter of the drift's period (``hold``: the biases only evolve):
    the in-phase state hands its value to the quadrature one, negated, exactly (undamped, no
    process noise), and its variance stays the prior's A^2/4."""
    noise = FilterNoise()
    estimator = SlipCorrectedOdometry(ROVER, load_soil("drift"), (0.0, 0.0, 0.0), noise=noise)
    ms = _straight_measurements(1, 0.08)
    estimator.step(ms[0])
    i, q = estimator._bias_index["tilt_x"], estimator._bias_index["tilt_x_quadrature"]
    estimator.state[i], estimator.state[q] = 1e-3, 0.0
    quarter = 0.5 * math.pi * noise.tilt_drift_time  # the period is 2 pi tilt_drift_time
    estimator.hold(dataclasses.replace(ms[1], stamp=ms[0].stamp + quarter))
    assert estimator.state[i] == pytest.approx(0.0, abs=1e-15)
    assert estimator.state[q] == pytest.approx(-1e-3, rel=1e-12)
    amplitude = math.sqrt(2.0) * noise.tilt_drift_sigma
    assert math.sqrt(estimator.covariance[i, i]) == pytest.approx(amplitude / 2.0, rel=1e-9)


@pytest.mark.parametrize("psi", [0.3, 1.4, -2.0])
@pytest.mark.parametrize("direction", [0.0, 0.5 * math.pi, 1.0])
def test_slope_error_maps_to_the_body_as_gravity_in_body_says(psi, direction):
    """A small slope error rising towards ``direction`` changes the body's gravity as the tilt
    biases' mapping predicts (first order, against rover_model.gravity_in_body)."""
    from rover_slip_loc.estimation.estimators import _slope_error_to_body, _tilt_axes
    from rover_slip_loc.physics.rover_model import gravity_in_body

    g, e = ROVER.gravity, 1e-6
    # A slope rising towards `direction` at heading psi is one rising towards +Y at psi - direction + pi/2.
    exact = (gravity_in_body(e, psi - direction + 0.5 * math.pi, g) - gravity_in_body(0.0, psi, g))[:2] / e
    world = np.array([math.cos(direction), math.sin(direction)])
    mapped = (_tilt_axes(np.array([0.0, 0.0, -g])) @ (_slope_error_to_body(psi) @ world))[:2]
    np.testing.assert_allclose(mapped, exact, rtol=1e-5, atol=1e-5)


# -- the covariance is always a covariance ----------------------------------------------------------


def test_the_scalar_update_gives_the_error_covariance_for_any_gain():
    """Joseph's form is the covariance of the posterior error ``(I - K h) e - K n`` for any gain,
    the optimal one and a Schmidt-Kalman gain with a consider state's row zeroed alike; checked
    against the sample covariance of 400,000 drawn errors (an independent computation). The
    short form ``(I - K h) P`` holds for the optimal gain only: it is asymmetric here."""
    from rover_slip_loc.estimation.estimators import _scalar_update

    rng = np.random.default_rng(11)
    a = rng.normal(size=(3, 3))
    p = a @ a.T + 0.1 * np.eye(3)
    h, variance = np.array([1.0, 0.5, -0.3]), 0.2
    for consider in ((), (2,)):
        _, posterior = _scalar_update(np.zeros(3), p, h, 0.0, variance, consider)
        gain = p @ h / (h @ p @ h + variance)
        gain[list(consider)] = 0.0
        e = rng.multivariate_normal(np.zeros(3), p, size=400_000)
        n = rng.normal(0.0, math.sqrt(variance), size=400_000)
        after = e - np.outer(e @ h + n, gain)  # the estimate moves by K (z - h x_hat); the error by -K (h e + n)
        np.testing.assert_allclose(posterior, np.cov(after.T), atol=0.02 * np.abs(p).max())
        np.testing.assert_array_equal(posterior, posterior.T)
        assert np.linalg.eigvalsh(posterior)[0] > 0.0


def test_a_step_that_would_break_the_covariance_is_refused_and_the_estimate_kept(drift_truth, monkeypatch):
    """Whatever produces it, a step whose covariance is not PSD (or not finite) is refused with
    FilterStepError and leaves the filter exactly as it was (state, covariance, IMM modes); the
    next good measurement is then taken as if the refused one had been dropped."""
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 7, ROVER.wheel_radius, ROVER.gravity)[:12]
    reference = SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth))
    for k, m in enumerate(ms):
        if k != 8:
            reference.step(m)
    f = SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth))
    for m in ms[:8]:
        f.step(m)
    state, covariance, estimate, modes = f.state.copy(), f.covariance.copy(), f.estimate, [(x.copy(), p.copy()) for x, p in f._modes]
    advance = f._advance

    def breaking(*args):
        e = advance(*args)
        f.covariance[0, 0] = -1.0  # an indefinite covariance, as the old reversed-wheel step left
        return e

    for broken in (breaking, lambda *args: (_ for _ in ()).throw(FloatingPointError("overflow"))):
        monkeypatch.setattr(f, "_advance", broken)
        with pytest.raises(FilterStepError):
            f.step(ms[8])
        assert f.estimate is estimate
        np.testing.assert_array_equal(f.state, state)
        np.testing.assert_array_equal(f.covariance, covariance)
        for (x, p), (x0, p0) in zip(f._modes, modes):
            np.testing.assert_array_equal(x, x0)
            np.testing.assert_array_equal(p, p0)
    monkeypatch.setattr(f, "_advance", advance)
    for m in ms[9:]:
        f.step(m)
    assert f.estimate.x == pytest.approx(reference.estimate.x, abs=1e-6)
    assert f.estimate.y == pytest.approx(reference.estimate.y, abs=1e-6)


def _identical(a: Estimate, b: Estimate) -> bool:
    scalars = ("stamp", "x", "y", "psi", "u", "v", "yaw_rate")
    return (all(getattr(a, s) == getattr(b, s) for s in scalars) and np.array_equal(a.covariance, b.covariance)
            and np.array_equal(a.twist_covariance, b.twist_covariance) and np.array_equal(a.slip, b.slip))


@pytest.mark.parametrize("cls", METHODS)
@pytest.mark.parametrize("change", [None, 0.0001])
def test_a_preview_gives_the_step_and_leaves_the_filter_as_it_was(drift_truth, cls, change):
    """``preview(m)`` is what ``step(m)`` then gives; previews of parts of each period in between
    (another stamp, noise scaled) change nothing the steps give, bit for bit: state, covariance,
    the IMM's modes, the solvers' warm starts."""
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 8, ROVER.wheel_radius, ROVER.gravity)[:25]
    uncertainty = ModelUncertainty(set_point_change_probability=change)
    plain, previewed = (_make(cls, _pose(drift_truth), uncertainty=uncertainty) for _ in range(2))
    for previous, m in zip([None, *ms], ms):
        if previous is not None:
            for part in (0.25, 0.5, 0.9):
                previewed.preview(dataclasses.replace(m, stamp=previous.stamp + part * (m.stamp - previous.stamp)),
                                  noise_scale=1.0 / part)
            preview = previewed.preview(m)
        step = previewed.step(m)
        assert _identical(plain.step(m), step)
        assert previous is None or _identical(preview, step)
        assert np.array_equal(plain.state, previewed.state) and np.array_equal(plain.covariance, previewed.covariance)


def test_a_preview_of_part_of_a_period_takes_its_white_noise_scaled():
    """Dead reckoning's heading variance grows by ``dt^2 (noise_scale sigma_g^2 + floor)`` over a
    step: affine in ``noise_scale`` with the gyro's variance as slope; a scale below 1 is refused."""
    ms = _straight_measurements(3, 0.08, yaw_rate=0.001)
    estimator = DeadReckoning(ROVER, (0.0, 0.0, 0.0))
    estimator.step(ms[0])
    before = estimator.covariance[2, 2]
    growth = [estimator.preview(ms[1], noise_scale=s).covariance[2, 2] - before for s in (1.0, 2.0, 3.0)]
    dt = ms[1].stamp - ms[0].stamp
    assert growth[2] - growth[1] == pytest.approx(growth[1] - growth[0], rel=1e-9)
    assert growth[1] - growth[0] == pytest.approx(dt**2 * FilterNoise().gyro_sigma**2, rel=1e-9)
    with pytest.raises(ConfigError, match="noise_scale"):
        estimator.preview(ms[1], noise_scale=0.5)
    assert estimator.covariance[2, 2] == before


def test_no_estimator_constant_comes_from_a_scenario():
    """Issue 20 item 4: what the filters assume of the rover's guidance is the node's parameters
    (FILTER_PARAMETERS: the set-point rate too, its default the documented derivation of the
    reference traverse's approach), one source of truth with ModelUncertainty's defaults; the
    rest of ModelUncertainty is the baselines' (documented there). The localization study sets
    the rate from each scenario's guidance (test_localization_study)."""
    assert approach_set_point_rate(40.0 / 3600.0, 20.0) == pytest.approx(ModelUncertainty.set_point_rate, rel=1e-3)
    assert approach_set_point_rate(2 * 40.0 / 3600.0, 20.0) == pytest.approx(4 * approach_set_point_rate(40.0 / 3600.0, 20.0))
    with pytest.raises(ValueError, match="approach radius"):
        approach_set_point_rate(0.01, 0.0)
    values = {"soil_error_tolerance": 0.2, "rim_speed_state": True, "set_point_change_probability": 0.003,
              "set_point_settle_probability": 0.3, "set_point_rate_mps2": 2e-5}
    u = filter_options(values)["uncertainty"]
    assert (u.soil_error_tolerance, u.set_point_change_probability, u.set_point_settle_probability, u.set_point_rate) == (0.2, 0.003, 0.3, 2e-5)
    assert filter_options({**values, "rim_speed_state": False})["uncertainty"].set_point_change_probability is None
    assert filter_options({})["uncertainty"] == ModelUncertainty()
    set_by_node = {"soil_error_tolerance", "set_point_change_probability", "set_point_settle_probability", "set_point_rate"}
    baselines_only = {"unmodelled_slip", "steering_yaw_scale"}  # dead reckoning's and steering odometry's
    assert {f.name for f in dataclasses.fields(ModelUncertainty)} == set_by_node | baselines_only
