"""Error budget of the slip-corrected estimator on the reference traverse (issue 10 analysis).

Runs the slip-corrected filter, always assuming the ``paper`` sensor specification and the
configured soil tolerance, on sensors with one error source at a time switched off (or on, or
on in one phase of the traverse only), and splits the final position error into along-track and
cross-track (relative to the truth's final heading). The sensor draws come in a fixed order
(rover_sim.world.sensors.sample_measurements), so switching one source off leaves the other sources'
noise of a seed bit-identical. Usage (development seeds by default):

    .venv/bin/python tools/localization_error_budget.py --first-seed 0 --seeds 20 [--per-period]
"""
from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from rover_slip_loc.estimation.estimators import ModelUncertainty, SlipCorrectedOdometry
from rover_slip_loc.physics.config import load_rover
from rover_sim.studies.localization_study import Mismodel
from rover_sim.world.sensors import load_sensor_set, sample_measurements
from rover_sim.world.traverse import TraverseController, run_traverse

SOURCES = ("wheel", "gyro", "tilt", "soil")
PHASES = ("first_leg", "turn", "straight", "approach")
FIELD = {"wheel": "wheel_rates", "gyro": "yaw_rate", "tilt": "specific_force"}
SIGMA = {"wheel": "wheel_rim_sigma_mps", "gyro": "yaw_rate_sigma_degps", "tilt": ("tilt_noise_deg", "tilt_drift_deg")}


def sample_phases(truth, rover) -> np.ndarray:
    """The guidance phase whose command is held over each sample's period (n,) of str."""
    ctl = TraverseController(truth.config, rover)
    tr = truth.trajectory
    phases = []
    for k in range(len(tr.t)):
        ctl(tr.t[k], tr.x[k], tr.y[k], tr.psi[k])
        phases.append(ctl.phase)
    return np.array([phases[0], *phases[:-1]])


def run_one(truth, rover, seed: int, on: dict[str, np.ndarray], soil_on: bool, sensors: str, per_period: bool = False):
    """Final error (along, cross) [m] with each sensor source on in the samples ``on[source]``."""
    noise = load_sensor_set(sensors)
    noisy = sample_measurements(truth.trajectory, noise, seed, rover.wheel_radius, rover.gravity)
    quiet = {}
    for source, keys in SIGMA.items():
        keys = keys if isinstance(keys, tuple) else (keys,)
        quiet[source] = sample_measurements(truth.trajectory, replace(noise, **{k: 0.0 for k in keys}), seed, rover.wheel_radius, rover.gravity)
    measurements = []
    for k, m in enumerate(noisy):
        for source, mask in on.items():
            if not mask[k]:
                m = replace(m, **{FIELD[source]: getattr(quiet[source][k], FIELD[source])})
        measurements.append(m)
    tr = truth.trajectory
    soil = Mismodel(soil_error=0.1 if soil_on else 0.0).soil(seed)
    fn, unc = noise.filter_noise(), ModelUncertainty()
    if per_period:  # the filter before the rim-speed state and the oscillator tilt drift
        fn, unc = replace(fn, tilt_drift_model="gauss_markov"), ModelUncertainty(set_point_change_probability=None)
    est = SlipCorrectedOdometry(rover, soil, (tr.x[0], tr.y[0], tr.psi[0]), noise=fn, uncertainty=unc)
    for m in measurements:
        e = est.step(m)
    ex, ey = e.x - tr.x[-1], e.y - tr.y[-1]
    c, s = math.cos(tr.psi[-1]), math.sin(tr.psi[-1])
    return ex * c + ey * s, -ex * s + ey * c, math.degrees(e.psi - tr.psi[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--sensors", default="paper")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--per-period", action="store_true",
                   help="the filter before the rim-speed state: each period's rates white, Gauss-Markov tilt drift")
    args = p.parse_args()
    if args.first_seed + args.seeds > 1000:
        p.error("the budget is a development tool: use seeds < 1000")
    rover = load_rover()
    truth = run_traverse(rover)
    phases = sample_phases(truth, rover)
    n = len(phases)
    all_on, none = np.ones(n, bool), np.zeros(n, bool)
    distance = truth.trajectory.distance
    counts = {ph: int(np.sum(phases == ph)) for ph in PHASES}
    print(f"traverse {distance:.1f} m, {n} samples; samples per phase: {counts}")
    cases = [("all sources", {s: all_on for s in FIELD}, True)]
    cases += [(f"all but {s}", {t: (none if t == s else all_on) for t in FIELD}, s != "soil") for s in SOURCES]
    cases += [(f"{s} only", {t: (all_on if t == s else none) for t in FIELD}, s == "soil") for s in SOURCES]
    cases += [(f"wheel only, {ph}", {t: (phases == ph if t == "wheel" else none) for t in FIELD}, False) for ph in PHASES]
    cases += [(f"gyro only, {ph}", {t: (phases == ph if t == "gyro" else none) for t in FIELD}, False) for ph in ("turn",)]
    cases += [("no source", {t: none for t in FIELD}, False)]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    print(f"{'case':<24} {'median |e| %':>12} {'along mean':>10} {'along sd':>9} {'cross mean':>10} {'cross sd':>9} {'psi mean':>8} {'psi sd':>7}  (% of distance; heading deg)")
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for name, on, soil_on in cases:
            res = np.array(list(pool.map(run_one, *zip(*[(truth, rover, s, on, soil_on, args.sensors, args.per_period) for s in seeds]))))
            a, c, h = res[:, 0] / distance * 100, res[:, 1] / distance * 100, res[:, 2]
            print(f"{name:<24} {np.median(np.hypot(a, c)):>12.3f} {a.mean():>10.3f} {a.std(ddof=1):>9.3f} {c.mean():>10.3f} {c.std(ddof=1):>9.3f} {h.mean():>8.3f} {h.std(ddof=1):>7.3f}", flush=True)


if __name__ == "__main__":
    main()
