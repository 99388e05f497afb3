"""Error budget of the soil bank on a terrain world (issue 13 analysis): what the map lookup
costs, and what the sensors alone allow.

Runs :class:`SoilBankOdometry` over the world's soils (exact by default: ``--soil-error 0``,
tolerance ``--soil-tolerance 0.01``), always assuming the ``paper`` sensor specification, with
two priors: the world's **true map** looked up at the estimated position (the study's
``--soil-map truth``), and the **oracle**: the true soil at the true position of each period's
start, probability 1. The oracle cannot feed a position error back into the soil, so it bounds
what any map lookup can reach with these sensors. The oracle then runs on sensors with one error
source at a time switched off (the draws of the other sources of a seed stay bit-identical:
rover_sim.world.sensors.sample_measurements draws in a fixed order). The final position error is
split into along-track and cross-track (relative to the truth's final heading). Usage
(development seeds only):

    .venv/bin/python tools/world_error_budget.py --world slopes --first-seed 0 --seeds 20
"""
from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from rover_slip_loc.estimation.estimators import ModelUncertainty
from rover_slip_loc.estimation.soil_bank import SoilBankOdometry
from rover_slip_loc.physics.config import load_rover
from rover_sim.studies.localization_study import Mismodel
from rover_sim.world.orbital_map import truth_soil_map
from rover_sim.world.sensors import load_sensor_set, sample_measurements
from rover_sim.world.world_traverse import run_world
from rover_sim.world.worlds import load_world

SOURCES = {  # error source -> the SensorNoise fields that switch it off
    "wheel": ("wheel_rim_sigma_mps",),
    "gyro": ("yaw_rate_sigma_degps",),
    "tilt noise": ("tilt_noise_deg",),
    "tilt drift": ("tilt_drift_deg",),
}


class _TruePositionSoil:
    """The oracle prior: ignores the estimate's position and names the true soil under the rover
    at the start of the period being estimated (``period`` is set before each step)."""

    def __init__(self, world, trajectory) -> None:
        self.soils = [world.soil_at(x, y) for x, y in zip(trajectory.x, trajectory.y)]
        self.period = 0

    def __call__(self, x: float, y: float) -> dict[str, float]:
        return {self.soils[max(self.period - 1, 0)]: 1.0}


def run_one(world_name: str, truth, rover, seed: int, prior_kind: str, off: tuple[str, ...], soil_error: float,
            soil_tolerance: float) -> tuple[float, float, float]:
    """Final (along, cross) error [m] and heading error [deg] of the bank on ``prior_kind``
    (``map`` or ``oracle``) with the sensor fields ``off`` at 0."""
    world = load_world(world_name)
    noise = load_sensor_set("paper")
    tr = truth.trajectory
    measurements = sample_measurements(tr, replace(noise, **{k: 0.0 for k in off}), seed, rover.wheel_radius, rover.gravity)
    mismodel = Mismodel(world.assumed_soil, soil_error)
    soils = {name: mismodel.soil(seed, name) for name in sorted(set(world.class_names))}
    oracle = _TruePositionSoil(world, tr)
    prior = oracle if prior_kind == "oracle" else truth_soil_map(world.soil_grid, world.class_names, world.resolution,
                                                                  world.origin).soil_probabilities
    bank = SoilBankOdometry(rover, soils, (tr.x[0], tr.y[0], tr.psi[0]), prior, noise=noise.filter_noise(),
                            uncertainty=ModelUncertainty(soil_error_tolerance=soil_tolerance))
    for k, m in enumerate(measurements):
        oracle.period = k
        e = bank.step(m)
    ex, ey = e.x - tr.x[-1], e.y - tr.y[-1]
    c, s = math.cos(tr.psi[-1]), math.sin(tr.psi[-1])
    return ex * c + ey * s, -ex * s + ey * c, math.degrees(math.remainder(e.psi - tr.psi[-1], math.tau))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--world", default="slopes", help="a world of config/worlds (default slopes)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--soil-error", type=float, default=0.0, help="every soil's relative error (default 0: soils known)")
    p.add_argument("--soil-tolerance", type=float, default=0.01, help="the error the filter assumes (default 0.01)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    if args.first_seed + args.seeds > 1000:
        p.error("the budget is a development tool: use seeds < 1000")
    rover = load_rover()
    truth = run_world(load_world(args.world), rover)
    distance = truth.trajectory.distance
    print(f"world {args.world}: {distance:.1f} m; soil error {args.soil_error:g}, tolerance {args.soil_tolerance:g}")
    cases = [("true map, all sources", "map", ()), ("oracle, all sources", "oracle", ())]
    cases += [(f"oracle, no {s}", "oracle", keys) for s, keys in SOURCES.items()]
    cases += [("oracle, perfect sensors", "oracle", tuple(k for keys in SOURCES.values() for k in keys))]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    print(f"{'case':<26} {'median |e| %':>12} {'along mean':>10} {'along sd':>9} {'cross mean':>10} {'cross sd':>9} "
          f"{'|psi| median':>12}  (% of distance; heading deg)")
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for name, prior_kind, off in cases:
            jobs = [(args.world, truth, rover, s, prior_kind, off, args.soil_error, args.soil_tolerance) for s in seeds]
            res = np.array(list(pool.map(run_one, *zip(*jobs))))
            a, c, h = res[:, 0] / distance * 100, res[:, 1] / distance * 100, res[:, 2]
            print(f"{name:<26} {np.median(np.hypot(a, c)):>12.3f} {a.mean():>10.3f} {a.std(ddof=1):>9.3f} {c.mean():>10.3f} "
                  f"{c.std(ddof=1):>9.3f} {np.median(np.abs(h)):>12.2f}", flush=True)


if __name__ == "__main__":
    main()
