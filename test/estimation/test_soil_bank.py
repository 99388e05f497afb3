"""The soil bank: one soil is the slip-corrected filter, the map's confidence and the residual
evidence move the weights where (and only where) the sensors carry information, the models'
spread enters the covariance, bad input is refused without harm, and the evidence of the
residuals computed analytically agrees with Monte Carlo."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.errors import ConfigError, MeasurementError, StaleMeasurementError
from rover_slip_loc.estimation.estimators import ModelUncertainty, SlipCorrectedOdometry
from rover_slip_loc.estimation.soil_bank import SoilBankOdometry
from rover_slip_loc.estimation.soil_evidence import expected_log_likelihoods, sampled_log_likelihoods
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_sim.studies.soil_evidence import Segment, tilt_error_covariance, perfect_with_torques, segment_truth
from rover_sim.world.sensors import load_sensor_set, sample_measurements
from rover_sim.world.traverse import TraverseConfig, run_traverse

ROVER = load_rover()
NAMES = ("drift", "mixed", "cloddy")
SOILS = {name: load_soil(name) for name in NAMES}
TORQUED = load_sensor_set("paper_torque")  # the paper's sensors + drive torques (0.3 N m, 3 % scale)
ACROSS_15 = Segment("across 15°", 15.0, 0.0)
LEVEL = Segment("level, straight", 0.0, 0.0)
UPHILL_15 = Segment("uphill 15°", 15.0, 90.0)
# A soil that differs from drift in bearing (half the frictional modulus: it sinks deeper and
# resists more), where Table 2's soils share kc, kphi and n.
SOFT = dataclasses.replace(SOILS["drift"], name="soft_drift", kphi=SOILS["drift"].kphi / 2.0)


def uniform(names):
    return lambda x, y: {name: 1.0 / len(names) for name in names}


def confident(name):
    return lambda x, y: {name: 1.0}


def _noisy(tr, seed, sensors=TORQUED):
    return sample_measurements(tr, sensors, seed, ROVER.wheel_radius, ROVER.gravity)


@pytest.fixture(scope="module")
def traverse():
    return run_traverse(ROVER).trajectory  # the flat reference traverse, 11 h


@pytest.fixture(scope="module")
def traverse_start():
    cfg = dataclasses.replace(TraverseConfig.load(), max_duration=2 * 3600.0)  # leg and turn
    return run_traverse(ROVER, cfg).trajectory


@pytest.fixture(scope="module")
def across_drift():
    return segment_truth(ROVER, SOILS["drift"], ACROSS_15, 1.0)


@pytest.fixture(scope="module")
def across_mixed():
    return segment_truth(ROVER, SOILS["mixed"], ACROSS_15, 1.0)


@pytest.fixture(scope="module")
def uphill_mixed():
    return segment_truth(ROVER, SOILS["mixed"], UPHILL_15, 1.0)


@pytest.fixture(scope="module")
def level_soft():
    return segment_truth(ROVER, SOFT, LEVEL, 1.0)


def _pose(tr):
    return (tr.x[0], tr.y[0], tr.psi[0])


def _run(estimator, ms):
    for m in ms:
        e = estimator.step(m)
    return e


@pytest.mark.parametrize("soils, prior", [({"drift": SOILS["drift"]}, None), (SOILS, confident("drift"))],
                         ids=["default map", "three soils, map certain"])
def test_one_soil_is_the_slip_corrected_filter(traverse, soils, prior):
    """The whole flat reference traverse with a uniform map: the bank's estimates equal
    SlipCorrectedOdometry's at every step (with three candidates the others get weight 0 and
    are pruned), with torques measured and a gyro bias state."""
    tr = traverse
    sensors = dataclasses.replace(load_sensor_set("paper_gyro_bias"), wheel_torque_sigma_nm=0.3)
    ms = _noisy(tr, 11, sensors)
    noise = sensors.filter_noise()
    reference = SlipCorrectedOdometry(ROVER, SOILS["drift"], _pose(tr), noise=noise)
    bank = SoilBankOdometry(ROVER, soils, _pose(tr), prior, noise=noise)
    for m in ms:
        a, b = reference.step(m), bank.step(m)
        assert abs(a.x - b.x) <= 1e-9 and abs(a.y - b.y) <= 1e-9 and abs(a.psi - b.psi) <= 1e-12  # [m], [rad]: up to rounding
        n = len(reference.covariance)  # the bank's class indicators (several soils) come after
        np.testing.assert_allclose(bank.covariance[:n, :n], reference.covariance, rtol=1e-12, atol=1e-12)  # up to rounding
        assert not np.any(bank.covariance[:n, n:])
        assert np.max(np.abs(a.twist_covariance - b.twist_covariance)) <= 1e-12
    assert bank.evaluated == ("drift",)
    assert tr.distance > 390.0


def test_confident_map_on_the_true_soil_beats_one_on_a_wrong_soil(uphill_mixed):
    """An hour (40 m) straight up a 15° slope of mixed soil: the soil sets the slip (18 % on
    mixed), so a map certain of the wrong class mis-predicts the speed by percent. Mean final
    error over five noise seeds of the paper sensors."""
    tr = uphill_mixed
    errors = {name: [] for name in NAMES}
    for seed in range(5, 10):
        ms = _noisy(tr, seed)
        for name in NAMES:
            e = _run(SoilBankOdometry(ROVER, SOILS, _pose(tr), confident(name)), ms)
            errors[name].append(math.hypot(e.x - tr.x[-1], e.y - tr.y[-1]))
    mean = {name: float(np.mean(v)) for name, v in errors.items()}
    assert mean["mixed"] < 0.5 * min(mean["drift"], mean["cloddy"]), mean


def test_gyro_identifies_the_soil_across_a_slope_and_not_on_level_ground(across_drift):
    """Across a 15° slope the soils yaw the rover uphill by different rates. With each class's
    parameters known (no soil tolerance) the gyro's residuals pick the true soil within the
    hour from a uniform map; on level ground straight the models agree on r = 0 and the weights
    stay near the map's. With the estimator's 10 % tolerance on each class and the soils 10 %
    mismodelled (METHOD §7), a class plus a soil error can mimic its neighbour: the weights must
    then stay undecided, never confidently wrong (each soil learns its own soil error once
    instead of counting it against itself every period)."""
    exact = ModelUncertainty(soil_error_tolerance=1e-6)
    tr = across_drift
    bank = SoilBankOdometry(ROVER, SOILS, _pose(tr), uniform(NAMES), uncertainty=exact, torque_evidence=False,
                            evidence_length=math.inf)
    _run(bank, _noisy(tr, 2))
    assert bank.weights["drift"] > 0.99, bank.weights
    level = segment_truth(ROVER, SOILS["drift"], LEVEL, 1.0)
    bank = SoilBankOdometry(ROVER, SOILS, _pose(level), uniform(NAMES), uncertainty=exact, torque_evidence=False,
                            evidence_length=math.inf)
    _run(bank, _noisy(level, 2))
    assert all(abs(w - 1.0 / 3.0) < 0.05 for w in bank.weights.values()), bank.weights
    mismodelled = {name: soil.scaled(0.1, name=name) for name, soil in SOILS.items()}
    for seed in (1, 2, 3):
        bank = SoilBankOdometry(ROVER, mismodelled, _pose(tr), uniform(NAMES), evidence_length=math.inf)
        _run(bank, _noisy(tr, seed))
        assert bank.weights["drift"] > 0.2, (seed, bank.weights)


def test_the_bank_gathers_the_evidence_its_residuals_carry(across_drift):
    """With each class's parameters known, no soil's own filter has anything to learn, so the
    evidence the bank gathers over the hour across 15° (its log-evidence, never forgetting) is
    the sum of the period likelihoods of the soils' residuals on the same measurements
    (soil_evidence.sampled_log_likelihoods, made at the prior without the bank's own filters),
    to 10 % (they differ by 6 %). Each soil's filter must share the rim-speed state's estimate: its own copy,
    started at 0, made every soil predict a yaw rate near 0 (16 % off)."""
    exact = ModelUncertainty(soil_error_tolerance=1e-6)
    soils = {"drift": SOILS["drift"], "cloddy": SOILS["cloddy"]}
    ms = _noisy(across_drift, 5, load_sensor_set("paper"))
    bank = SoilBankOdometry(ROVER, soils, _pose(across_drift), uniform(soils), uncertainty=exact, torque_evidence=False,
                            evidence_length=math.inf, prune_below=0.0)
    _run(bank, ms)
    gathered = bank.log_evidence[0] - bank.log_evidence[1]
    reference = SoilBankOdometry(ROVER, soils, _pose(across_drift), uncertainty=exact, torque_evidence=False)
    sampled = sampled_log_likelihoods(reference, ms, ("gyro",))["gyro"]
    assert sampled[0] - sampled[1] > 20.0  # drift's evidence over cloddy in the hour
    assert gathered == pytest.approx(sampled[0] - sampled[1], rel=0.1), (gathered, sampled)


def test_torques_tell_table_2_soils_apart_no_better_than_chance():
    """Table 2's soils share their bearing (kc, kphi, n): on level ground their drive torques
    agree to 0.001 N m, so the expected evidence of the torques for the true soil (mixed) over
    drift is 0 to within 0.1 nats/h either way. With the rim-speed state the torque's Jacobian
    in it must vanish (torques depend on speed ratios only): without that, each soil's residual
    covariance carried its own large rim-speed term and the torques 'preferred' drift by
    16 nats/h, whatever the truth."""
    tr = segment_truth(ROVER, SOILS["mixed"], LEVEL, 1.0)
    soils = {"mixed": SOILS["mixed"], "drift": SOILS["drift"]}
    bank = SoilBankOdometry(ROVER, soils, _pose(tr), noise=TORQUED.filter_noise())
    perfect = sample_measurements(tr, perfect_with_torques(), 0, ROVER.wheel_radius, ROVER.gravity)
    rate = expected_log_likelihoods(bank, perfect, ("torque",))["torque"]
    assert abs(rate[0] - rate[1]) < 0.1, rate


def test_evidence_fades_with_the_distance_even_while_one_soil_runs(level_soft):
    """A soil pruned by old evidence comes back once the rover has driven on: the log-evidence
    decays as exp(-d / L) with the distance d also in periods where only one soil is evaluated
    (level ground: no news, and no other soil to weigh it against)."""
    tr = level_soft
    ms = _noisy(tr, 4, load_sensor_set("paper"))
    bank = SoilBankOdometry(ROVER, SOILS, _pose(tr), uniform(NAMES), torque_evidence=False)
    _run(bank, ms[:2])
    bank.log_evidence = np.array([0.0, -20.0, -20.0])  # drift alone: the others far below prune_below
    distance = 0.0
    for m in ms[2:12]:
        previous = bank.estimate
        e = bank.step(m)
        assert bank.evaluated == ("drift",)
        distance += math.hypot(e.x - previous.x, e.y - previous.y)
    np.testing.assert_allclose(bank.log_evidence[1:], -20.0 * math.exp(-distance / bank.evidence_length), rtol=0.02)
    for m in ms[12:]:  # faded to the threshold: the others are evaluated again
        bank.step(m)
        if len(bank.evaluated) > 1:
            break
    assert set(bank.evaluated) == set(NAMES)


def test_torques_identify_a_soil_of_other_bearing_only_when_on(level_soft):
    """Table 2's soils share their bearing (kc, kphi, n), so their torques hardly differ (the
    evidence table); a soil that sinks deeper needs more torque on level ground, where the gyro
    says nothing: with torques on the bank finds it, with them off — or with no torque noise
    known, as the node's filter parameters have none — the weights stay put."""
    tr = level_soft
    soils = {"drift": SOILS["drift"], "soft_drift": SOFT}
    ms = _noisy(tr, 3)
    noise = TORQUED.filter_noise()
    on = SoilBankOdometry(ROVER, soils, _pose(tr), uniform(soils), noise=noise)
    off = SoilBankOdometry(ROVER, soils, _pose(tr), uniform(soils), noise=noise, torque_evidence=False)
    unknown = SoilBankOdometry(ROVER, soils, _pose(tr), uniform(soils))  # FilterNoise(): no torque sigma
    for bank in (on, off, unknown):
        _run(bank, ms)
    assert on.weights["soft_drift"] > 0.999, on.weights
    assert abs(off.weights["soft_drift"] - 0.5) < 0.05, off.weights
    assert unknown.weights == off.weights


