"""Benchmark of the main job (issue: ROS pipeline, point 8): the whole `demo` at most 60 s.

Runs `demo` in a fresh process (its own DDS domain, localhost only) and prints its stage
times, and the same for the library-only baseline (the two estimators over the same
measurements, no middleware) timed in this process, as a ratio.

    .venv/bin/python benchmarks/bench_demo.py
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + os.getpid() % 100), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        result = subprocess.run([sys.executable, "-m", "rover_sim.apps.demo", "--out", str(Path(tmp) / "demo")],
                                env=env, capture_output=True, text=True, check=True)
        demo_s = time.perf_counter() - start
    stages = next(line for line in result.stdout.splitlines() if line.startswith("stage times"))

    from rover_slip_loc.physics.config import load_rover, load_soil
    from rover_slip_loc.estimation.estimators import DeadReckoning, SlipCorrectedOdometry
    from rover_sim.world.sensors import SensorNoise, sample_measurements
    from rover_sim.world.traverse import run_traverse

    start = time.perf_counter()
    rover = load_rover()
    truth = run_traverse(rover)
    ms = sample_measurements(truth.trajectory, SensorNoise(), 1, rover.wheel_radius, rover.gravity)
    for estimator in (SlipCorrectedOdometry(rover, load_soil("drift").scaled(0.1), (0.0, 0.0, 0.0)), DeadReckoning(rover, (0.0, 0.0, 0.0))):
        for m in ms:
            estimator.step(m)
    library_s = time.perf_counter() - start
    print(f"demo (whole traverse, {len(ms)} epochs): {demo_s:.1f} s wall incl. start-up (goal <= 60 s)")
    print(f"  {stages}")
    print(f"library only (truth + both estimators, no ROS, no bag, no report): {library_s:.1f} s; demo / library = {demo_s / library_s:.1f}x")


if __name__ == "__main__":
    main()
