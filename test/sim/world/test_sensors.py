"""Sensor noise sample statistics match their specification (METHOD §7) within 5%."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover
from rover_slip_loc.physics.rover_model import gravity_in_body
from rover_sim.world.runner import Trajectory
from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_sim.world.sensors import NOMINAL_WHEEL_RATE, SensorNoise, load_sensor_set, sample_measurements

ROVER = load_rover()
N = 20000


def _straight(rate: float, slope: float = 0.0, n: int = N) -> Trajectory:
    t = np.arange(n) * 60.0
    z = np.zeros(n)
    speed = rate * ROVER.wheel_radius
    return Trajectory(t=t, x=speed * t, y=z, psi=z, u=z + speed, v=z, r=z, commanded_speed=z + speed,
                      target_speed=z + speed, wheel_rates=np.full((n, 6), rate), steer=np.zeros((n, 6)),
                      slip=np.zeros((n, 6)), sideslip=np.zeros((n, 6)), slope=slope)


def _sample(noise: SensorNoise, rate: float = NOMINAL_WHEEL_RATE, slope: float = 0.0, seed: int = 11):
    return sample_measurements(_straight(rate, slope), noise, seed, ROVER.wheel_radius, ROVER.gravity)


@pytest.mark.parametrize("rate", [NOMINAL_WHEEL_RATE, 0.5 * NOMINAL_WHEEL_RATE])
def test_wheel_rate_noise_grows_with_rate(rate):
    ms = _sample(SensorNoise(), rate)
    rim_error = (np.array([m.wheel_rates for m in ms]) - rate) * ROVER.wheel_radius
    expected = 0.0025 * rate / NOMINAL_WHEEL_RATE
    assert np.std(rim_error) == pytest.approx(expected, rel=0.05)
    assert abs(np.mean(rim_error)) < 0.05 * expected


def test_imu_noise_and_no_heading_in_the_paper_set():
    noise = load_sensor_set("paper")
    assert noise == SensorNoise()  # the default everywhere
    ms = _sample(noise)
    yaw = np.array([m.yaw_rate for m in ms])
    assert np.std(yaw) == pytest.approx(math.radians(0.013), rel=0.05)
    assert abs(np.mean(yaw)) < 0.05 * math.radians(0.013)  # no bias
    assert all(m.heading is None for m in ms)
    assert noise.filter_noise().heading_sigma is None and noise.filter_noise().gyro_bias_sigma is None


def test_absolute_heading_option_fixes_every_period():
    noise = load_sensor_set("paper_heading")
    ms = _sample(noise)
    fixes = [m for m in ms if m.heading is not None]
    assert [m.stamp for m in fixes[:3]] == [0.0, noise.heading_period_s, 2 * noise.heading_period_s]
    assert len(fixes) == pytest.approx(N * 60.0 / noise.heading_period_s, abs=1)
    assert np.std([m.heading for m in fixes]) == pytest.approx(math.radians(noise.heading_sigma_deg), rel=0.1)
    assert noise.filter_noise().heading_sigma == pytest.approx(math.radians(noise.heading_sigma_deg))


def test_gyro_bias_is_a_constant_plus_a_random_walk():
    """Over many seeds: the mean error at every time is the constant, and its variance grows
    as the walk's density squared times the time (minus the white noise's share)."""
    noise = dataclasses.replace(load_sensor_set("paper_gyro_bias"), yaw_rate_sigma_degps=0.0)
    degph = math.radians(1.0) / 3600.0
    short = _straight(NOMINAL_WHEEL_RATE, n=500)  # 500 samples: all the test reads
    errors = np.array([[m.yaw_rate for m in sample_measurements(short, noise, s, ROVER.wheel_radius, ROVER.gravity)]
                       for s in range(200)])
    assert np.mean(errors) == pytest.approx(noise.gyro_bias_degph * degph, rel=0.1)
    t_end = 499 * 60.0
    walk = noise.gyro_bias_walk_degph_rth * degph / math.sqrt(3600.0)
    assert np.var(errors[:, -1]) == pytest.approx(walk**2 * t_end, rel=0.25)
    assert np.var(errors[:, 0]) < 1e-3 * walk**2 * t_end  # starts at the constant


def test_sensor_sets_load_and_refuse_bad_input(tmp_path):
    with pytest.raises(UnknownNameError, match="allowed values are paper"):
        load_sensor_set("gps")
    bad = tmp_path / "sets.yaml"
    bad.write_text("x: {wheel_rim_sigma_mps: 0.0025, yaw_rate_sigma_degps: -1, tilt_noise_deg: 0.1, tilt_drift_deg: 0.1, tilt_drift_period_h: 6}\n")
    with pytest.raises(ConfigError, match="yaw_rate_sigma_degps = -1"):
        load_sensor_set("x", bad)
    bad.write_text("x: {wheel_rim_sigma_mps: 0.0025, yaw_rate_sigma_degps: 0.01, tilt_noise_deg: 0.1, tilt_drift_deg: 0.1, tilt_drift_period_h: 6, compass: 1}\n")
    with pytest.raises(ConfigError, match="unknown key.*compass"):
        load_sensor_set("x", bad)


def _slope_seen(ms, psi: float = 0.0) -> np.ndarray:
    """The slope vector (n, 2) [rad] (rising towards world +X, +Y) of the plane whose gravity the
    accelerometer measures at heading ``psi``."""
    g = -np.array([m.specific_force for m in ms])
    slope = np.arctan2(np.hypot(g[:, 0], g[:, 1]), -g[:, 2])
    azimuth = np.arctan2(-g[:, 1], -g[:, 0]) + psi
    return slope[:, None] * np.stack([np.cos(azimuth), np.sin(azimuth)], axis=-1)


def test_the_plane_s_white_tilt_noise_is_on_both_body_axes():
    """On a 5 deg slope: the white roll and pitch errors each have the set's sigma, are
    independent and keep |g| (a rotation)."""
    g_true = gravity_in_body(math.radians(5), 0.0, ROVER.gravity)
    ms = _sample(dataclasses.replace(SensorNoise(), tilt_drift_deg=0.0), slope=math.radians(5))
    roll, pitch = _tilt_errors(ms, g_true)
    for axis in (roll, pitch):
        assert np.std(axis) == pytest.approx(math.radians(0.1), rel=0.05) and abs(np.mean(axis)) < math.radians(0.005)
    assert abs(np.corrcoef(roll, pitch)[0, 1]) < 0.05
    assert np.allclose(np.linalg.norm([m.specific_force for m in ms], axis=1), ROVER.gravity, rtol=1e-13)


def test_the_plane_s_slope_error_drifts_along_a_world_fixed_random_direction():
    """The drift: a slope error of amplitude tilt_drift_deg, slow, along one direction over a
    traverse (the error vector's cross product with its largest value vanishes), fixed in the
    world (the same at another heading), and that direction uniform over seeds (the mean of exp(2 i azimuth) and of exp(i azimuth) near 0)."""
    drift_only = dataclasses.replace(SensorNoise(), tilt_noise_deg=0.0)
    error = _slope_seen(_sample(drift_only, slope=math.radians(5))) - [0.0, math.radians(5)]
    amplitude = np.linalg.norm(error, axis=1)
    assert np.max(amplitude) == pytest.approx(math.radians(0.1), rel=0.05)
    assert np.max(np.abs(np.diff(error, axis=0))) < math.radians(0.01)  # slow
    peak = error[np.argmax(amplitude)] / np.max(amplitude)
    assert np.max(np.abs(error[:, 0] * peak[1] - error[:, 1] * peak[0])) < 1e-4 * math.radians(0.1)  # one direction
    turned = dataclasses.replace(_straight(NOMINAL_WHEEL_RATE, slope=math.radians(5)), psi=np.full(N, 1.0))
    seen = _slope_seen(sample_measurements(turned, drift_only, 11, ROVER.wheel_radius, ROVER.gravity), psi=1.0)
    np.testing.assert_allclose(seen - [0.0, math.radians(5)], error, rtol=0, atol=1e-12)  # world-fixed: the heading does not turn it
    short = _straight(NOMINAL_WHEEL_RATE, n=400)  # 6.7 h: more than one drift period
    azimuths = []
    for seed in range(400):
        ms = sample_measurements(short, drift_only, seed, ROVER.wheel_radius, ROVER.gravity)
        e = _slope_seen(ms)
        k = np.argmax(np.linalg.norm(e, axis=1))
        azimuths.append(math.atan2(e[k, 1], e[k, 0]))
    for harmonic in (1, 2):  # a uniform direction: both circular moments vanish (SE 1 / sqrt(400) = 0.05)
        assert abs(np.mean(np.exp(1j * harmonic * np.array(azimuths)))) < 0.15


def test_seed_reproducible_and_distinct():
    a, b, c = (_sample(SensorNoise(), seed=s)[:50] for s in (1, 1, 2))
    assert all(np.array_equal(x.wheel_rates, y.wheel_rates) for x, y in zip(a, b))
    assert not all(np.array_equal(x.wheel_rates, y.wheel_rates) for x, y in zip(a, c))
    assert np.allclose(np.array([m.specific_force for m in _sample(SensorNoise.perfect())[:3]])[:, 2], ROVER.gravity)


# -- the accelerometer on a terrain (issue 13) ------------------------------------------------------


def _terrain(gravity_body: np.ndarray) -> Trajectory:
    """The straight run of ``_straight`` on a terrain: it records a body-frame gravity per row."""
    return dataclasses.replace(_straight(NOMINAL_WHEEL_RATE), gravity_body=np.tile(gravity_body, (N, 1)), soil=np.full(N, "drift"))


def _tilt_errors(ms, g_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(roll, pitch) rotation angles [rad] that take the true gravity to the measured one, to first
    order: measured - true = roll e_x x g + pitch e_y x g."""
    d = -np.array([m.specific_force for m in ms]) - g_true
    axes = np.array([[0.0, g_true[2]], [-g_true[2], 0.0], [g_true[1], -g_true[0]]])  # (e_x x g, e_y x g)
    return tuple(np.linalg.lstsq(axes, d.T, rcond=None)[0])  # type: ignore[return-value]


def test_the_accelerometer_on_a_terrain_errs_on_both_axes_independently():
    """Roll and pitch errors each follow the tilt law (white sigma, drift amplitude), are
    independent, keep |g|, and their white parts are the plane's draws of the same seed."""
    g_true = gravity_in_body(math.radians(12.0), 0.4, ROVER.gravity, uphill_azimuth=1.9)  # a roll and a pitch
    white = dataclasses.replace(SensorNoise(), tilt_drift_deg=0.0)
    ms = sample_measurements(_terrain(g_true), white, 11, ROVER.wheel_radius, ROVER.gravity)
    roll, pitch = _tilt_errors(ms, g_true)
    for axis in (roll, pitch):
        assert np.std(axis) == pytest.approx(math.radians(0.1), rel=0.05) and abs(np.mean(axis)) < math.radians(0.005)
    assert abs(np.corrcoef(roll, pitch)[0, 1]) < 0.05
    assert np.allclose(np.linalg.norm([m.specific_force for m in ms], axis=1), ROVER.gravity, rtol=1e-13)
    plane = _tilt_errors(_sample(white, slope=0.0), gravity_in_body(0.0, 0.0, ROVER.gravity))  # the plane's of the same seed
    np.testing.assert_allclose(np.array([roll, pitch]), np.array(plane), atol=2e-5)  # to the second order of the extraction (sigma 1.7e-3)
    drift = dataclasses.replace(SensorNoise(), tilt_noise_deg=0.0)
    roll, pitch = _tilt_errors(sample_measurements(_terrain(g_true), drift, 11, ROVER.wheel_radius, ROVER.gravity), g_true)
    for axis in (roll, pitch):
        assert np.max(np.abs(axis)) == pytest.approx(math.radians(0.1), rel=0.05) and np.max(np.abs(np.diff(axis))) < math.radians(0.01)


def test_a_terrain_moves_no_draw_of_the_other_sensors():
    """The roll error has its own stream: the wheel rates, gyro and headings of a seed are the
    same on a terrain as on the plane (so the reference traverse's draws never move)."""
    noise = load_sensor_set("paper_heading")
    plane = sample_measurements(_straight(NOMINAL_WHEEL_RATE), noise, 5, ROVER.wheel_radius, ROVER.gravity)
    terrain = sample_measurements(_terrain(gravity_in_body(0.0, 0.0, ROVER.gravity)), noise, 5, ROVER.wheel_radius, ROVER.gravity)
    for a, b in zip(plane, terrain):
        np.testing.assert_array_equal(a.wheel_rates, b.wheel_rates)
        assert (a.yaw_rate, a.heading) == (b.yaw_rate, b.heading)


def test_commanded_rate_option_adds_a_command_and_leaves_the_other_draws():
    paper, commanded = load_sensor_set("paper"), load_sensor_set("paper_commanded_rate")
    a, b = _sample(paper)[:2000], _sample(commanded)[:2000]
    assert all(m.commanded_wheel_rate is None for m in a)
    assert paper.filter_noise().commanded_rate_sigma is None
    assert all(np.array_equal(x.wheel_rates, y.wheel_rates) and x.yaw_rate == y.yaw_rate for x, y in zip(a, b))
    relative = np.array([m.commanded_wheel_rate for m in b]) / NOMINAL_WHEEL_RATE - 1.0
    assert np.std(relative) == pytest.approx(commanded.commanded_rate_sigma_rel, rel=0.05)
    assert abs(np.mean(relative)) < 0.1 * commanded.commanded_rate_sigma_rel
    assert commanded.filter_noise().commanded_rate_sigma == pytest.approx(commanded.commanded_rate_sigma_rel)
