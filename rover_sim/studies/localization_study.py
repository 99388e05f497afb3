"""`localization_study`: gyro dead reckoning and steering odometry against the model-based slip
correction over many seeds (paper §4, METHOD §6 item 4 and §7).

The reference traverse is simulated once (the ground truth); each seed draws its own sensor
noise (the sensor set of ``--sensors``, default ``paper``: no heading sensor) and runs the
three estimators over it, one measurement at a time. Besides the errors, the study measures
whether each estimator's covariance is honest: the mean NEES over the seeds at 25/50/75/100 %
of the traverse against the 95 % band of a mean of N chi-square variables. Seeds run in a process pool by default; any
``concurrent.futures.Executor`` can be passed to :func:`run_study` instead — a Dask
distributed ``Client`` offers one through ``client.get_executor()``, which runs a large
campaign on a cluster (see docs/localization.md).

``--world NAME`` runs the study on a terrain world of ``config/worlds`` (issue 13) instead: its
truth (soil patches and slopes, :mod:`rover_sim.world.world_traverse`) is simulated once, and the same
estimators run over it, the slip-corrected one with the single soil a rover without a map
assumes (the world's prevailing class, unless ``--assumed-soil`` names another): the
"assumed single soil" baseline. results.json then carries a ``world`` section.

``--scenario PATH`` (issue 20) runs any traverse scenario file (``kind: traverse``, e.g. a route of
:mod:`rover_sim.world.routes`) instead of the reference traverse: the same truth, guidance and
hazards code, the slip-corrected estimator assuming the scenario's soil unless
``--assumed-soil`` names another; study_config.json records the path (and the route's draws,
if the file carries them).

``--sensor-rates J,I`` (issue 19 item 5) draws each seed's sensors as a rover stack publishes them,
``joint_states`` at J Hz and ``imu/data`` at I Hz with independent random phases and jittered
stamps, and integrates them into the estimators' 60 s periods with the estimator's own
:class:`~rover_slip_loc.estimation.periods.PeriodIntegrator`
(:func:`rover_sim.world.sensor_rate_periods.sensor_rate_measurements`); without it the measurements
are the 60 s epochs of :func:`~rover_sim.world.sensors.sample_measurements` (METHOD §7's contract).
results.json then carries a ``sensor_rates`` section, study_config.json each seed's streams.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import (DeadReckoning, Estimate, ModelUncertainty, SlipCorrectedOdometry, SteeringOdometry,
                                                  approach_set_point_rate)
from rover_slip_loc.estimation.soil_bank import EVIDENCE_LENGTH, SoilBankOdometry
from rover_slip_loc.maps.soil_map import SoilMap
from rover_slip_loc.physics.config import Rover, Soil, load_rover, load_soil, load_yaml
from rover_slip_loc.physics.rover_model import PAPER, VEHICLE_MODELS, wrap_angle
from rover_sim.studies.localization_metrics import heading_error_by_segment, nees_band
from rover_sim.world.orbital_map import OrbitalErrors, derive_orbital_map, truth_soil_map
from rover_sim.world.sensor_rate_periods import sensor_rate_measurements
from rover_sim.world.sensors import DEFAULT_SENSOR_SET, MAX_RATE_HZ, SensorNoise, load_sensor_set, sample_measurements
from rover_sim.world.traverse import TraverseConfig, TraverseRun, run_traverse
from rover_sim.world.world_traverse import WorldRun, run_world, segment_shares
from rover_sim.world.worlds import World, list_worlds, load_world

METHODS = ("dead_reckoning", "steering_odometry", "slip_corrected")
NEES_POINTS = (0.25, 0.5, 0.75, 1.0)  # fractions of the traverse (by sample) where NEES is reported
PAPER_SIGNS = (1.0, -1.0, -1.0)  # METHOD §7's mismodel: c up, phi and rho down
DEFAULT_SOIL_ERROR = 0.1  # METHOD §7's soil mis-modelling of the slip-corrected estimator, relative
SENSOR_RATE_STAMP_JITTER_S = 1e-3  # --sensor-rates: sigma of each stamp's jitter [s] (a driver's stamping, as test/sim/world/test_sensor_rate.py)
MIN_SENSOR_RATE_HZ = 1.0  # --sensor-rates: the lowest rate [Hz]; every 60 s period then holds many samples of each stream


@dataclass(frozen=True)
class SensorRates:
    """``--sensor-rates``: the ``joint_states`` and ``imu/data`` rates [Hz] and the stamps' jitter [s]."""

    joint_states_hz: float
    imu_hz: float
    stamp_jitter_s: float = SENSOR_RATE_STAMP_JITTER_S