def test_the_models_spread_enters_the_covariance(uphill_mixed):
    """Uniform weights held (no evidence, one soil over the whole run: no forgetting) up a 15°
    slope, where the soils' slips differ by percent and no sensor measures the speed: the final
    position is the mixture of the three single-soil filters', so its variance must follow the
    law of total variance, ``E[Var_i] + Var[E_i]`` (the spread persists: it is not white); and
    one period's mixed prior has the exact mixture covariance ``sum w_i (B_i P B_i^T + Q_i +
    d_i d_i^T)`` of its members."""
    tr = uphill_mixed
    ms = _noisy(tr, 4)
    bank = SoilBankOdometry(ROVER, SOILS, _pose(tr), uniform(NAMES), gyro_evidence=False, torque_evidence=False,
                            evidence_length=math.inf)
    final = _run(bank, ms)
    singles = [_run(SlipCorrectedOdometry(ROVER, SOILS[name], _pose(tr)), ms) for name in NAMES]
    along = [e.y for e in singles]  # uphill is +y
    total = np.mean([e.covariance[1, 1] for e in singles]) + np.var(along)
    assert final.y == pytest.approx(np.mean(along), abs=0.01)
    assert np.var(along) > 0.5 * np.mean([e.covariance[1, 1] for e in singles])  # the spread matters here
    assert final.covariance[1, 1] == pytest.approx(total, rel=0.1), (final.covariance[1, 1], total)
    # One period in detail, at the bank's prior state.
    bank.reset()
    bank.step(ms[0])
    bias, p_full = bank.state[3:].copy(), bank.covariance[3:, 3:].copy()
    p_b = bank.bias_covariance.copy()
    mixed = bank.velocity_prior(ms[1], ms[0], bias)
    members = []
    for name in NAMES:
        single = SlipCorrectedOdometry(ROVER, SOILS[name], _pose(tr))
        single.state[:] = bank.state[:len(single.state)]  # the bank's pose, rim speed and biases
        members.append(single.velocity_prior(ms[1], ms[0], bias[:len(p_b)]))
    mean = sum(p.mean for p in members) / 3.0
    total = sum(p.bias_jacobian @ p_b @ p.bias_jacobian.T + p.noise + np.outer(p.mean - mean, p.mean - mean) for p in members) / 3.0
    np.testing.assert_allclose(mixed.mean, mean, rtol=1e-12, atol=1e-15)
    # The spread of the means is carried by the class indicators, whose covariance is that of
    # the one-hot indicator under the weights: together the exact mixture covariance.
    np.testing.assert_allclose(mixed.bias_jacobian @ p_full @ mixed.bias_jacobian.T + mixed.noise, total, rtol=1e-9, atol=1e-20)
    spread = np.ptp([p.mean[0] for p in members])
    assert spread > math.sqrt(members[0].noise[0, 0])  # the models disagree by more than the rate noise


