"""`localization_study`: dead reckoning against the model-based slip correction over many seeds
(paper §4, METHOD §6 item 4 and §7).

The reference traverse is simulated once (the ground truth); each seed draws its own sensor
noise and runs both estimators over it. Seeds run in a process pool by default; any
``concurrent.futures.Executor`` can be passed to :func:`run_study` instead — a Dask
distributed ``Client`` offers one through ``client.get_executor()``, which runs a large
campaign on a cluster (see docs/localization.md).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rover_slip_loc.physics.config import Rover, Soil, load_rover, load_soil
from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import DeadReckoning, Estimate, SlipCorrectedOdometry
from rover_slip_loc.physics.rover_model import PAPER, VEHICLE_MODELS, wrap_angle
from rover_sim.sensors import SensorNoise, sample_measurements
from rover_sim.traverse import TraverseRun, run_traverse

METHODS = ("dead_reckoning", "slip_corrected")


@dataclass(frozen=True)
class Mismodel:
    """What the slip-corrected estimator assumes (METHOD §7 default: drift soil 10% off)."""

    assumed_soil: str = "drift"
    soil_error: float = 0.1  # relative: c up, phi and rho down by this fraction

    def soil(self) -> Soil:
        return load_soil(self.assumed_soil).scaled(self.soil_error)


@dataclass
class SeedRun:
    """Both estimators' tracks for one noise seed: arrays (n, 5) of t, x, y, psi, speed."""

    seed: int
    tracks: dict[str, np.ndarray]
    yaw_rates: dict[str, np.ndarray]


def run_seed(truth: TraverseRun, rover: Rover, seed: int, noise: SensorNoise, mismodel: Mismodel) -> SeedRun:
    """Sample the sensors with ``seed`` and run both estimators one measurement at a time."""
    trajectory = truth.trajectory
    measurements = sample_measurements(trajectory, noise, seed, rover.wheel_radius, rover.gravity)
    pose = (float(trajectory.x[0]), float(trajectory.y[0]), float(trajectory.psi[0]))
    estimators = {
        "dead_reckoning": DeadReckoning(rover, pose),
        "slip_corrected": SlipCorrectedOdometry(rover, mismodel.soil(), pose),
    }
    tracks, yaw_rates = {}, {}
    for name, estimator in estimators.items():
        rows: list[Estimate] = [estimator.step(m) for m in measurements]
        tracks[name] = np.array([(e.stamp, e.x, e.y, e.psi, math.hypot(e.u, e.v)) for e in rows])
        yaw_rates[name] = np.array([e.yaw_rate for e in rows])
    return SeedRun(seed, tracks, yaw_rates)


def errors(truth: TraverseRun, track: np.ndarray) -> dict[str, float]:
    """Final position error, RMSE over the run [m] and final heading error [deg]."""
    tr = truth.trajectory
    position_error = np.hypot(track[:, 1] - tr.x, track[:, 2] - tr.y)
    heading_error = math.degrees(wrap_angle(track[-1, 3] - tr.psi[-1]))
    return {
        "final_error_m": float(position_error[-1]),
        "rmse_m": float(np.sqrt(np.mean(position_error**2))),
        "final_heading_error_deg": float(abs(heading_error)),
    }


def summarise(truth: TraverseRun, runs: list[SeedRun]) -> dict:
    """The ``results.json`` structure of the issue (see the module's CLI help)."""
    distance = truth.trajectory.distance
    per_run = [{"seed": r.seed, **{m: errors(truth, r.tracks[m]) for m in METHODS}} for r in runs]
    summary: dict = {}
    for method in METHODS:
        finals = np.array([r[method]["final_error_m"] for r in per_run])
        summary[method] = {
            "final_error_m": {"median": float(np.median(finals)), "p95": float(np.percentile(finals, 95))},
            "final_error_pct_of_distance": {"median": float(100.0 * np.median(finals) / distance)},
        }
    summary["improvement_ratio_median"] = float(
        summary["dead_reckoning"]["final_error_m"]["median"] / max(summary["slip_corrected"]["final_error_m"]["median"], 1e-12)
    )
    tr = truth.trajectory
    return {
        # The world's vehicle model; the slip-corrected estimator always assumes "paper", so
        # "per_wheel" truth is a structural model error on top of the soil error.
        "truth_model": truth.config.vehicle_model,
        "traverse": {
            "length_m": float(distance),
            "duration_h": float(tr.t[-1] / 3600.0),
            "target_reached": bool(truth.target_reached),
            "final_distance_to_target_m": float(truth.final_distance_to_target),
        },
        "runs": per_run,
        "summary": summary,
    }