@dataclass(frozen=True)
class Mismodel:
    """What the slip-corrected estimator assumes (METHOD §7 default: drift soil 10 % off).

    ``draw``: each seed's soil error gets random signs per parameter (c, phi, rho), the same
    magnitude ``soil_error``; otherwise every seed uses METHOD §7's fixed mismodel (c up, phi
    and rho down). The signs come from ``numpy.random.default_rng([seed, 7])``."""

    assumed_soil: str = "drift"
    soil_error: float = DEFAULT_SOIL_ERROR  # relative
    draw: bool = False

    def signs(self, seed: int) -> tuple[float, float, float]:
        if not self.draw:
            return PAPER_SIGNS
        return tuple(float(s) for s in np.random.default_rng([seed, 7]).choice([-1.0, 1.0], size=3))

    def soil(self, seed: int = 0, name: str | None = None) -> Soil:
        """The soil ``name`` (default the assumed one) with this seed's error."""
        base = load_soil(name or self.assumed_soil)
        sc, sp, sr = self.signs(seed)
        e = self.soil_error
        return replace(base, name=f"{base.name}({sc * e:+.0%} c, {sp * e:+.0%} phi, {sr * e:+.0%} rho)",
                       c=base.c * (1.0 + sc * e), phi=base.phi * (1.0 + sp * e), rho=base.rho * (1.0 + sr * e))


@dataclass
class SeedRun:
    """Every estimator's track for one noise seed: arrays (n, 5) of t, x, y, psi, speed; yaw
    rates (n,); pose covariances (n, 3, 3); the measured yaw rates and WO speeds (n,)."""

    seed: int
    tracks: dict[str, np.ndarray]
    yaw_rates: dict[str, np.ndarray]
    covariances: dict[str, np.ndarray]
    gyro: np.ndarray
    wheel_speed: np.ndarray
    soil_signs: tuple[float, float, float]
    soil_map: dict | None = None  # the map the soil bank read (MapSetup.soil_map's record), if any
    streams: dict | None = None  # --sensor-rates: the streams' record (sensor_rate_measurements), else None


def make_estimators(rover: Rover, pose, noise: SensorNoise, assumed_soil: Soil | Sequence[Soil],
                    uncertainty: ModelUncertainty | Sequence[ModelUncertainty] | None = None) -> dict:
    """The three estimators, each assuming the sensor set's specification (and ``uncertainty``,
    default :class:`ModelUncertainty`'s): for one ``assumed_soil`` a batch of one; for a list of
    soils a batch of one run per soil (the slip-corrected runs each on its own), ``pose`` and
    ``uncertainty`` one for all or one per run."""
    fn = noise.filter_noise()
    batch = 1 if isinstance(assumed_soil, Soil) else len(assumed_soil)
    return {
        "dead_reckoning": DeadReckoning(rover, pose, noise=fn, uncertainty=uncertainty, batch=batch),
        "steering_odometry": SteeringOdometry(rover, pose, noise=fn, uncertainty=uncertainty, batch=batch),
        "slip_corrected": SlipCorrectedOdometry(rover, assumed_soil, pose, noise=fn, uncertainty=uncertainty),
    }


MAP_KINDS = ("none", "truth", "orbital")
MAP_STREAM = 17  # an orbital map of seed s is drawn from default_rng([s, MAP_STREAM]) (recorded)


@dataclass(frozen=True)
class MapSetup:
    """The soil map the ``soil_map`` estimator (:class:`SoilBankOdometry`) reads on a world.

    ``kind``: ``truth`` (the world's classes at confidence 1), ``orbital`` (derived from the
    truth per seed: ``map_error`` of the area misclassified in blobs, boundaries shifted by
    ``shift_m``, pixels of ``pixel_m``; each class's confidence 1 - the realised fraction) or
    ``none`` (no map: every soil of the world equally likely everywhere). Every soil of the bank
    carries the seed's soil error (:class:`Mismodel`), as the single-soil estimator does.
    ``torques``: whether the torque residuals weigh the soils (when the sensors measure them).
    ``evidence_length``: the bank's evidence memory [m] (:class:`SoilBankOdometry`)."""

    world: World
    kind: str = "truth"
    map_error: float = 0.3
    shift_m: float = 0.0
    pixel_m: float | None = None
    torques: bool = True
    evidence_length: float = EVIDENCE_LENGTH

    def soil_map(self, seed: int) -> tuple[SoilMap | None, dict]:
        """The map of ``seed`` and what to record of it."""
        w = self.world
        if self.kind == "none":
            return None, {"kind": "none"}
        truth = truth_soil_map(w.soil_grid, w.class_names, w.resolution, w.origin, source=f"{w.name} truth")
        if self.kind == "truth":
            return truth, {"kind": "truth", "misclassified_fraction": 0.0}
        map_seed = int(np.random.default_rng([seed, MAP_STREAM]).integers(2**31))
        orbital = derive_orbital_map(truth, OrbitalErrors(self.map_error, self.shift_m, self.pixel_m, seed=map_seed))
        return orbital.soil_map, {"kind": "orbital", "misclassified_fraction": orbital.realised_fraction, **orbital.record()}

    def estimator(self, rover: Rover, pose, noise: SensorNoise, mismodel: Mismodel, seed: int,
                  uncertainty: ModelUncertainty | None = None) -> tuple[SoilBankOdometry, dict]:
        """The soil bank of ``seed`` over the world's soils, on its map, and the map's record."""
        soil_map, record = self.soil_map(seed)
        names = sorted(set(self.world.class_names))
        soils = {name: mismodel.soil(seed, name) for name in names}
        prior = soil_map.soil_probabilities if soil_map is not None else (lambda x, y: {name: 1.0 / len(names) for name in names})
        return SoilBankOdometry(rover, soils, pose, prior, noise=noise.filter_noise(), uncertainty=uncertainty,
                                torque_evidence=self.torques, evidence_length=self.evidence_length), record