def test_covariance_stays_symmetric_positive_definite(traverse_start, across_mixed):
    for tr in (traverse_start, across_mixed):
        sensors = dataclasses.replace(load_sensor_set("paper_gyro_bias"), wheel_torque_sigma_nm=0.3)
        bank = SoilBankOdometry(ROVER, SOILS, _pose(tr), uniform(NAMES), noise=sensors.filter_noise())
        for m in _noisy(tr, 6, sensors):
            bank.step(m)
            p = bank.covariance
            assert np.array_equal(p, p.T)
            assert np.linalg.eigvalsh(p).min() > 0.0
            assert np.linalg.eigvalsh(bank.estimate.twist_covariance).min() > 0.0
            assert abs(sum(bank.weights.values()) - 1.0) < 1e-12


def test_bad_input_is_refused_without_harm(across_mixed):
    tr = across_mixed
    ms = _noisy(tr, 7)[:30]
    def off_the_map(x, y):
        raise KeyError(f"({x}, {y}) is outside the map")

    maps = [uniform(NAMES), lambda x, y: {"drift": math.nan}, lambda x, y: {}, lambda x, y: {"basalt": 1.0},
            lambda x, y: {"drift": -1.0, "mixed": 2.0}, off_the_map, lambda x, y: None]
    for n, prior in enumerate(maps):
        bank = SoilBankOdometry(ROVER, SOILS, _pose(tr), prior)
        for k, m in enumerate(ms):
            if k % 7 == 3:
                continue  # dropped: the next period is longer
            e = bank.step(m)
            assert bank.step(m) is e  # repeated stamp: unchanged
            assert all(math.isfinite(v) for v in (e.x, e.y, e.psi, e.u, e.v, e.yaw_rate))
            assert np.all(np.isfinite(bank.covariance)) and all(math.isfinite(w) for w in bank.weights.values())
        assert (bank.map_fallbacks > 0) is (n > 0)  # counted, and only for the bad maps
        before, state = bank.estimate, bank.state.copy()
        with pytest.raises(StaleMeasurementError):
            bank.step(ms[5])
        late = dataclasses.replace(ms[-1], stamp=ms[-1].stamp + 60.0)
        for bad, field in ((dataclasses.replace(late, wheel_torques=np.full(6, np.nan)), "wheel_torques"),
                           (dataclasses.replace(late, wheel_torques=np.zeros(4)), "wheel_torques"),
                           (dataclasses.replace(late, wheel_rates=np.full(6, np.inf)), "wheel_rates")):
            with pytest.raises(MeasurementError, match=field):
                bank.step(bad)
        assert bank.estimate is before and np.array_equal(bank.state, state)
    for kwargs in ({"prune_below": 1.0}, {"evidence_length": 0.0}, {"torque_sigma": -1.0}, {"torque_scale_sigma": 1.0}):
        with pytest.raises(ConfigError):
            SoilBankOdometry(ROVER, SOILS, _pose(tr), **kwargs)
    with pytest.raises(ConfigError):
        SoilBankOdometry(ROVER, {}, _pose(tr))


