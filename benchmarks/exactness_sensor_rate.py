"""Issue 19's exactness of the period integration on the whole reference traverse, through the
same slip-corrected filter:

* default: sensor-rate streams that reproduce the 60 s contract's period means
  (rover_sim.world.contract_streams) against the contract itself (seed 1 for the sensor noise of the
  epochs, the demo's; seed 3 for the stream stamps);
* ``--noise-free``: the simulator's noise-free sensors at sensor rate (its own streams,
  rover_sim.world.sensor_rate_periods) against its noise-free 60 s output.

    .venv/bin/python benchmarks/exactness_sensor_rate.py [--noise-free] [--joint-hz 50] [--imu-hz 200] [--epochs 0]

Prints the periods, the wall time and the largest and final position difference of the
estimates (the acceptance: within 5 cm over the whole run).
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
from rover_sim.world.contract_streams import contract_streams, integrate_streams  # noqa: E402
from rover_sim.world.sensor_rate_periods import sensor_rate_measurements  # noqa: E402
from rover_sim.world.sensors import SensorNoise, load_sensor_set, sample_measurements  # noqa: E402
from rover_sim.world.traverse import TraverseConfig, run_traverse  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--joint-hz", type=float, default=50.0)
    ap.add_argument("--imu-hz", type=float, default=200.0)
    ap.add_argument("--epochs", type=int, default=0, help="the first N epochs only (0: the whole traverse; not with --noise-free)")
    ap.add_argument("--noise-free", action="store_true", help="the simulator's noise-free sensors at sensor rate")
    args = ap.parse_args(argv)
    rover = load_rover()
    trajectory = run_traverse(rover, TraverseConfig.load(None)).trajectory
    started = time.perf_counter()
    if args.noise_free:
        perfect = SensorNoise.perfect()
        epochs = sample_measurements(trajectory, perfect, 1, rover.wheel_radius, rover.gravity)
        periods, _ = sensor_rate_measurements(trajectory, perfect, 1, rover.wheel_radius, rover.gravity,
                                              joint_rate_hz=args.joint_hz, imu_rate_hz=args.imu_hz, stamp_jitter_s=0.001)
        case = "the noise-free simulator at sensor rate vs its noise-free 60 s output"
    else:
        epochs = sample_measurements(trajectory, load_sensor_set(), 1, rover.wheel_radius, rover.gravity)
        epochs = epochs[:args.epochs] if args.epochs else epochs
        streams = contract_streams(epochs, args.joint_hz, args.imu_hz, seed=3)
        periods = integrate_streams(streams, 60.0)
        case = f"streams of the contract's means ({len(streams.wheels) + len(streams.imu)} samples) vs the 60 s contract"
    wall = time.perf_counter() - started
    soil = load_soil("drift")
    on_epochs, on_periods = (SlipCorrectedOdometry(rover, soil, (0.0, 0.0, 0.0)) for _ in range(2))
    a = [on_epochs.step(m) for m in epochs]
    b = [on_periods.step(m) for m in periods]
    if [e.stamp for e in a] != [e.stamp for e in b]:
        print(f"periods differ: {len(b)} from the streams, {len(a)} epochs")
        return 1
    diff = np.array([np.hypot(x.x - y.x, x.y - y.y) for x, y in zip(a, b)])
    print(f"{case}: {len(periods)} periods at {args.joint_hz:g} / {args.imu_hz:g} Hz integrated in {wall:.0f} s; "
          f"slip-corrected estimates: largest difference {diff.max() * 100:.2f} cm, final {diff[-1] * 100:.2f} cm")
    return 0 if diff.max() < 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
