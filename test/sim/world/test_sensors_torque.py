"""The drive-torque sensor of rover_sim.world.sensors (motor-current class, ``paper_torque``): off in
``paper``, its noise and scale-factor error as specified, and drawn after every other sensor's
noise so that a seed's other samples do not change when it is switched on."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.config import load_rover
from rover_sim.world.runner import Trajectory
from rover_sim.world.sensors import NOMINAL_WHEEL_RATE, SensorNoise, load_sensor_set, sample_measurements

ROVER = load_rover()
N = 4000
TRUE_TORQUES = np.array([2.3, 2.1, 2.2, 2.0, 1.9, 2.4])  # N m, per wheel, changing with time below


def _straight(with_torques: bool = True) -> Trajectory:
    t = np.arange(N) * 60.0
    z = np.zeros(N)
    speed = NOMINAL_WHEEL_RATE * ROVER.wheel_radius
    torques = TRUE_TORQUES * (1.0 + 0.5 * np.sin(t / 3000.0))[:, None] if with_torques else None
    return Trajectory(t=t, x=speed * t, y=z, psi=z, u=z + speed, v=z, r=z, commanded_speed=z + speed,
                      target_speed=z + speed, wheel_rates=np.full((N, 6), NOMINAL_WHEEL_RATE), steer=np.zeros((N, 6)),
                      slip=np.zeros((N, 6)), sideslip=np.zeros((N, 6)), wheel_torques=torques)


def _sample(noise: SensorNoise, seed: int = 5, trajectory: Trajectory | None = None):
    return sample_measurements(trajectory or _straight(), noise, seed, ROVER.wheel_radius, ROVER.gravity)


def test_the_paper_set_has_no_torque_sensor():
    noise = load_sensor_set("paper")
    assert noise.wheel_torque_sigma_nm is None and not noise.has_wheel_torques
    assert all(m.wheel_torques is None for m in _sample(noise)[:20])
    assert noise.filter_noise().wheel_torque_sigma is None


def test_paper_torque_is_paper_plus_torques():
    paper, torque = load_sensor_set("paper"), load_sensor_set("paper_torque")
    assert dataclasses.replace(torque, wheel_torque_sigma_nm=None, wheel_torque_scale_error=0.0, name="paper") == paper
    assert (torque.wheel_torque_sigma_nm, torque.wheel_torque_scale_error) == (0.3, 0.03)
    filt = torque.filter_noise()
    assert (filt.wheel_torque_sigma, filt.wheel_torque_scale_sigma) == (0.3, 0.03)


def test_torques_are_drawn_after_the_other_sensors():
    """Switching the torques on leaves the seed's wheel rates, yaw rates, specific forces and
    headings as they were, bit for bit (the paper study stays identical)."""
    for base in ("paper", "paper_heading", "paper_gyro_bias"):
        noise = load_sensor_set(base)
        without = _sample(noise)
        with_torques = _sample(dataclasses.replace(noise, wheel_torque_sigma_nm=0.3, wheel_torque_scale_error=0.03))
        for a, b in zip(without, with_torques):
            assert np.array_equal(a.wheel_rates, b.wheel_rates) and np.array_equal(a.specific_force, b.specific_force)
            assert a.yaw_rate == b.yaw_rate and a.heading == b.heading
            assert a.wheel_torques is None and b.wheel_torques.shape == (6,)


def test_torque_noise_and_scale_error_match_the_specification():
    """Sample k carries the torque of the row whose inputs it holds (k - 1), times 1 + e_i, plus
    white noise: the residual's spread is the sigma; over seeds the per-wheel scale error's is
    the scale error's."""
    noise = load_sensor_set("paper_torque")
    trajectory = _straight()
    held = np.concatenate([[0], np.arange(N - 1)])
    true = trajectory.wheel_torques[held]
    ms = _sample(dataclasses.replace(noise, wheel_torque_scale_error=0.0), trajectory=trajectory)
    residual = np.array([m.wheel_torques for m in ms]) - true
    assert np.std(residual) == pytest.approx(0.3, rel=0.05)
    assert np.all(np.abs(residual.mean(axis=0)) < 0.05 * 0.3)
    scales = []
    for seed in range(60):
        measured = np.array([m.wheel_torques for m in _sample(noise, seed, trajectory)])
        scales.append(np.sum(measured * true, axis=0) / np.sum(true * true, axis=0) - 1.0)  # least squares per wheel
    scales = np.array(scales)
    assert np.std(scales) == pytest.approx(0.03, rel=0.15)
    assert abs(np.mean(scales)) < 0.01
    assert np.std(scales[:, 0] - scales[:, 1]) > 0.02  # one constant per wheel, not one for all


def test_seed_reproducible_and_a_trajectory_without_torques_is_refused():
    noise = load_sensor_set("paper_torque")
    a, b = _sample(noise, 3)[:30], _sample(noise, 3)[:30]
    assert all(np.array_equal(x.wheel_torques, y.wheel_torques) for x, y in zip(a, b))
    with pytest.raises(ValueError, match="Trajectory.wheel_torques is None"):
        _sample(noise, trajectory=_straight(with_torques=False))


@pytest.mark.parametrize("key, value, match", [
    ("wheel_torque_sigma_nm", -0.1, r"wheel_torque_sigma_nm = -0.1: allowed range is \[0.0, 100.0\]"),
    ("wheel_torque_sigma_nm", "high", "wheel_torque_sigma_nm = 'high': must be a finite number"),
    ("wheel_torque_scale_error", 0.9, r"wheel_torque_scale_error = 0.9: allowed range is \[0.0, 0.5\]"),
])
def test_bad_torque_keys_are_refused_with_the_allowed_range(tmp_path, key, value, match):
    path = tmp_path / "sets.yaml"
    entries = {"wheel_rim_sigma_mps": 0.0025, "yaw_rate_sigma_degps": 0.01, "tilt_noise_deg": 0.1, "tilt_drift_deg": 0.1,
               "tilt_drift_period_h": 6.0, "wheel_torque_sigma_nm": 0.3, key: value}
    path.write_text(yaml.safe_dump({"x": entries}))
    with pytest.raises(ConfigError, match=match):
        load_sensor_set("x", path)