@pytest.mark.parametrize("case", ["gyro across 15°", "torques, soft soil"])
def test_evidence_analytic_agrees_with_monte_carlo(case, across_drift, level_soft):
    """The expected log-likelihood ratio of the true soil over the alternative, from the
    residual means and variances, against its Monte-Carlo mean over 20 fixed seeds (< 1000)."""
    sensors = TORQUED
    if case.startswith("gyro"):
        tr, soils, channel = across_drift, {"drift": SOILS["drift"], "cloddy": SOILS["cloddy"]}, "gyro"
    else:
        tr, soils, channel = level_soft, {"soft_drift": SOFT, "drift": SOILS["drift"]}, "torque"
    bank = SoilBankOdometry(ROVER, soils, _pose(tr), noise=sensors.filter_noise())
    perfect = sample_measurements(tr, perfect_with_torques(), 0, ROVER.wheel_radius, ROVER.gravity)
    analytic = expected_log_likelihoods(bank, perfect, (channel,), tilt_error_covariance(tr, sensors, ROVER.gravity))[channel]
    analytic_llr = analytic[0] - analytic[1]
    samples = []
    for seed in range(20):
        sampled = sampled_log_likelihoods(bank, _noisy(tr, 200 + seed, sensors), (channel,))[channel]
        samples.append(sampled[0] - sampled[1])
    mean, sem = np.mean(samples), np.std(samples, ddof=1) / math.sqrt(len(samples))
    assert analytic_llr > 5.0  # there is evidence to measure
    assert abs(mean - analytic_llr) < 3.0 * sem + 0.05 * analytic_llr, (analytic_llr, mean, sem)
    assert sem < 0.2 * analytic_llr


