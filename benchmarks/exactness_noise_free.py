"""Issue 19's exactness, second case: the simulator's noise-free sensors at sensor rate (its own
streams, integrated by the PeriodIntegrator: rover_sim.sensor_rate_periods) against its
noise-free 60 s output, through the same slip-corrected filter, on the whole reference traverse.

    .venv/bin/python benchmarks/exactness_noise_free.py [--joint-hz 50] [--imu-hz 200]

Prints the largest and final position difference of the estimates (the acceptance: within 5 cm).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from rover_slip_loc.estimation.estimators import SlipCorrectedOdometry  # noqa: E402
from rover_slip_loc.physics.config import load_rover, load_soil  # noqa: E402
from rover_sim.sensor_rate_periods import sensor_rate_measurements  # noqa: E402
from rover_sim.sensors import SensorNoise, sample_measurements  # noqa: E402
from rover_sim.traverse import TraverseConfig, run_traverse  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--joint-hz", type=float, default=50.0)
    ap.add_argument("--imu-hz", type=float, default=200.0)
    args = ap.parse_args(argv)
    rover = load_rover()
    trajectory = run_traverse(rover, TraverseConfig.load(None)).trajectory
    perfect = SensorNoise.perfect()
    epochs = sample_measurements(trajectory, perfect, 1, rover.wheel_radius, rover.gravity)
    started = time.perf_counter()
    periods, record = sensor_rate_measurements(trajectory, perfect, 1, rover.wheel_radius, rover.gravity,
                                               joint_rate_hz=args.joint_hz, imu_rate_hz=args.imu_hz, stamp_jitter_s=0.001)
    wall = time.perf_counter() - started
    soil = load_soil("drift")
    a_filter, b_filter = (SlipCorrectedOdometry(rover, soil, (0.0, 0.0, 0.0)) for _ in range(2))
    a = [a_filter.step(m) for m in epochs]
    b = [b_filter.step(m) for m in periods]
    diff = np.array([np.hypot(x.x - y.x, x.y - y.y) for x, y in zip(a, b, strict=True)])
    print(f"noise-free sensors at {args.joint_hz:g} / {args.imu_hz:g} Hz, {len(periods)} periods integrated in {wall:.0f} s; "
          f"slip-corrected estimates vs the noise-free 60 s output: largest difference {diff.max() * 100:.2f} cm, "
          f"final {diff[-1] * 100:.2f} cm")
    return 0 if diff.max() < 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
