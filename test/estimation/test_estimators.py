"""Estimators: exactness without noise, dead reckoning on hard ground, robustness."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.errors import MeasurementError
from rover_slip_loc.estimation.estimators import DeadReckoning, SlipCorrectedOdometry, StaleMeasurementError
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
