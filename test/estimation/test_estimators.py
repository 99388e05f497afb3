"""Estimators: exactness without noise, dead reckoning on hard ground, robustness."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.errors import MeasurementError
from rover_slip_loc.estimation.estimators import DeadReckoning, ImuNoise, Measurement, OdometryUncertainty, SlipCorrectedOdometry, StaleMeasurementError
from rover_slip_loc.physics.quasi_static import kinematic_velocity
from rover_slip_loc.physics.steering import front_rear_turn
from rover_sim.runner import Trajectory
from rover_sim.sensors import SensorNoise, sample_measurements
from rover_sim.traverse import TraverseConfig, run_traverse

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


@pytest.mark.parametrize("cls", ["dead_reckoning", "slip_corrected"])
def test_dropped_repeated_stale_and_bad_measurements(drift_truth, cls):
    ms = sample_measurements(drift_truth.trajectory, SensorNoise(), 7, ROVER.wheel_radius, ROVER.gravity)[:40]
    estimator = DeadReckoning(ROVER, _pose(drift_truth)) if cls == "dead_reckoning" else SlipCorrectedOdometry(ROVER, load_soil("drift"), _pose(drift_truth))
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


# --- covariance and integration, against closed forms ---------------------------------------

PERIOD_S = 60.0


def _measurements(n: int, psi0: float, *, wheel_rate: float, yaw_rate: float = 0.0, heading_offset: float = 0.0, dt: float = PERIOD_S):
    """n noise-free samples dt apart of a rover with all wheels straight at ``wheel_rate`` and a
    constant ``yaw_rate``; the heading sample is the exact heading plus ``heading_offset``."""
    wheels = np.full(6, wheel_rate)
    gravity = np.array([0.0, 0.0, ROVER.gravity])
    return [Measurement(k * dt, wheels, np.zeros(6), yaw_rate, psi0 + yaw_rate * k * dt + heading_offset, gravity) for k in range(n)]


def _heading_variances(n: int, dt: float, imu: ImuNoise) -> list[float]:
    """The heading variance before step 1..n by hand: prediction adds (dt sigma_gyro)^2, the
    update adds the information 1/sigma_heading^2 (information form: 1/P+ = 1/P- + 1/R)."""
    q, r = (dt * imu.yaw_rate_sigma) ** 2, imu.heading_sigma**2
    variances = [r]  # the known initial pose: the heading to one measurement's sigma
    for _ in range(n):
        variances.append(1.0 / (1.0 / (variances[-1] + q) + 1.0 / r))
    return variances


def test_straight_line_covariance_equals_the_hand_derived_one():
    """Straight line at constant speed V, heading psi0, noise-free samples (so the estimate is
    exact). Each step of length L = V dt adds (L sigma_along)^2 along the track t = (cos, sin)
    and L^2 P_psi (the heading variance at the step's start) across it, n = (-sin, cos):
    P_xy(k) = P_xy(0) + sum_j (L sigma_along)^2 t t^T + L^2 P_psi(j) n n^T; no position-heading
    correlation is kept; P_psi follows the scalar Riccati recursion in information form."""
    psi0, steps = math.radians(30.0), 50
    speed = ROVER.v_nominal
    estimator = DeadReckoning(ROVER, (0.0, 0.0, psi0))
    for m in _measurements(steps + 1, psi0, wheel_rate=speed / ROVER.wheel_radius):
        estimate = estimator.step(m)
    assert estimate.x == pytest.approx(speed * steps * PERIOD_S * math.cos(psi0), rel=1e-12)
    imu, uncertainty = ImuNoise(), OdometryUncertainty()
    heading_var = _heading_variances(steps, PERIOD_S, imu)
    length = speed * PERIOD_S
    along = length * math.hypot(uncertainty.speed_sigma_fraction, uncertainty.slip_sigma)
    track, normal = np.array([math.cos(psi0), math.sin(psi0)]), np.array([-math.sin(psi0), math.cos(psi0)])
    expected = np.zeros((3, 3))
    expected[:2, :2] = 1e-8 * np.eye(2) + steps * along**2 * np.outer(track, track) + length**2 * sum(heading_var[:steps]) * np.outer(normal, normal)
    expected[2, 2] = heading_var[steps]
    np.testing.assert_allclose(estimate.covariance, expected, rtol=1e-9, atol=1e-18)


def test_heading_update_is_the_inverse_variance_weighted_mean():
    """One step with a heading sample off by 1 deg: the estimate is the mean of prediction
    (variance P + q) and measurement (variance R) weighted by their inverse variances."""
    imu = ImuNoise()
    psi0, offset = 0.3, math.radians(1.0)
    estimator = DeadReckoning(ROVER, (0.0, 0.0, psi0))
    first, second = _measurements(2, psi0, wheel_rate=0.05, heading_offset=offset)
    estimator.step(dataclasses.replace(first, heading=psi0))
    estimate = estimator.step(second)
    predicted_var = imu.heading_sigma**2 + (PERIOD_S * imu.yaw_rate_sigma) ** 2
    weights = np.array([1.0 / predicted_var, 1.0 / imu.heading_sigma**2])
    expected = (weights @ [psi0, psi0 + offset]) / weights.sum()
    assert estimate.psi == pytest.approx(expected, abs=1e-12)
    assert estimate.covariance[2, 2] == pytest.approx(1.0 / weights.sum(), rel=1e-12)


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
    covariance also allows 5 % slip per metre that this ground does not have, so its normalised
    error is below 1 (expected 0.1^2 / (0.1^2 + 0.05^2) = 0.8). 95 % ellipses cover >= 91 %."""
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
    assert 0.7 < np.mean(across) < 1.3
    assert 0.55 < np.mean(along) < 1.05
    assert np.mean(inside) >= 0.91
