"""Benchmark of the soil bank's step (issue 13: estimator step <= 5 ms median with the model bank).

Times one ``SoilBankOdometry`` step over the noisy reference traverse (paper truth, the
``paper_torque`` sensor set: the paper's sensors plus drive torques) with the three soils of
Table 2 and different maps, next to the single-soil ``SlipCorrectedOdometry`` step timed in the
same process (the ratio is the cost of the bank):

* uniform map, gyro and torque evidence (no soil is pruned: three balances per step, plus
  the torque sensitivities);
* uniform map, gyro evidence only;
* a 70 % confident map (no pruning either: 15 % is far above the 0.1 % threshold);
* a confident map (99.8 %; the others at 0.1 %, below the threshold: pruned, one balance).

    .venv/bin/python benchmarks/bench_soil_bank.py
"""
from __future__ import annotations

import statistics
import time

from rover_slip_loc.estimation.estimators import SlipCorrectedOdometry
from rover_slip_loc.estimation.soil_bank import SoilBankOdometry
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_sim.world.sensors import load_sensor_set, sample_measurements
from rover_sim.world.traverse import run_traverse

SOILS = ("drift", "mixed", "cloddy")


def median_step_ms(estimators: dict, measurements) -> dict[str, float]:
    """Median step time [ms] of each estimator, stepped in turn on each measurement (the
    machine's load then falls on all alike)."""
    times = {name: [] for name in estimators}
    for m in measurements:
        for name, estimator in estimators.items():
            start = time.perf_counter()
            estimator.step(m)
            times[name].append(time.perf_counter() - start)
    return {name: 1e3 * statistics.median(t[1:]) for name, t in times.items()}  # the first step only initialises


def main() -> None:
    rover = load_rover()
    truth = run_traverse(rover).trajectory
    sensors = load_sensor_set("paper_torque")
    ms = sample_measurements(truth, sensors, 1, rover.wheel_radius, rover.gravity)
    pose = (truth.x[0], truth.y[0], truth.psi[0])
    noise = sensors.filter_noise()
    soils = {name: load_soil(name) for name in SOILS}

    def prior(weights):
        return lambda x, y: dict(zip(SOILS, weights))

    cases = [
        ("3 soils, uniform map, gyro + torques", {"soil_probabilities": prior((1 / 3, 1 / 3, 1 / 3))}),
        ("3 soils, uniform map, gyro only", {"soil_probabilities": prior((1 / 3, 1 / 3, 1 / 3)), "torque_evidence": False}),
        ("3 soils, 70 % map, gyro + torques", {"soil_probabilities": prior((0.7, 0.15, 0.15))}),
        ("3 soils, 99.8 % map (2 pruned)", {"soil_probabilities": prior((0.998, 0.001, 0.001))}),
    ]
    print(f"{len(ms)} steps of 60 s, paper truth, paper_torque sensors; each bank stepped in turn with a "
          f"SlipCorrectedOdometry on drift (the baseline of its ratio)")
    for label, kwargs in cases:
        medians = median_step_ms({"single": SlipCorrectedOdometry(rover, soils["drift"], pose, noise=noise),
                                  "bank": SoilBankOdometry(rover, soils, pose, noise=noise, **kwargs)}, ms)
        bank, single = medians["bank"], medians["single"]
        print(f"SoilBankOdometry, {label + ':':40s} median {bank:.3f} ms  (single {single:.3f} ms: {bank / single:.2f}x; goal <= 5 ms)")


if __name__ == "__main__":
    main()