def run_study(
    seeds: list[int], noise: SensorNoise, mismodel: Mismodel, *, executor: Executor | None = None, rover: Rover | None = None,
    truth_model: str = PAPER,
) -> tuple[TraverseRun, list[SeedRun]]:
    """The truth once, simulated with the vehicle model ``truth_model`` (``paper`` or
    ``per_wheel``), then every seed (in ``executor``, default a process pool of the CPUs)."""
    rover = rover or load_rover()
    truth = run_traverse(rover, vehicle_model=truth_model)
    own = executor is None
    executor = executor or ProcessPoolExecutor()
    try:
        futures = [executor.submit(run_seed, truth, rover, seed, noise, mismodel) for seed in seeds]
        runs = [f.result() for f in futures]
    finally:
        if own:
            executor.shutdown()
    return truth, runs


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line naming what is wrong and what is allowed, exit status 2 (as reproduce)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = _OneLineParser(
        prog="localization_study",
        description="Wheel-odometry/IMU dead reckoning against the model-based slip correction on the reference traverse, over many noise seeds.",
    )
    parser.add_argument("--seeds", type=int, default=20, help="number of noise seeds (default 20)")
    parser.add_argument("--first-seed", type=int, default=1000, help="seeds are first-seed .. first-seed+N-1 (default 1000; seeds < 1000 are kept for tuning)")
    parser.add_argument("--out", type=Path, default=Path("out/localization"), help="output directory (default out/localization)")
    parser.add_argument("--assumed-soil", default="drift", help="soil the slip-corrected estimator assumes (default drift)")
    parser.add_argument("--soil-error", type=float, default=0.1, help="relative mis-modelling of the assumed soil: c up, phi and rho down (default 0.1)")
    parser.add_argument("--slope-noise-deg", type=float, default=0.1, help="white noise of the slope the accelerometer sees [deg] (default 0.1)")
    parser.add_argument("--slope-drift-deg", type=float, default=0.1, help="amplitude of its slow drift [deg] (default 0.1)")
    parser.add_argument("--truth-model", choices=VEHICLE_MODELS, default=PAPER,
                        help="vehicle model of the simulated world (default paper); the slip-corrected estimator "
                             "always assumes paper, so per_wheel adds a structural model error to the soil error")
    parser.add_argument("--workers", type=int, default=None, help="processes in the pool (default: the CPU count)")
    parser.add_argument("--no-figures", action="store_true", help="write results.json only")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: must be at least 1")
    if not -0.9 <= args.soil_error <= 0.9:
        parser.error(f"--soil-error {args.soil_error}: allowed range is [-0.9, 0.9]")
    for name in ("slope_noise_deg", "slope_drift_deg"):
        if not 0.0 <= getattr(args, name) <= 10.0:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)}: allowed range is [0, 10]")
    try:
        load_soil(args.assumed_soil)
    except ConfigError as exc:
        parser.error(f"--assumed-soil: {exc}")
    if args.workers is not None and args.workers < 1:
        parser.error(f"--workers {args.workers}: must be at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    noise = replace(SensorNoise(), tilt_noise_deg=args.slope_noise_deg, tilt_drift_deg=args.slope_drift_deg)
    mismodel = Mismodel(args.assumed_soil, args.soil_error)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        truth, runs = run_study(seeds, noise, mismodel, executor=pool, truth_model=args.truth_model)
    results = summarise(truth, runs)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "study_config.json").write_text(json.dumps({
        "seeds": seeds, "hazard_seed": truth.hazards.seed, "sensor_noise": noise.__dict__,
        "assumed_soil": args.assumed_soil, "soil_error": args.soil_error, "truth_model": args.truth_model,
    }, indent=2) + "\n")
    if not args.no_figures:
        from rover_sim.localization_figures import write_figures

        write_figures(args.out, truth, runs, mismodel, noise)
    s = results["summary"]
    distance = results["traverse"]["length_m"]
    print(f"traverse ({results['truth_model']} truth): {distance:.1f} m in {results['traverse']['duration_h']:.2f} h, target reached: {results['traverse']['target_reached']}")
    print(f"{'method':<16} {'median final error [m]':>24} {'p95 [m]':>9} {'% of distance':>14}")
    for method in METHODS:
        e = s[method]
        print(f"{method:<16} {e['final_error_m']['median']:>24.2f} {e['final_error_m']['p95']:>9.2f} {e['final_error_pct_of_distance']['median']:>14.2f}")
    print(f"improvement ratio (median): {s['improvement_ratio_median']:.2f}  ({len(seeds)} seeds, {time.perf_counter() - started:.1f} s)")
    print(f"results: {args.out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
