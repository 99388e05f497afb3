"""Benchmark of the localization study (issue 10: estimator step <= 2 ms, 20-seed study <= 2 min).

Reports the median wall time of one SlipCorrectedOdometry step (the EKF with the quasi-static
balance and its sensitivities, 60 s of propagation) over a whole noisy traverse of the paper
truth with the paper sensor set, next to DeadReckoning and SteeringOdometry steps timed in the
same process (the ratio is the cost of the slip correction), the cost of the step's integrity
guard (issue 18: a transaction with a PSD check, against the same filter's unguarded ``_step``
in the same process), and the wall time of a 20-seed study.

    .venv/bin/python benchmarks/bench_localization.py [--seeds 20]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.estimation.estimators import DeadReckoning, MeasurementBatch, SlipCorrectedOdometry, SteeringOdometry
from rover_sim.world.sensors import load_sensor_set, sample_measurements
from rover_sim.world.traverse import run_traverse


def step_times(estimator, measurements) -> list[float]:
    times = []
    for m in measurements:
        start = time.perf_counter()
        estimator.step(m)
        times.append(time.perf_counter() - start)
    return times[1:]  # the first step only initialises


def guard_cost(make, measurements) -> tuple[float, float]:
    """Median step time [s] of two identical filters stepped alternately on each measurement, one
    bare (``_step``), one guarded (``step``): interleaved, so both see the same machine load."""
    bare, guarded = make(), make()  # bare: the step's equations on the validated batch of one, no transaction
    times: tuple[list[float], list[float]] = ([], [])
    for m in measurements:
        for k, step in enumerate((lambda m: bare._step(MeasurementBatch.of([m])), guarded.step)):
            start = time.perf_counter()
            step(m)
            times[k].append(time.perf_counter() - start)
    return statistics.median(times[0][1:]), statistics.median(times[1][1:])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    rover = load_rover()
    truth = run_traverse(rover)
    sensors = load_sensor_set("paper")
    ms = sample_measurements(truth.trajectory, sensors, 1, rover.wheel_radius, rover.gravity)
    pose = (truth.trajectory.x[0], truth.trajectory.y[0], truth.trajectory.psi[0])
    noise = sensors.filter_noise()
    corrected = statistics.median(step_times(SlipCorrectedOdometry(rover, load_soil("drift").scaled(0.1), pose, noise=noise), ms))
    dead = statistics.median(step_times(DeadReckoning(rover, pose, noise=noise), ms))
    steering = statistics.median(step_times(SteeringOdometry(rover, pose, noise=noise), ms))
    print(f"SlipCorrectedOdometry step (60 s): median {corrected * 1e3:.3f} ms  (goal <= 2 ms)")
    print(f"DeadReckoning step (60 s):         median {dead * 1e3:.3f} ms  (ratio {corrected / dead:.1f}x)")
    print(f"SteeringOdometry step (60 s):      median {steering * 1e3:.3f} ms")
    bare, guard = guard_cost(lambda: SlipCorrectedOdometry(rover, load_soil("drift").scaled(0.1), pose, noise=noise), ms)
    print(f"integrity guard: SlipCorrectedOdometry step {guard * 1e3:.3f} ms guarded, {bare * 1e3:.3f} ms bare "
          f"(+{(guard - bare) * 1e6:.0f} us, {guard / bare:.3f}x)")
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "rover_sim.studies.localization_study", "--seeds", str(args.seeds), "--out", out], check=True, stdout=subprocess.DEVNULL)
        print(f"localization_study --seeds {args.seeds}: {time.perf_counter() - start:.1f} s wall (goal <= 120 s)")


if __name__ == "__main__":
    main()