def test_the_map_is_looked_up_over_the_position_uncertainty():
    """A boundary at x = 0 between drift (west) and cloddy (east): at a certain position the
    prior is the cell's; with the position uncertain by sigma along x it is the Gauss–Hermite
    expectation of the step, and it tends to the normal CDF's split as sigma grows relative to
    the distance to the boundary (here at 1 sigma: P(cloddy) = 1/6 + 2/3 = 5/6 by the 3-point
    rule, against Phi(1) = 0.841 exactly)."""
    boundary = lambda x, y: {"cloddy": 1.0} if x >= 0.0 else {"drift": 1.0}  # noqa: E731
    bank = SoilBankOdometry(ROVER, {"drift": SOILS["drift"], "cloddy": SOILS["cloddy"]}, (1.0, 0.0, 0.0), boundary)
    certain = dict(zip(bank.names, bank.map_prior(1.0, 0.0)))
    assert certain == {"drift": 0.0, "cloddy": 1.0}
    # sigma_x = 1 m at 1 m from the boundary: only the western node (-sqrt(3) sigma) crosses it.
    spread = dict(zip(bank.names, bank.map_prior(1.0, 0.0, np.diag([1.0, 4.0]))))
    assert spread["cloddy"] == pytest.approx(5.0 / 6.0, abs=1e-12) and spread["drift"] == pytest.approx(1.0 / 6.0, abs=1e-12)
    # Far from the boundary the uncertainty changes nothing; the lookup is symmetric in the axes' order.
    assert dict(zip(bank.names, bank.map_prior(50.0, 0.0, np.diag([1.0, 4.0])))) == {"drift": 0.0, "cloddy": 1.0}
    # Uncertain along y only (parallel to the boundary): the prior stays the cell's.
    along = dict(zip(bank.names, bank.map_prior(1.0, 0.0, np.diag([1e-6, 100.0]))))
    assert along["cloddy"] == pytest.approx(1.0, abs=1e-12)


