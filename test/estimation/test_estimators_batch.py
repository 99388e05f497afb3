"""A batch of filters (issue 20, item 3): B runs stepped together are the same B runs stepped one
at a time, to 1e-9, for every estimator and option; a batch refuses and validates as one."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rover_slip_loc.errors import ConfigError, FilterStepError, MeasurementError
from rover_slip_loc.estimation.estimators import (DeadReckoning, FilterNoise, ModelUncertainty, SlipCorrectedOdometry,
                                                  SteeringOdometry)
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_sim.world.sensors import load_sensor_set, sample_measurements
from rover_sim.world.traverse import TraverseConfig, run_traverse

ROVER = load_rover()
SEEDS = (11, 12, 13)  # tuning seeds (< 1000): this is arithmetic, not accuracy
SOIL = load_soil("drift")


@pytest.fixture(scope="module")
def streams():
    """Three noise seeds' measurements of the first two hours of the reference traverse (its
    turn included), every third period of seed 12 carrying a heading fix and a commanded rate."""
    cfg = dataclasses.replace(TraverseConfig.load(), max_duration=2.5 * 3600.0)
    truth = run_traverse(ROVER, cfg)
    noise = load_sensor_set("paper")
    runs = [sample_measurements(truth.trajectory, noise, seed, ROVER.wheel_radius, ROVER.gravity) for seed in SEEDS]
    runs[1] = [dataclasses.replace(m, heading=m.heading if m.heading is not None else float(truth.trajectory.psi[k]) + 1e-3,
                                   commanded_wheel_rate=float(np.mean(m.wheel_rates)) * 1.01) if k % 3 == 0 else m
               for k, m in enumerate(runs[1])]
    tr = truth.trajectory
    return (float(tr.x[0]), float(tr.y[0]), float(tr.psi[0])), runs


OPTIONS = {
    "rim-speed IMM": ({}, {}),
    "no rim-speed state, commanded rate, heading, gyro bias": (
        {"commanded_rate_sigma": 0.02, "heading_sigma": 1e-3, "gyro_bias_sigma": 1e-5, "gyro_bias_walk": 1e-8},
        {"set_point_change_probability": None}),
    "Gauss-Markov tilt": ({"tilt_drift_model": "gauss_markov"}, {}),
}


CASES = {f"{kind}, {name}": (kind, options) for kind in ("dead_reckoning", "steering_odometry", "slip_corrected")
         for name, options in OPTIONS.items() if kind == "slip_corrected" or "tilt_drift_model" not in options[0]}


@pytest.mark.parametrize("kind, options", CASES.values(), ids=CASES.keys())
def test_a_batch_equals_its_runs_stepped_one_at_a_time(streams, kind, options):
    """Each run with its own soil, initial pose, soil tolerance and set-point rate, and its own
    length: the shorter runs leave the batch (keep_runs) after their last period."""
    pose, runs = streams
    noise = FilterNoise(**options[0])
    uncertainties = [ModelUncertainty(**options[1], soil_error_tolerance=t, set_point_rate=r)
                     for t, r in ((0.1, 6.17e-6), (0.05, 2e-5), (0.2, 1e-6))]
    # Run 1's heading fixes are of the truth's heading: only its position is moved.
    poses = np.array(pose) + np.array([[0.0, 0.0, 0.2], [10.0, -5.0, 0.0], [-20.0, 7.0, -1.0]])
    lengths = [len(runs[0]), len(runs[0]) - 12, len(runs[0]) - 5]  # the middle run leaves first
    soils = [SOIL.scaled(s) for s in (0.1, -0.05, 0.03)]
    if kind == "slip_corrected":
        batch = SlipCorrectedOdometry(ROVER, soils, poses, noise=noise, uncertainty=uncertainties)
        alone = [SlipCorrectedOdometry(ROVER, soil, p, noise=noise, uncertainty=u) for soil, p, u in zip(soils, poses, uncertainties)]
    else:
        cls = DeadReckoning if kind == "dead_reckoning" else SteeringOdometry
        batch = cls(ROVER, poses, noise=noise, uncertainty=uncertainties, batch=len(runs))
        alone = [cls(ROVER, p, noise=noise, uncertainty=u) for p, u in zip(poses, uncertainties)]
    assert batch.batch == len(runs) and all(a.batch == 1 for a in alone)
    members = list(range(len(runs)))  # the original run of each row of the batch
    for k, period in enumerate(zip(*runs)):
        if any(lengths[r] <= k for r in members):
            batch.keep_runs([i for i, r in enumerate(members) if lengths[r] > k])
            members = [r for r in members if lengths[r] > k]
        together = batch.step_batch([period[r] for r in members])
        for b, r in enumerate(members):
            f, m = alone[r], period[r]
            e = f.step(m)
            got = together[b]
            np.testing.assert_allclose([got.x, got.y, got.psi, got.u, got.v, got.yaw_rate], [e.x, e.y, e.psi, e.u, e.v, e.yaw_rate],
                                       rtol=1e-9, atol=1e-12, err_msg=f"run {r}, period {k}")
            np.testing.assert_allclose(batch.states[b], f.state, rtol=1e-9, atol=1e-12)
            scale = np.abs(f.covariance).max()
            np.testing.assert_allclose(batch.covariances[b], f.covariance, rtol=1e-9, atol=1e-9 * scale)
            np.testing.assert_allclose(got.twist_covariance, e.twist_covariance, rtol=1e-9, atol=1e-9 * np.abs(e.twist_covariance).max())
            assert got.stamp == e.stamp
        if k == min(lengths) - 1:  # the runs differ (other noise, soils, poses): equality is not that of one run copied
            assert len({round(e.x, 6) for e in batch.estimates}) == len(runs)
    assert members == [0]


def test_a_batch_s_runs_share_all_but_their_pose_soil_tolerance_and_set_point_rate(streams):
    """Runs that differ in another uncertainty, a pose of the wrong shape, a bad keep_runs: a
    ConfigError naming what is wrong and what is allowed."""
    pose, _ = streams
    with pytest.raises(ConfigError, match="uncertainty.unmodelled_slip: the runs of a batch share it.*soil_error_tolerance, set_point_rate"):
        DeadReckoning(ROVER, pose, uncertainty=[ModelUncertainty(), ModelUncertainty(unmodelled_slip=0.1)], batch=2)
    with pytest.raises(ConfigError, match="uncertainty: 1 given for a batch of 2 runs"):
        DeadReckoning(ROVER, pose, uncertainty=[ModelUncertainty()], batch=2)
    with pytest.raises(ConfigError, match=r"initial_pose of shape \(2, 3\).*one per run \(3, 3\)"):
        DeadReckoning(ROVER, np.zeros((2, 3)), batch=3)
    f = DeadReckoning(ROVER, pose, batch=3)
    for bad in ([], [0, 0], [3]):
        with pytest.raises(ConfigError, match=r"keep_runs.*distinct run indices in \[0, 3\)"):
            f.keep_runs(bad)


def test_a_batch_validates_as_one_and_names_the_run(streams):
    pose, runs = streams
    f = DeadReckoning(ROVER, pose, batch=3)
    first = [run[0] for run in runs]
    with pytest.raises(MeasurementError, match="2 measurements for a batch of 3 runs"):
        f.step_batch(first[:2])
    bad = [first[0], dataclasses.replace(first[1], yaw_rate=float("nan")), first[2]]
    with pytest.raises(MeasurementError, match=r"run 1: yaw_rate = nan is not finite"):
        f.step_batch(bad)
    with pytest.raises(MeasurementError, match="share one stamp"):
        f.step_batch([first[0], dataclasses.replace(first[1], stamp=first[1].stamp + 1.0), first[2]])
    assert all(e.stamp != e.stamp for e in f.estimates)  # untouched: still before the first measurement (NaN stamps)
    with pytest.raises(ConfigError, match="batch of one"):
        f.step(first[0])
    with pytest.raises(ConfigError, match="batch of one"):
        _ = f.state
    with pytest.raises(ConfigError, match="batch = 0"):
        DeadReckoning(ROVER, pose, batch=0)


def test_a_step_refused_for_one_run_is_refused_for_the_batch(streams, monkeypatch):
    """The runs share their stamps, so a step one run cannot take no run takes: every run keeps
    its state and estimate, and the error names the run."""
    pose, runs = streams
    soils = [SOIL.scaled(s) for s in (0.1, -0.05, 0.03)]
    f = SlipCorrectedOdometry(ROVER, soils, pose)
    for period in list(zip(*runs))[:5]:
        f.step_batch(period)
    states, covariances, estimates = f.states.copy(), f.covariances.copy(), f.estimates
    original = type(f).check

    def refuse_run_1(self, es):
        return {**original(self, es), 1: "a test's refusal"}

    monkeypatch.setattr(type(f), "check", refuse_run_1)
    with pytest.raises(FilterStepError, match="run 1: a test's refusal"):
        f.step_batch(list(zip(*runs))[5])
    assert np.array_equal(f.states, states) and np.array_equal(f.covariances, covariances)
    assert [e.stamp for e in f.estimates] == [e.stamp for e in estimates]
    assert all(s.warm_start()[1] is None for s in f.solvers)  # the solvers start afresh, as a refused single step's
    monkeypatch.setattr(type(f), "check", original)
    again = f.step_batch(list(zip(*runs))[5])  # the same period, now taken, bridged from the last one taken
    assert all(e.stamp == runs[0][5].stamp for e in again)