@dataclass(frozen=True)
class StudyRun:
    """One run of a study: a truth, a noise seed, what the slip-corrected estimator assumes of the
    soil and every estimator's :class:`ModelUncertainty` (None: its defaults)."""

    truth: TraverseRun | WorldRun
    seed: int
    mismodel: Mismodel
    uncertainty: ModelUncertainty | None = None


def run_seed(truth: TraverseRun | WorldRun, rover: Rover, seed: int, noise: SensorNoise, mismodel: Mismodel,
             soil_map: MapSetup | None = None, uncertainty: ModelUncertainty | None = None,
             sensor_rates: SensorRates | None = None) -> SeedRun:
    """:func:`run_seeds` of one seed."""
    return run_seeds(truth, rover, [seed], noise, mismodel, soil_map, uncertainty, sensor_rates)[0]


def run_seeds(truth: TraverseRun | WorldRun, rover: Rover, seeds: Sequence[int], noise: SensorNoise, mismodel: Mismodel,
              soil_map: MapSetup | None = None, uncertainty: ModelUncertainty | None = None,
              sensor_rates: SensorRates | None = None, *, batched: bool = True) -> list[SeedRun]:
    """:func:`run_study_runs` of the noise ``seeds`` on one truth, each assuming ``mismodel`` and
    ``uncertainty``."""
    return run_study_runs([StudyRun(truth, seed, mismodel, uncertainty) for seed in seeds], rover, noise, soil_map,
                          sensor_rates, batched=batched)


def run_study_runs(runs: Sequence[StudyRun], rover: Rover, noise: SensorNoise, soil_map: MapSetup | None = None,
                   sensor_rates: SensorRates | None = None, *, batched: bool = True) -> list[SeedRun]:
    """Sample each run's sensors on its truth with its seed (the 60 s epochs, or at
    ``sensor_rates`` integrated into the periods) and run every estimator one measurement at a
    time (with ``soil_map``, also the soil bank reading it, as ``soil_map``).

    The runs whose periods' stamps all begin one sequence (every seed of the 60 s epochs, on one
    truth or on several started together) are one batch of each estimator, stepped together; a
    run leaves the batch after its last period (:meth:`PlanarKalmanFilter.keep_runs`).
    ``batched=False``: a batch of one per run, the same numbers. The soil bank runs a batch of
    one per run."""
    sampled = []
    for run in runs:
        trajectory = run.truth.trajectory
        if sensor_rates is None:
            sampled.append((sample_measurements(trajectory, noise, run.seed, rover.wheel_radius, rover.gravity), None))
        else:
            sampled.append(sensor_rate_measurements(
                trajectory, noise, run.seed, rover.wheel_radius, rover.gravity, joint_rate_hz=sensor_rates.joint_states_hz,
                imu_rate_hz=sensor_rates.imu_hz, stamp_jitter_s=sensor_rates.stamp_jitter_s))
    poses = [(float(r.truth.trajectory.x[0]), float(r.truth.trajectory.y[0]), float(r.truth.trajectory.psi[0])) for r in runs]
    stamps = [tuple(m.stamp for m in measurements) for measurements, _ in sampled]
    order = sorted(range(len(runs)), key=lambda k: -len(stamps[k]))  # longest first: the ended runs leave from the end
    longest = stamps[order[0]] if runs else ()
    together = [k for k in order if stamps[k] == longest[:len(stamps[k])]] if batched else []
    grouped = set(together)
    alone = [[k] for k in order if k not in grouped]
    groups = ([together] if together else []) + alone
    # Per run and estimator, each period's (t, x, y, psi, speed, yaw rate) and pose covariance:
    # what SeedRun keeps of an Estimate (a batch's thousands of runs hold no more).
    rows: list[dict[str, list[tuple]]] = [{} for _ in runs]
    pose_covariances: list[dict[str, list[np.ndarray]]] = [{} for _ in runs]
    for group in groups:
        estimators = make_estimators(rover, np.array([poses[k] for k in group]), noise,
                                     [runs[k].mismodel.soil(runs[k].seed) for k in group],
                                     [runs[k].uncertainty or ModelUncertainty() for k in group])
        periods = [sampled[k][0] for k in group]
        for name, estimator in estimators.items():
            for k in group:
                rows[k][name], pose_covariances[k][name] = [], []
            for i in range(len(periods[0])):
                active = sum(len(p) > i for p in periods)
                if active < estimator.batch:
                    estimator.keep_runs(range(active))
                for k, e in zip(group, estimator.step_batch([p[i] for p in periods[:active]])):
                    rows[k][name].append(_track_row(e))
                    pose_covariances[k][name].append(e.covariance)
    results = []
    for k, run in enumerate(runs):
        measurements, streams = sampled[k]
        map_record = None
        if soil_map is not None:
            bank, map_record = soil_map.estimator(rover, poses[k], noise, run.mismodel, run.seed, run.uncertainty)
            estimates = [bank.step(m) for m in measurements]
            rows[k]["soil_map"] = [_track_row(e) for e in estimates]
            pose_covariances[k]["soil_map"] = [e.covariance for e in estimates]
        columns = {name: np.array(values) for name, values in rows[k].items()}
        tracks = {name: c[:, :5] for name, c in columns.items()}
        yaw_rates = {name: c[:, 5].copy() for name, c in columns.items()}
        covariances = {name: np.array(values) for name, values in pose_covariances[k].items()}
        gyro = np.array([m.yaw_rate for m in measurements])
        wheel_speed = np.array([rover.wheel_radius * float(np.mean(m.wheel_rates)) for m in measurements])
        results.append(SeedRun(run.seed, tracks, yaw_rates, covariances, gyro, wheel_speed, run.mismodel.signs(run.seed),
                               map_record, streams))
    return results