def test_a_preview_leaves_the_bank_as_it_was(across_drift):
    """Three soils on a uniform map across a slope, the gyro's and the torques' evidence on: a
    preview of part of each period (the evidence, the members' bias filters, the class
    indicators and every member's solver warm start all move in it) changes nothing that the
    steps give, bit for bit; ``preview(m)`` is what ``step(m)`` then gives."""
    tr = across_drift
    ms = _noisy(tr, 4)[:20]
    plain, previewed = (SoilBankOdometry(ROVER, SOILS, _pose(tr), uniform(NAMES)) for _ in range(2))
    for previous, m in zip([None, *ms], ms):
        if previous is not None:
            previewed.preview(dataclasses.replace(m, stamp=0.5 * (previous.stamp + m.stamp)), noise_scale=2.0)
            preview = previewed.preview(m)
        a, b = plain.step(m), previewed.step(m)
        assert (a.x, a.y, a.psi, a.u, a.v, a.yaw_rate) == (b.x, b.y, b.psi, b.u, b.v, b.yaw_rate)
        assert np.array_equal(a.covariance, b.covariance) and np.array_equal(plain.log_evidence, previewed.log_evidence)
        assert plain.weights == previewed.weights
        if previous is not None:
            assert (preview.x, preview.y, preview.psi) == (b.x, b.y, b.psi) and np.array_equal(preview.covariance, b.covariance)
