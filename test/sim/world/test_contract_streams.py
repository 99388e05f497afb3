"""Issue 19's exactness of the period integration: sensor-rate streams that reproduce the 60 s
contract's period means (rover_sim.world.contract_streams) give the contract's estimates within 5 cm.
Shortened here (20 periods of the demo's epochs); the whole traverse in BENCHMARKS.md."""
from __future__ import annotations

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import SlipCorrectedOdometry
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_sim.world.contract_streams import contract_streams, integrate_streams
from rover_sim.world.sensors import load_sensor_set, sample_measurements
from rover_sim.world.traverse import TraverseConfig, run_traverse

ROVER = load_rover()


@pytest.fixture(scope="module")
def epochs():
    tr = run_traverse(ROVER, TraverseConfig.load(None)).trajectory
    return sample_measurements(tr, load_sensor_set(), 1, ROVER.wheel_radius, ROVER.gravity)[:20]


@pytest.mark.parametrize("joint_hz, imu_hz", [(50.0, 200.0), (10.0, 100.0)])
def test_streams_of_the_contracts_means_give_its_estimates_within_5_cm(epochs, joint_hz, imu_hz):
    periods = integrate_streams(contract_streams(epochs, joint_hz, imu_hz, seed=3), 60.0)
    assert [m.stamp for m in periods] == [m.stamp for m in epochs]
    # the wheel rates up to the boundary angle, interpolated across the kink between two periods'
    # slopes (R3: relative error ~ the rate change x the sample interval / T); the held values up
    # to the straddling sample; the specific force is the period's mean (R5), the contract's its end value
    # The interpolated angle at a boundary between samples a < b < c errs by at most
    # |rate change| (c - a) / 4; c - a <= 1.6 / joint_hz (jitter +-30 %).
    rates = np.array([m.wheel_rates for m in epochs])
    change = np.abs(np.diff(rates, axis=0, prepend=rates[:1], append=rates[-1:]))
    bound = (change[:-1] + change[1:]) * (1.6 / joint_hz) / 4.0 / 60.0 + 1e-12
    # the first period has no angle at its start: its held velocities (R2), the straddling
    # sample at its end holding the next rate over up to one interval
    bound[0] = change[1] * (1.6 / joint_hz) / 60.0 + 1e-12
    assert np.all(np.abs(np.array([m.wheel_rates for m in periods]) - rates) <= bound)
    soil = load_soil("drift")
    a, b = SlipCorrectedOdometry(ROVER, soil, (0.0, 0.0, 0.0)), SlipCorrectedOdometry(ROVER, soil, (0.0, 0.0, 0.0))
    diff = [np.hypot(x.x - y.x, x.y - y.y) for x, y in zip((a.step(m) for m in epochs), (b.step(m) for m in periods))]
    assert max(diff) < 0.05
    assert max(diff) > 0.0  # the streams are not the contract itself (the force is averaged)