def _track_row(e: Estimate) -> tuple[float, ...]:
    """What a SeedRun keeps of an estimate besides its pose covariance: (t, x, y, psi, speed, yaw rate)."""
    return e.stamp, e.x, e.y, e.psi, math.hypot(e.u, e.v), e.yaw_rate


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


def nees_indices(n: int) -> list[int]:
    """Sample indices at :data:`NEES_POINTS` of a run of ``n`` samples."""
    return [int(round(q * (n - 1))) for q in NEES_POINTS]


def nees(truth: TraverseRun, track: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position NEES ``e^T P^-1 e`` (2 dof) and heading NEES (1 dof) at :func:`nees_indices`."""
    tr = truth.trajectory
    position, heading = [], []
    for k in nees_indices(len(tr.t)):
        e = np.array([track[k, 1] - tr.x[k], track[k, 2] - tr.y[k]])
        position.append(float(e @ np.linalg.solve(covariances[k, :2, :2], e)))
        heading.append(wrap_angle(track[k, 3] - tr.psi[k]) ** 2 / float(covariances[k, 2, 2]))
    return np.array(position), np.array(heading)


def world_section(truth: WorldRun, runs: list[SeedRun]) -> dict:
    """What results.json says of a world: its seed, classes, slopes, the truth's segment mix and
    the soil map the ``soil_map`` estimator read (kind, realised misclassified fraction per seed)."""
    world, tr = truth.world, truth.trajectory
    dt = np.diff(tr.t)
    g = tr.gravity_body
    tilt = np.degrees(np.arccos(np.clip(-g[:, 2] / np.linalg.norm(g, axis=1), -1.0, 1.0)))
    return {
        "name": world.name,
        "seed": world.seed,
        "assumed_soil": world.assumed_soil,
        "soil_map": _map_summary(runs),
        "class_shares_of_grid": world.class_shares,
        "class_shares_of_time": {c: float(dt[tr.soil[:-1] == c].sum() / dt.sum()) for c in world.class_names},
        "segment_shares_of_time": segment_shares(tr, world),
        "max_slope_deg": math.degrees(world.max_slope),
        "max_slope_on_path_deg": float(tilt.max()),
        "hazard_count": int(len(world.hazards.radii)),
        "hazard_clearance_m": float(truth.hazard_clearance) if len(world.hazards.radii) else None,  # None: no hazards
    }


def _map_summary(runs: list[SeedRun]) -> dict | None:
    """The soil bank's map over the seeds (None: no ``soil_map`` estimator ran)."""
    records = [r.soil_map for r in runs if r.soil_map is not None]
    if not records:
        return None
    fractions = [rec["misclassified_fraction"] for rec in records if "misclassified_fraction" in rec]
    return {"kind": records[0]["kind"], "seeds": {str(r.seed): r.soil_map for r in runs},
            **({"misclassified_fraction_mean": float(np.mean(fractions))} if fractions else {})}


def run_metrics(truth: TraverseRun | WorldRun, run: SeedRun, method: str) -> dict:
    """One run's measures for ``method``: :func:`errors` and the position and heading NEES at
    :data:`NEES_POINTS` (lists of 4)."""
    position, heading = nees(truth, run.tracks[method], run.covariances[method])
    return {**errors(truth, run.tracks[method]), "nees_position": position.tolist(), "nees_heading": heading.tolist()}


def pooled_summary(per_run: list[dict], distances_m: list[float], methods: tuple[str, ...]) -> dict:
    """The summary of results.json over runs that may drive different distances: per method the
    median and p95 of the final error [m] and of its share of each run's distance [%], of the
    final heading error, the mean NEES at :data:`NEES_POINTS` and whether it is in the 95 % band of
    that many runs; the improvement ratios: the medians of dead reckoning's and of steering
    odometry's share of distance over the slip correction's (over one route, of metres).
    ``per_run``: per run ``{method: run_metrics(...)}``; ``distances_m``: each run's distance."""
    n = len(per_run)
    distance = np.asarray(distances_m, dtype=float)
    pos_band, head_band = nees_band(n, 2), nees_band(n, 1)
    summary: dict = {}
    for method in methods:
        finals = np.array([r[method]["final_error_m"] for r in per_run])
        pct = 100.0 * finals / distance
        headings = np.array([r[method]["final_heading_error_deg"] for r in per_run])
        mean_pos = np.mean([r[method]["nees_position"] for r in per_run], axis=0)
        mean_head = np.mean([r[method]["nees_heading"] for r in per_run], axis=0)
        summary[method] = {
            "final_error_m": {"median": float(np.median(finals)), "p95": float(np.percentile(finals, 95))},
            "final_error_pct_of_distance": {"median": float(np.median(pct)), "p95": float(np.percentile(pct, 95))},
            "final_heading_error_deg": {"median": float(np.median(headings)), "p95": float(np.percentile(headings, 95))},
            "nees_position": {f"{int(100 * q)}%": float(v) for q, v in zip(NEES_POINTS, mean_pos)},
            "nees_heading": {f"{int(100 * q)}%": float(v) for q, v in zip(NEES_POINTS, mean_head)},
            "nees_position_in_band": bool(np.all((mean_pos >= pos_band[0]) & (mean_pos <= pos_band[1]))),
            "nees_heading_in_band": bool(np.all((mean_head >= head_band[0]) & (mean_head <= head_band[1]))),
        }
    medians = {method: summary[method]["final_error_pct_of_distance"]["median"] for method in methods}
    corrected = max(medians["slip_corrected"], 1e-12)
    summary["improvement_ratio_median"] = float(medians["dead_reckoning"] / corrected)
    summary["improvement_ratio_vs_steering_median"] = float(medians["steering_odometry"] / corrected)
    summary["nees_band_95"] = {"position_2dof": list(pos_band), "heading_1dof": list(head_band), "seeds": n}
    return summary


def summarise(truth: TraverseRun | WorldRun, runs: list[SeedRun], *, sensor_set: str = DEFAULT_SENSOR_SET, truth_model: str = PAPER,
              mismodel: Mismodel | None = None, sensor_rates: SensorRates | None = None) -> dict:
    """The ``results.json`` structure (see the module's CLI help and docs/localization.md); the
    methods are those of the runs (:data:`METHODS` by default); a ``sensor_rates`` section only
    with ``sensor_rates``."""
    distance = truth.trajectory.distance
    methods = tuple(runs[0].tracks)
    on_world = isinstance(truth, WorldRun)
    per_run = [{"seed": r.seed, **{m: run_metrics(truth, r, m) for m in methods}} for r in runs]
    summary = pooled_summary(per_run, [distance] * len(runs), methods)
    if on_world:
        for method in methods:
            # Issue 13: the final heading error within 2 sigma of the estimator's own variance.
            within = [abs(wrap_angle(r.tracks[method][-1, 3] - truth.trajectory.psi[-1])) <= 2.0 * math.sqrt(r.covariances[method][-1, 2, 2]) for r in runs]
            summary[method]["final_heading_within_2sigma_share"] = float(np.mean(within))
        for method, by_segment in heading_error_by_segment(truth, runs).items():
            summary[method]["heading_error_rate_degph_by_segment"] = by_segment
    tr = truth.trajectory
    mismodel = mismodel or Mismodel()
    return {
        **({"world": world_section(truth, runs)} if on_world else {}),
        "sensor_set": sensor_set,
        **({"sensor_rates": asdict(sensor_rates)} if sensor_rates is not None else {}),
        "truth_model": truth_model,
        "mismodel": {"assumed_soil": mismodel.assumed_soil, "soil_error": mismodel.soil_error, "soil_error_draw": mismodel.draw},
        "traverse": {
            "length_m": float(distance),
            "duration_h": float(tr.t[-1] / 3600.0),
            "target_reached": bool(truth.target_reached),
            "final_distance_to_target_m": float(truth.final_distance_to_target),
        },
        "runs": per_run,
        "summary": summary,
    }


def guidance_set_point_rate(truth: TraverseRun | WorldRun) -> float:
    """The set-point rate [m/s^2] the rover's guidance commands on ``truth``'s scenario (its
    proportional approach: target speed and approach radius), as its GNC engineers would set the
    estimator's ``set_point_rate_mps2``."""
    guidance = truth.config if isinstance(truth, TraverseRun) else truth.world.guidance
    return approach_set_point_rate(guidance.target_speed, guidance.approach_radius)


def run_study(seeds: list[int], noise: SensorNoise, mismodel: Mismodel, *, executor: Executor | None = None, rover: Rover | None = None,
              truth_model: str = PAPER, world: World | None = None, soil_map: MapSetup | None = None,
              uncertainty: ModelUncertainty | None = None, sensor_rates: SensorRates | None = None,
              scenario: TraverseConfig | None = None, batches: int | None = None) -> tuple[TraverseRun | WorldRun, list[SeedRun]]:
    """The truth once (the reference traverse, the traverse ``scenario`` or ``world``'s; simulated with the vehicle model
    ``truth_model``; the slip-corrected estimator keeps the ``paper`` model), then every seed (in
    ``executor``, default a process pool of the CPUs, as ``batches`` batches of seeds, default one
    per CPU: a batch's seeds are stepped together, the same numbers to rounding), with the soil bank on ``soil_map`` if given,
    every estimator with ``uncertainty`` (default :class:`ModelUncertainty`'s) and the set-point
    rate of the scenario's guidance (:func:`guidance_set_point_rate`), the sensors at
    ``sensor_rates`` if given (else the 60 s epochs)."""
    if world is not None and scenario is not None:
        raise ConfigError("run_study: both a world and a traverse scenario given; allowed is one of them (or neither: the reference traverse)")
    rover = rover or load_rover()
    truth = run_traverse(rover, scenario, vehicle_model=truth_model) if world is None else run_world(world, rover, vehicle_model=truth_model)
    uncertainty = replace(uncertainty or ModelUncertainty(), set_point_rate=guidance_set_point_rate(truth))
    own = executor is None
    executor = executor or ProcessPoolExecutor()
    try:
        # The seeds as ``batches`` batches, one task each (a batch's runs are stepped together: run_seeds).
        chunks = np.array_split(np.asarray(seeds, dtype=int), max(min(batches or os.cpu_count() or 1, len(seeds)), 1))
        futures = [executor.submit(run_seeds, truth, rover, [int(s) for s in chunk], noise, mismodel, soil_map, uncertainty, sensor_rates)
                   for chunk in chunks if len(chunk)]
        runs = [run for f in futures for run in f.result()]
    finally:
        if own:
            executor.shutdown()
    return truth, runs


def scenario_record(path: Path) -> dict:
    """What study_config.json says of ``--scenario``: its path and, for a generated route, the
    generator's record (its ``route`` section: seed and draws)."""
    route = load_yaml(path).get("route")
    return {"scenario": str(path), **({"route": route} if isinstance(route, dict) else {})}


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line naming what is wrong and what is allowed, exit status 2 (as reproduce)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_sensor_rates(text: str) -> SensorRates | None:
    """``"J,I"`` as :class:`SensorRates` (joint_states J Hz, imu/data I Hz, each in
    [:data:`MIN_SENSOR_RATE_HZ`, ``MAX_RATE_HZ``]); None when it is not that."""
    try:
        rates = [float(x) for x in text.split(",")]
    except ValueError:
        return None
    if len(rates) != 2 or not all(MIN_SENSOR_RATE_HZ <= f <= MAX_RATE_HZ for f in rates):  # NaN fails too
        return None
    return SensorRates(*rates)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = _OneLineParser(
        prog="localization_study",
        description="Gyro dead reckoning and steering odometry against the model-based slip correction on the reference traverse "
                    "(or a traverse scenario file, or a terrain world), over many noise seeds.",
    )
    parser.add_argument("--world", default=None, help=f"a terrain world of config/worlds ({', '.join(list_worlds())}); default: the reference traverse")
    parser.add_argument("--scenario", type=Path, default=None, metavar="PATH",
                        help="a traverse scenario file (kind: traverse, e.g. from `python -m rover_sim.world.routes`) instead of the "
                             "reference traverse; not with --world")
    parser.add_argument("--soil-map", default=None, choices=MAP_KINDS,
                        help="with --world: also run the soil bank (estimator soil_map) on the world's true map, an orbital map derived from it, "
                             "or none (every soil equally likely); default: the single-soil estimators only")
    parser.add_argument("--map-error", type=float, default=0.3, help="--soil-map orbital: fraction of the area misclassified in blobs, [0, 0.9] (default 0.3)")
    parser.add_argument("--map-shift-m", type=float, default=0.0, help="--soil-map orbital: boundary shift [m] (default 0; counts in --map-error)")
    parser.add_argument("--map-pixel-m", type=float, default=None, help="--soil-map orbital: the orbiter's pixel [m], a multiple of the world's cell (default: the cell; counts in --map-error)")
    parser.add_argument("--no-torque-evidence", action="store_true", help="the soil bank ignores the torques even where the sensors measure them")
    parser.add_argument("--evidence-length", type=float, default=EVIDENCE_LENGTH, metavar="M",
                        help=f"the soil bank's evidence memory and class-indicator correlation length [m], > 0 (default {EVIDENCE_LENGTH:g})")
    parser.add_argument("--seeds", type=int, default=20, help="number of noise seeds (default 20)")
    parser.add_argument("--first-seed", type=int, default=1000, help="seeds are first-seed .. first-seed+N-1 (default 1000; seeds < 1000 are kept for tuning)")
    parser.add_argument("--out", type=Path, default=Path("out/localization"), help="output directory (default out/localization)")
    parser.add_argument("--sensors", default=DEFAULT_SENSOR_SET, help=f"sensor set of config/sensor_sets.yaml (default {DEFAULT_SENSOR_SET}: no heading sensor)")
    parser.add_argument("--truth-model", default=PAPER, choices=VEHICLE_MODELS,
                        help="vehicle model of the simulated truth (default paper; per_wheel adds a structural model error: the estimator keeps paper)")
    parser.add_argument("--assumed-soil", default=None,
                        help="soil the slip-corrected estimator assumes (default drift; on a --scenario, its soil; on a --world, its prevailing class)")
    parser.add_argument("--soil-error", type=float, default=None,
                        help=f"relative mis-modelling of the assumed soil: c up, phi and rho down (default {DEFAULT_SOIL_ERROR:g}; "
                             "on a generated route --scenario, the route's soil_error)")
    parser.add_argument("--soil-tolerance", type=float, default=ModelUncertainty.soil_error_tolerance,
                        help="the soil error the slip-corrected estimators tolerate, 1-sigma relative per parameter, in (0, 0.9] "
                             f"(default {ModelUncertainty.soil_error_tolerance:g}, METHOD §7's 10 %%; e.g. smaller with --soil-error 0: soils known)")
    parser.add_argument("--soil-error-draw", action="store_true", help="draw each seed's soil error signs (c, phi, rho) at random, same magnitude")
    parser.add_argument("--slope-noise-deg", type=float, default=None, help="white noise of the slope the accelerometer sees [deg] (default: the sensor set's)")
    parser.add_argument("--slope-drift-deg", type=float, default=None, help="amplitude of its slow drift [deg] (default: the sensor set's)")
    parser.add_argument("--set-point-change-probability", type=float, default=ModelUncertainty.set_point_change_probability, metavar="P",
                        help="prior probability per period of a set-point change in the estimators' rim-speed state (two-mode IMM: "
                             f"held / changing set point; default {ModelUncertainty.set_point_change_probability:g})")
    parser.add_argument("--no-rim-speed-state", action="store_true",
                        help="no rim-speed state: every period's encoder rates are used as measured (the estimators before it)")
    parser.add_argument("--sensor-rates", default=None, metavar="J,I",
                        help="draw the sensors at J Hz (joint_states) and I Hz (imu/data), each in "
                             f"[{MIN_SENSOR_RATE_HZ:g}, {MAX_RATE_HZ:g}], with random phases and {1e3 * SENSOR_RATE_STAMP_JITTER_S:g} ms stamp jitter, "
                             "and integrate them into the 60 s periods (PeriodIntegrator); default: the 60 s epochs (METHOD 7)")
    parser.add_argument("--workers", type=int, default=None, help="processes in the pool (default: the CPU count)")
    parser.add_argument("--no-figures", action="store_true", help="write results.json only")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: must be at least 1")
    for name in ("slope_noise_deg", "slope_drift_deg"):
        value = getattr(args, name)
        if value is not None and not 0.0 <= value <= 10.0:
            parser.error(f"--{name.replace('_', '-')} {value}: allowed range is [0, 10]")
    if args.world is not None and args.scenario is not None:
        parser.error(f"--scenario {args.scenario} with --world {args.world}: allowed is one of them (a traverse scenario file or a terrain world)")
    args.scenario_config = None
    if args.scenario is not None:
        try:
            args.scenario_config = TraverseConfig.load(args.scenario)
            load_soil(args.scenario_config.soil)
        except ConfigError as exc:
            parser.error(f"--scenario: {exc}")
    if args.soil_error is None:
        route = scenario_record(args.scenario).get("route", {}) if args.scenario is not None else {}
        args.soil_error = float(route.get("soil_error", DEFAULT_SOIL_ERROR))
    if not -0.9 <= args.soil_error <= 0.9:
        parser.error(f"--soil-error {args.soil_error}: allowed range is [-0.9, 0.9]")
    args.world_config = None
    if args.world is not None:
        try:
            args.world_config = load_world(args.world)
        except ConfigError as exc:
            parser.error(f"--world: {exc}")
    if args.soil_map is not None and args.world_config is None:
        parser.error("--soil-map needs --world NAME (the reference traverse has one soil)")
    if not 0.0 < args.soil_tolerance <= 0.9:
        parser.error(f"--soil-tolerance {args.soil_tolerance}: allowed range is (0, 0.9]")
    if not 0.0 <= args.map_error <= 0.9:
        parser.error(f"--map-error {args.map_error}: allowed range is [0, 0.9]")
    if not args.evidence_length > 0.0:
        parser.error(f"--evidence-length {args.evidence_length}: must be > 0 [m]")
    args.map_setup = None
    if args.soil_map is not None:
        try:
            args.map_setup = MapSetup(args.world_config, args.soil_map, args.map_error, args.map_shift_m, args.map_pixel_m, not args.no_torque_evidence,
                                      args.evidence_length)
            args.map_setup.soil_map(args.first_seed)  # a bad --map-* value: one line now, not in a worker
        except ConfigError as exc:
            parser.error(f"--soil-map {args.soil_map}: {exc}")
    if args.assumed_soil is None:
        if args.world_config is not None:
            args.assumed_soil = args.world_config.assumed_soil
        else:
            args.assumed_soil = "drift" if args.scenario_config is None else args.scenario_config.soil
    try:
        load_soil(args.assumed_soil)
    except ConfigError as exc:
        parser.error(f"--assumed-soil: {exc}")
    try:
        args.sensor_set = load_sensor_set(args.sensors)
    except ConfigError as exc:
        parser.error(f"--sensors: {exc}")
    args.rates = None
    if args.sensor_rates is not None:
        args.rates = parse_sensor_rates(args.sensor_rates)
        if args.rates is None:
            parser.error(f"--sensor-rates {args.sensor_rates!r}: allowed is two rates in Hz, joint_states,imu, "
                         f"each in [{MIN_SENSOR_RATE_HZ:g}, {MAX_RATE_HZ:g}] (e.g. 50,200); omit it for the 60 s epochs")
        if args.sensor_set.commanded_rate_sigma_rel is not None:
            parser.error(f"--sensor-rates with --sensors {args.sensors}: the sensor-rate streams carry no commanded wheel rate")
    p = args.set_point_change_probability
    if p is not None and not 0.0 < p < 1.0:
        parser.error(f"--set-point-change-probability {p}: allowed range is (0, 1)")
    if args.workers is not None and args.workers < 1:
        parser.error(f"--workers {args.workers}: must be at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    noise = args.sensor_set
    if args.slope_noise_deg is not None:
        noise = replace(noise, tilt_noise_deg=args.slope_noise_deg)
    if args.slope_drift_deg is not None:
        noise = replace(noise, tilt_drift_deg=args.slope_drift_deg)
    mismodel = Mismodel(args.assumed_soil, args.soil_error, args.soil_error_draw)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        change = None if args.no_rim_speed_state else args.set_point_change_probability
        uncertainty = ModelUncertainty(soil_error_tolerance=args.soil_tolerance, set_point_change_probability=change)
        truth, runs = run_study(seeds, noise, mismodel, executor=pool, truth_model=args.truth_model, world=args.world_config,
                                soil_map=args.map_setup, uncertainty=uncertainty, sensor_rates=args.rates, scenario=args.scenario_config,
                                batches=args.workers)
    truth_model = args.truth_model
    results = summarise(truth, runs, sensor_set=noise.name, truth_model=truth_model, mismodel=mismodel, sensor_rates=args.rates)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "study_config.json").write_text(json.dumps({
        **({"world": args.world} if args.world else {}),
        **(scenario_record(args.scenario) if args.scenario else {}),
        **({"soil_map": args.soil_map, "map_error": args.map_error, "map_shift_m": args.map_shift_m, "map_pixel_m": args.map_pixel_m,
            "map_stream": MAP_STREAM, "torque_evidence": not args.no_torque_evidence,
            "evidence_length_m": args.evidence_length} if args.soil_map else {}),
        "seeds": seeds, "hazard_seed": truth.hazards.seed, "sensor_set": noise.name, "sensor_noise": asdict(noise),
        **({"sensor_rates": asdict(args.rates), "sensor_streams": {str(r.seed): r.streams for r in runs}} if args.rates else {}),
        "truth_model": truth_model, "assumed_soil": args.assumed_soil, "soil_error": args.soil_error,
        "soil_error_draw": args.soil_error_draw, "soil_tolerance": args.soil_tolerance, "set_point_change_probability": None if args.no_rim_speed_state else args.set_point_change_probability,
        "set_point_rate_mps2": guidance_set_point_rate(truth), "soil_error_signs": {str(r.seed): r.soil_signs for r in runs},
    }, indent=2) + "\n")
    if not args.no_figures:
        from rover_sim.studies.localization_figures import write_figures

        write_figures(args.out, truth, runs, mismodel, noise)
    s = results["summary"]
    distance = results["traverse"]["length_m"]
    if args.world:
        w = results["world"]
        print(f"world {w['name']} (seed {w['seed']}): slopes up to {w['max_slope_on_path_deg']:.1f} deg on the path; time on "
              + ", ".join(f"{k} {100 * v:.0f} %" for k, v in w["segment_shares_of_time"].items()) + "; "
              + ", ".join(f"{k} {100 * v:.0f} %" for k, v in w["class_shares_of_time"].items())
              + f"; slip_corrected assumes {args.assumed_soil} everywhere (no map)"
              + ("" if w["soil_map"] is None else f"; soil_map: the soil bank on the {w['soil_map']['kind']} map"
                 + (f" ({100 * w['soil_map']['misclassified_fraction_mean']:.1f} % misclassified, mean over the seeds)" if "misclassified_fraction_mean" in w["soil_map"] else "")))
    print(f"traverse{f' {args.scenario}' if args.scenario else ''}: {distance:.1f} m in {results['traverse']['duration_h']:.2f} h, target reached: {results['traverse']['target_reached']}; "
          f"sensors {noise.name}"
          + (f" at {args.rates.joint_states_hz:g} Hz (joint_states) / {args.rates.imu_hz:g} Hz (imu/data) integrated into the periods"
             if args.rates else "")
          + f", truth model {truth_model}, soil error {'drawn' if args.soil_error_draw else 'fixed'} {args.soil_error:g}")
    lo, hi = s["nees_band_95"]["position_2dof"]
    hlo, hhi = s["nees_band_95"]["heading_1dof"]
    print(f"{'method':<18} {'median final [m]':>16} {'p95 [m]':>8} {'% dist':>7} {'heading med/p95 [deg]':>22}   NEES pos at 25/50/75/100 % [{lo:.2f}, {hi:.2f}]   heading [{hlo:.2f}, {hhi:.2f}]")
    for method in runs[0].tracks:
        e = s[method]
        pos = " ".join(f"{v:6.2f}" for v in e["nees_position"].values())
        head = " ".join(f"{v:6.2f}" for v in e["nees_heading"].values())
        print(f"{method:<18} {e['final_error_m']['median']:>16.2f} {e['final_error_m']['p95']:>8.2f} {e['final_error_pct_of_distance']['median']:>7.2f} "
              f"{e['final_heading_error_deg']['median']:>10.2f} / {e['final_heading_error_deg']['p95']:<9.2f}   {pos}   {head}")
    print(f"improvement ratio (median): {s['improvement_ratio_median']:.2f} over dead reckoning, {s['improvement_ratio_vs_steering_median']:.2f} over steering odometry "
          f"({len(seeds)} seeds, {time.perf_counter() - started:.1f} s)")
    print(f"results: {args.out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
