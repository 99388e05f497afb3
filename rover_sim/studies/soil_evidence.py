"""The soil-evidence table (issue 13 item 4): how many nats per hour the gyro and the wheel
drive torques give the true soil class over each alternative, per segment type.

    .venv/bin/python -m rover_sim.studies.soil_evidence [--hours 1] [--seeds 10] [--sensors paper_torque] [--json FILE]

Each segment is simulated for ``--hours`` on each soil of ``--soils`` (the truth), with the
reference traverse's steering, speed (Vd = 40 m/h) and control period: on level ground straight
and in the traverse's 1° turn, and on planes of 10° and 15° driven straight uphill, downhill
and across the slope (left side up), the heading held by Eq. 14. The measurements are the paper
sensor set's (``rover_sim.world.sensors``, default ``paper_torque``: the paper's sensors plus each
drive wheel's torque, 0.3 N m white and a 3 % per-wheel scale error). The bank's residual likelihoods (``rover_slip_loc.estimation.soil_evidence``)
give the expected log-likelihood ratio true-vs-alternative per hour with each class's
parameters known, analytically and, with ``--seeds`` N > 0, by Monte Carlo over the noise
seeds 0..N-1; and, with seeds, what ``SoilBankOdometry`` itself (each class with its 10 % soil
tolerance, so that a class plus a soil error may mimic another) has accumulated at the
segment's end.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from rover_slip_loc.estimation.estimators import Measurement, ModelUncertainty, _tilt_axes
from rover_slip_loc.estimation.soil_bank import SoilBankOdometry
from rover_slip_loc.estimation.soil_evidence import CHANNELS, expected_log_likelihoods, sampled_log_likelihoods
from rover_slip_loc.errors import RoverSlipLocError
from rover_slip_loc.physics.config import Rover, Soil, load_rover, load_soil
from rover_slip_loc.physics.rover_model import RoverModel
from rover_sim.world.controllers import Command, PathGains, line_steer
from rover_sim.world.runner import Trajectory, simulate
from rover_sim.world.sensors import SensorNoise, load_sensor_set, sample_measurements
from rover_sim.world.traverse import TraverseConfig

SOILS = ("drift", "mixed", "cloddy")


@dataclass(frozen=True)
class Segment:
    """One segment type: a plane of ``slope_deg`` rising to +Y, driven from heading
    ``heading_deg`` (90: uphill, -90: downhill, 0: across, left side up) with a constant
    bicycle steer ``steer_deg`` or, when it is 0, along the initial line by Eq. 14."""

    name: str
    slope_deg: float
    heading_deg: float
    steer_deg: float = 0.0


SEGMENTS = (
    Segment("level, straight", 0.0, 0.0),
    Segment("level, turning 1°", 0.0, 0.0, 1.0),
    Segment("uphill 10°", 10.0, 90.0),
    Segment("downhill 10°", 10.0, -90.0),
    Segment("across 10°", 10.0, 0.0),
    Segment("uphill 15°", 15.0, 90.0),
    Segment("downhill 15°", 15.0, -90.0),
    Segment("across 15°", 15.0, 0.0),
)


def segment_truth(rover: Rover, soil: Soil, segment: Segment, hours: float, cfg: TraverseConfig | None = None) -> Trajectory:
    """The truth of ``segment`` on ``soil`` (with its drive torques, ``Trajectory.wheel_torques``)."""
    cfg = cfg or TraverseConfig.load()
    model = RoverModel(rover, soil, vehicle_model=cfg.vehicle_model)
    psi0 = math.radians(segment.heading_deg)
    gains = PathGains()

    def controller(t, x, y, psi):
        if segment.steer_deg:
            delta = math.radians(segment.steer_deg)
        else:
            delta = line_steer(x, y, psi, (0.0, 0.0), psi0, gains, cfg.max_steer)
        return Command(cfg.turn(rover, delta), target_speed=cfg.target_speed)

    return simulate(model, math.radians(segment.slope_deg), (0.0, 0.0, psi0), hours * 3600.0, controller,
                    control_period=cfg.control_period, v_min=cfg.v_min)


def perfect_with_torques() -> SensorNoise:
    """Noise-free sensors that do measure the torques (the analytic evidence's input)."""
    return replace(SensorNoise.perfect(), wheel_torque_sigma_nm=0.0, name="perfect_torque")


def slope_error_jacobian(slope: float, psi: float, gravity: float) -> np.ndarray:
    """``d g_body / d e`` (3, 2) [m/s^2 per rad] on a plane of ``slope`` rising towards +Y, at
    heading ``psi``, for the slope error ``e`` of :func:`rover_sim.world.sensors.slope_error`
    (columns: its components rising towards world +X and +Y).

    ``gravity_on_plane`` is ``g_body = -G (sinc|p| R(-psi) p, cos|p|)`` for the slope vector
    ``p = (0, i) + e``; at ``e = 0`` its derivative along +Y is ``-G (cos i sin psi, cos i cos psi,
    -sin i)`` (``d(|p| sinc|p|)/d|p| = cos i``) and along +X ``-G sinc(i) (cos psi, -sin psi, 0)``."""
    sinc = float(np.sinc(slope / math.pi))  # sin(i) / i, 1 at i = 0
    c, s = math.cos(psi), math.sin(psi)
    return -gravity * np.array([[sinc * c, math.cos(slope) * s], [-sinc * s, math.cos(slope) * c], [0.0, -math.sin(slope)]])


def tilt_error_covariance(trajectory: Trajectory, sensors: SensorNoise, gravity: float):
    """The true covariance (2, 2) of a period's tilt error in the model's body (roll, pitch), as
    :mod:`rover_sim.world.sensors` draws it on a plane: the white noise on each body axis at each
    of the period's two samples, averaged (``tilt_noise^2 / 2`` per axis), plus the slope error's
    drift along a uniformly random world direction (``E[e e^T] = A^2 / 4 I``: ``A^2 / 2`` for the
    sinusoid's phase, half of it per world axis), mapped to the body through the plane's gravity."""
    white = 0.5 * math.radians(sensors.tilt_noise_deg) ** 2
    drift = 0.25 * math.radians(sensors.tilt_drift_deg) ** 2
    stamps = {float(t): k for k, t in enumerate(trajectory.t)}

    def covariance(previous: Measurement, m: Measurement) -> np.ndarray:
        k0, k1 = stamps[previous.stamp], stamps[m.stamp]
        # d g_body / d e at each end, averaged as the model averages gravity.
        dg = np.mean([slope_error_jacobian(trajectory.slope, trajectory.psi[k], gravity) for k in (k0, k1)], axis=0)
        g = -0.5 * (np.asarray(previous.specific_force) + np.asarray(m.specific_force))
        to_body = np.linalg.lstsq(_tilt_axes(g), dg, rcond=None)[0]  # (roll, pitch) per radian of world slope error
        return white * np.eye(2) + drift * to_body @ to_body.T

    return covariance


EXACT_CLASSES = ModelUncertainty(soil_error_tolerance=1e-6)  # each class's parameters known
BANK_CHANNELS = {"bank: gyro": {"torque_evidence": False}, "bank: gyro + torques": {}}


def _mean_sem(values: np.ndarray) -> tuple[float, float]:
    sem = float(np.std(values, ddof=1) / math.sqrt(len(values))) if len(values) > 1 else math.nan
    return float(np.mean(values)), sem


def evidence_table(rover: Rover, soils: Sequence[str], hours: float, seeds: int, sensors: SensorNoise,
                   segments: Sequence[Segment] = SEGMENTS) -> list[dict]:
    """Rows ``{segment, true, alternative, channel, analytic?, monte_carlo?, mc_sem?, unit}`` for
    the sensor set ``sensors`` (it must measure the torques):

    * channels ``gyro``, ``torque``, ``both`` [nats/h]: the expected log-likelihood ratio per
      hour with each class's parameters known (no soil tolerance), analytic and Monte Carlo;
    * ``bank: gyro``, ``bank: gyro + torques`` [nats]: what ``SoilBankOdometry`` (10 % soil
      tolerance on each class, uniform map, no forgetting) accumulates over the segment,
      ``lambda_true - lambda_alternative`` at its end, Monte Carlo only (seeds > 0)."""
    if not sensors.has_wheel_torques:
        raise RoverSlipLocError(f"sensor set {sensors.name!r} has no torque sensor (wheel_torque_sigma_nm); try paper_torque")
    noise = sensors.filter_noise()
    candidates = {name: load_soil(name) for name in soils}
    uniform = {name: 1.0 / len(soils) for name in soils}
    rows = []
    for segment in segments:
        for true in soils:
            tr = segment_truth(rover, candidates[true], segment, hours)
            duration_h = (tr.t[-1] - tr.t[0]) / 3600.0
            pose = (0.0, 0.0, tr.psi[0])
            exact = SoilBankOdometry(rover, candidates, pose, noise=noise, uncertainty=EXACT_CLASSES)
            perfect = sample_measurements(tr, perfect_with_torques(), 0, rover.wheel_radius, rover.gravity)
            analytic = expected_log_likelihoods(exact, perfect, CHANNELS, tilt_error_covariance(tr, sensors, rover.gravity))
            sampled = {c: [] for c in (*CHANNELS, *BANK_CHANNELS)}
            for seed in range(seeds):
                ms = sample_measurements(tr, sensors, seed, rover.wheel_radius, rover.gravity)
                for c, values in sampled_log_likelihoods(exact, ms, CHANNELS).items():
                    sampled[c].append(values)
                for c, options in BANK_CHANNELS.items():
                    bank = SoilBankOdometry(rover, candidates, pose, lambda x, y: uniform, noise=noise,
                                            evidence_length=math.inf, **options)
                    for m in ms:
                        bank.step(m)
                    sampled[c].append(bank.log_evidence.copy())
            t = soils.index(true)
            for j, alternative in enumerate(soils):
                if j == t:
                    continue
                for c in CHANNELS:
                    row = {"segment": segment.name, "true": true, "alternative": alternative, "channel": c, "unit": "nats/h",
                           "analytic": float(analytic[c][t] - analytic[c][j]) / duration_h}
                    if seeds:
                        llr = np.array(sampled[c])[:, t] - np.array(sampled[c])[:, j]
                        mean, sem = _mean_sem(llr / duration_h)
                        row.update(monte_carlo=mean, mc_sem=sem)
                    rows.append(row)
                if seeds:
                    for c in BANK_CHANNELS:
                        llr = np.array(sampled[c])[:, t] - np.array(sampled[c])[:, j]
                        mean, sem = _mean_sem(llr)
                        rows.append({"segment": segment.name, "true": true, "alternative": alternative, "channel": c,
                                     "unit": f"nats after {hours:g} h", "monte_carlo": mean, "mc_sem": sem})
    return rows


def format_table(rows: list[dict], soils: Sequence[str]) -> str:
    """Markdown, one table per channel: a row per segment, a column per (true, alternative)
    pair; analytic, with the Monte-Carlo mean ± its standard error where computed."""
    pairs = [(t, a) for t in soils for a in soils if a != t]
    index = {(r["segment"], r["channel"], r["true"], r["alternative"]): r for r in rows}
    out = []
    for c in dict.fromkeys(r["channel"] for r in rows):
        unit = next(r.get("unit", "nats/h") for r in rows if r["channel"] == c)
        out += [f"\n{c} [{unit}]:\n", "| segment | " + " | ".join(f"{t} vs {a}" for t, a in pairs) + " |",
                "|---|" + "---:|" * len(pairs)]
        for segment in dict.fromkeys(r["segment"] for r in rows):
            cells = []
            for t, a in pairs:
                r = index[(segment, c, t, a)]
                mc = f"{r['monte_carlo']:.2f} ± {r['mc_sem']:.2f}" if "monte_carlo" in r else ""
                cells.append(f"{r['analytic']:.2f} ({mc})" if "analytic" in r and mc else f"{r['analytic']:.2f}" if "analytic" in r else mc)
            out.append(f"| {segment} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rover_sim.studies.soil_evidence", description=__doc__.split("\n\n")[0])
    parser.add_argument("--hours", type=float, default=1.0, help="length of each segment [h] (default 1)")
    parser.add_argument("--seeds", type=int, default=0, help="Monte-Carlo noise seeds 0..N-1 (default 0: analytic only)")
    parser.add_argument("--sensors", default="paper_torque", help="sensor set of config/sensor_sets.yaml, with torques (default paper_torque)")
    parser.add_argument("--soils", nargs="+", default=list(SOILS), help="the candidate soils (config/soils.yaml names)")
    parser.add_argument("--json", help="also write the rows to this file")
    parser.add_argument("--from-json", help="only print the table of rows written by --json")
    args = parser.parse_args(argv)
    if args.from_json:
        with open(args.from_json) as f:
            rows = json.load(f)
        print(format_table(rows, list(dict.fromkeys(r["true"] for r in rows))))
        return 0
    try:
        if not args.hours > 0.0 or args.seeds < 0:
            raise RoverSlipLocError("--hours must be > 0, --seeds >= 0")
        sensors = load_sensor_set(args.sensors)
        rows = evidence_table(load_rover(), args.soils, args.hours, args.seeds, sensors)
    except RoverSlipLocError as exc:
        print(f"soil_evidence: {exc}", file=sys.stderr)
        return 2
    print(f"Log-likelihood ratio, true soil vs alternative; sensor set {args.sensors} (torque "
          f"{sensors.wheel_torque_sigma_nm} N m, scale {sensors.wheel_torque_scale_error:.0%}); {args.hours:g} h segments. "
          f"gyro/torque/both: per hour with each class's parameters known, analytic"
          + (f" (Monte Carlo mean ± s.e., seeds 0-{args.seeds - 1}); bank: SoilBankOdometry's evidence at the end "
             f"(10 % soil tolerance on each class)" if args.seeds else ""))
    print(format_table(rows, args.soils))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
