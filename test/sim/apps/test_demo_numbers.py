"""README's demo table, pinned: the final error, RMSE and % of distance that `demo` prints.

`demo` runs simulator -> slip_estimator -> bag_recorder (seed 1, soil 10 % off) and evaluates the
bag; test_pipeline.py checks that the node's output equals the library estimators run on the
same measurements (to 1e-9), so the numbers are computed here without DDS, from the same traverse
and sensor seed, and compared with the README's to half a unit of the digit printed. A change
that moves them must update README.md's table (rerun `.venv/bin/demo`).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import DeadReckoning, SlipCorrectedOdometry
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_sim.world.sensors import SensorNoise, sample_measurements
from rover_sim.world.traverse import run_traverse

DEMO_SEED, DEMO_SOIL_ERROR = 1, 0.1  # `demo`'s defaults (rover_sim/apps/demo.py)
README = {  # method -> (final error [m], RMSE [m], % of distance), README.md "Quick start"
    "dead reckoning": (39.61, 23.63, 9.97),
    "slip corrected": (2.62, 1.94, 0.66),
}


def test_demo_numbers_are_the_readmes():
    rover = load_rover()
    truth = run_traverse(rover).trajectory
    measurements = sample_measurements(truth, SensorNoise(), DEMO_SEED, rover.wheel_radius, rover.gravity)
    estimators = {
        "dead reckoning": DeadReckoning(rover, (0.0, 0.0, 0.0)),
        "slip corrected": SlipCorrectedOdometry(rover, load_soil("drift").scaled(DEMO_SOIL_ERROR), (0.0, 0.0, 0.0)),
    }
    for method, estimator in estimators.items():
        estimates = [estimator.step(m) for m in measurements]
        errors = np.array([math.hypot(e.x - x, e.y - y) for e, x, y in zip(estimates, truth.x, truth.y)])
        final, rmse, percent = README[method]
        assert errors[-1] == pytest.approx(final, abs=5e-3), method
        assert math.sqrt(np.mean(errors**2)) == pytest.approx(rmse, abs=5e-3), method
        assert 100.0 * errors[-1] / truth.distance == pytest.approx(percent, abs=5e-3), method
