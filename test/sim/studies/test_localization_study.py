"""The localization study end to end as docs/localization.md publishes it (20 seeds, paper
sensors, paper truth): its numbers, the JSON shape of issue 10 and the figures."""
from __future__ import annotations

import json
import math

import pytest

from dataclasses import fields, replace

import numpy as np

from rover_slip_loc.physics.config import load_rover
from rover_sim.studies.localization_metrics import nees_band
from rover_sim.studies.localization_study import METHODS, main
from rover_sim.world.sensor_rate_periods import sensor_rate_measurements
from rover_sim.world.sensors import JITTER_CLIP, SensorNoise, sample_measurements
from rover_sim.world.traverse import TraverseConfig, run_traverse

FIGURES = ["fig10_traverse.png", "fig11_speed.png", "fig12_steering_1R.png", "fig13_trajectories.png",
           "fig14_errors.png", "fig15_assumed_slope.png", "fig16_speed_yaw_rate.png", "fig17_nees.png"]

# docs/localization.md, "Result" (`localization_study --seeds 20`, seeds 1000-1019), as printed,
# with half a unit of the last printed digit as tolerance: every noise draw comes from a fixed
# seed, so the study is deterministic up to floating-point differences between machines.
PUBLISHED = {  # method -> (median final error [m], p95 [m], median % of distance, median final heading error [deg])
    "dead_reckoning": (48.41, 138.25, 12.19, 12.21),
    "steering_odometry": (22.06, 24.05, 5.55, 2.92),
    "slip_corrected": (2.57, 6.48, 0.65, 0.43),
}
PUBLISHED_NEES = {  # slip_corrected: mean NEES at 25/50/75/100 % of the traverse
    "position": (1.75, 1.91, 1.51, 1.40),
    "heading": (0.86, 0.91, 0.86, 0.56),
}
PUBLISHED_RATIOS = (18.85, 8.59)  # over dead reckoning, over steering odometry
PUBLISHED_TRAVERSE = {"length_m": (397.2, 0.05), "duration_h": (11.00, 0.005), "final_distance_to_target_m": (0.45, 0.005)}


def test_nees_band_is_the_issue_s():
    assert nees_band(20, 2) == pytest.approx((1.22, 2.97), abs=5e-3)
    assert nees_band(20, 1) == pytest.approx((0.48, 1.71), abs=5e-3)


def test_published_study(tmp_path, capsys):
    assert main(["--seeds", "20", "--workers", "2", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"sensor_set", "truth_model", "mismodel", "traverse", "runs", "summary"}
    assert (results["sensor_set"], results["truth_model"]) == ("paper", "paper")
    assert results["mismodel"] == {"assumed_soil": "drift", "soil_error": 0.1, "soil_error_draw": False}
    assert set(results["traverse"]) == {"length_m", "duration_h", "target_reached", "final_distance_to_target_m"}
    assert results["traverse"]["target_reached"] is True
    for key, (published, tolerance) in PUBLISHED_TRAVERSE.items():
        assert results["traverse"][key] == pytest.approx(published, abs=tolerance), key
    assert [r["seed"] for r in results["runs"]] == list(range(1000, 1020))
    for run in results["runs"]:
        assert set(run) == {"seed", *METHODS}
        for method in METHODS:
            assert set(run[method]) == {"final_error_m", "rmse_m", "final_heading_error_deg", "nees_position", "nees_heading"}
            assert all(math.isfinite(v) for v in (*run[method]["nees_position"], *run[method]["nees_heading"]))
            assert all(math.isfinite(run[method][k]) for k in ("final_error_m", "rmse_m", "final_heading_error_deg"))
    summary = results["summary"]
    for method, (median, p95, percent, heading) in PUBLISHED.items():
        s = summary[method]
        assert s["final_error_m"]["median"] == pytest.approx(median, abs=5e-3), method
        assert s["final_error_m"]["p95"] == pytest.approx(p95, abs=5e-3), method
        assert s["final_error_pct_of_distance"]["median"] == pytest.approx(percent, abs=5e-3), method
        assert s["final_heading_error_deg"]["median"] == pytest.approx(heading, abs=5e-3), method
        assert set(s["nees_position"]) == set(s["nees_heading"]) == {"25%", "50%", "75%", "100%"}
    corrected = summary["slip_corrected"]
    assert tuple(corrected["nees_position"].values()) == pytest.approx(PUBLISHED_NEES["position"], abs=5e-3)
    assert tuple(corrected["nees_heading"].values()) == pytest.approx(PUBLISHED_NEES["heading"], abs=5e-3)
    assert corrected["nees_position_in_band"] and corrected["nees_heading_in_band"]
    ratios = (summary["improvement_ratio_median"], summary["improvement_ratio_vs_steering_median"])
    assert ratios == pytest.approx(PUBLISHED_RATIOS, abs=5e-3)
    for name in FIGURES:
        assert (tmp_path / name).stat().st_size > 10_000
    assert "improvement ratio" in capsys.readouterr().out


def test_sensor_set_and_truth_model_options(tmp_path):
    """A 2-seed run with a heading sensor, the per-wheel truth and drawn soil errors: the options
    reach results.json and study_config.json, and the heading sensor helps every estimator."""
    assert main(["--seeds", "2", "--workers", "2", "--no-figures", "--sensors", "paper_heading", "--truth-model", "per_wheel",
                 "--soil-error-draw", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    config = json.loads((tmp_path / "study_config.json").read_text())
    assert (results["sensor_set"], results["truth_model"], results["mismodel"]["soil_error_draw"]) == ("paper_heading", "per_wheel", True)
    assert config["sensor_noise"]["heading_sigma_deg"] == 0.1 and set(config["soil_error_signs"]) == {"1000", "1001"}
    for method in METHODS:
        assert results["summary"][method]["final_heading_error_deg"]["median"] < 0.5


def test_bad_arguments_exit_2(capsys):
    for argv, word in ((["--seeds", "0"], "--seeds"), (["--assumed-soil", "mud"], "known soils"), (["--soil-error", "5"], "allowed range"),
                       (["--sensors", "gps"], "allowed values are paper"), (["--truth-model", "bicycle"], "invalid choice"),
                       (["--world", "moon"], "known worlds: patches_flat"),
                       (["--set-point-change-probability", "1.5"], "allowed range is (0, 1)"),
                       (["--sensor-rates", "50"], "allowed is two rates in Hz"), (["--sensor-rates", "50,0"], "each in [1, 1000]"),
                       (["--sensor-rates", "50,x"], "joint_states,imu"), (["--sensor-rates", "nan,200"], "allowed is two rates"),
                       (["--sensor-rates", "50,2000"], "each in [1, 1000]"), (["--sensor-rates", "50,200,10"], "allowed is two rates"),
                       (["--sensor-rates", "50,200", "--sensors", "paper_commanded_rate"], "carry no commanded wheel rate")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert word in err and err.count("\n") == 1  # one line


def test_a_world_study(tmp_path, capsys):
    """``--world`` (2 seeds, with figures): the world's truth, the single-soil baseline with the
    world's prevailing soil, the world section and the p95 in % of distance; fig10 is the world."""
    assert main(["--world", "rolling", "--seeds", "2", "--workers", "2", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    config = json.loads((tmp_path / "study_config.json").read_text())
    world = results["world"]
    assert (world["name"], world["seed"], world["assumed_soil"], world["soil_map"]) == ("rolling", 1302, "mixed", None)  # None: no soil bank ran
    assert config["world"] == "rolling" and config["hazard_seed"] == 1302
    assert results["mismodel"]["assumed_soil"] == "mixed"  # the prevailing class, not the reference's drift
    assert results["traverse"]["target_reached"] is True and 300.0 < results["traverse"]["length_m"] < 450.0
    assert sum(world["segment_shares_of_time"].values()) == pytest.approx(1.0)
    assert sum(world["class_shares_of_time"].values()) == pytest.approx(1.0)
    assert 0.0 < world["max_slope_on_path_deg"] <= world["max_slope_deg"] == pytest.approx(8.0)
    for method in METHODS:
        pct = results["summary"][method]["final_error_pct_of_distance"]
        assert pct["p95"] >= pct["median"] > 0.0
    assert (tmp_path / "fig10_world.png").stat().st_size > 10_000 and not (tmp_path / "fig10_traverse.png").exists()
    assert "world rolling (seed 1302)" in capsys.readouterr().out


def test_a_world_study_with_an_orbital_soil_map(tmp_path):
    """``--soil-map orbital --map-error 0.3`` (1 seed, with figures): the soil bank runs beside
    the single-soil estimators on a map whose realised misclassification is the asked one, drawn
    from the recorded stream; the world's summary carries the heading-within-2-sigma share and
    the heading-error rate per segment type; fig18 is drawn."""
    assert main(["--world", "patches_flat", "--soil-map", "orbital", "--map-error", "0.3", "--seeds", "1", "--workers", "1",
                 "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    config = json.loads((tmp_path / "study_config.json").read_text())
    soil_map = results["world"]["soil_map"]
    assert soil_map["kind"] == "orbital" and soil_map["misclassified_fraction_mean"] == pytest.approx(0.3, abs=0.011)
    assert soil_map["seeds"]["1000"]["errors"]["misclassified_fraction"] == 0.3
    assert (config["soil_map"], config["map_error"], config["map_stream"]) == ("orbital", 0.3, 17)
    s = results["summary"]
    assert set(s) >= {"soil_map", "slip_corrected"}
    for method in ("soil_map", "slip_corrected"):
        assert s[method]["final_heading_within_2sigma_share"] in (0.0, 1.0)  # one seed
        rates = s[method]["heading_error_rate_degph_by_segment"]
        assert rates["flat"] > 0.0 and rates["up_down"] is None and rates["across"] is None  # a flat world
    assert (tmp_path / "fig18_heading_by_segment.png").stat().st_size > 10_000


def test_soil_map_arguments_exit_2(capsys):
    for argv, word in ((["--soil-map", "truth"], "--soil-map needs --world"),
                       (["--world", "slopes", "--soil-map", "orbital", "--map-error", "0.95"], "allowed range is [0, 0.9]"),
                       (["--world", "slopes", "--soil-map", "orbital", "--map-pixel-m", "3"], "whole multiple"),
                       (["--world", "slopes", "--soil-map", "truth", "--evidence-length", "0"], "must be > 0")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert word in err and err.count("\n") == 1, err


def _rows_from(trajectory, first: int):
    """``trajectory`` from row ``first`` on (every per-row array sliced)."""
    n = len(trajectory.t)
    return replace(trajectory, **{f.name: getattr(trajectory, f.name)[first:] for f in fields(trajectory)
                                  if isinstance(getattr(trajectory, f.name), np.ndarray) and len(getattr(trajectory, f.name)) == n})


def test_sensor_rate_path_carries_the_epochs_noise_of_the_seed():
    """Paper sensors at 50 Hz / 200 Hz, 1 ms jitter, over rows 25-39 of the reference traverse: the
    noise of each integrated period (the paper run minus the perfect run of the same seed, whose
    stamps are the same) is the 60 s epoch's noise of that seed (sample_measurements, paper minus
    perfect): the wheel rates' and the gyro's to 1e-6 of their sigma (both are linear in the
    samples, pinned exactly), the specific force's to 5 % of the tilt sigma (first order in the
    tilt; the drift at the epoch's end, not over the period). Unpaired draws differ by ~1.4 sigma."""
    rover = load_rover()
    truth = run_traverse(rover, replace(TraverseConfig.load(), max_duration=39 * 60.0)).trajectory
    tr = _rows_from(truth, 25)
    paper = SensorNoise()
    args = (rover.wheel_radius, rover.gravity)
    noisy, record = sensor_rate_measurements(tr, paper, 1003, *args, joint_rate_hz=50.0, imu_rate_hz=200.0, stamp_jitter_s=1e-3)
    clean, _ = sensor_rate_measurements(tr, SensorNoise.perfect(), 1003, *args, joint_rate_hz=50.0, imu_rate_hz=200.0, stamp_jitter_s=1e-3)
    epochs = sample_measurements(tr, paper, 1003, *args)
    exact = sample_measurements(tr, SensorNoise.perfect(), 1003, *args)
    assert record["period_means_pinned"] == len(tr.t)  # every period but the one held after the end
    noise_of = lambda ms, zero, name: np.array([np.atleast_1d(getattr(m, name)) - np.atleast_1d(getattr(z, name))  # noqa: E731
                                                for m, z in zip(ms, zero)])
    sigma_rate = np.array([paper.filter_noise().wheel_rate_sigma(m.wheel_rates, rover.wheel_radius) for m in exact])
    rate_got, rate_want = noise_of(noisy, clean, "wheel_rates"), noise_of(epochs, exact, "wheel_rates")
    assert np.max(np.abs(rate_got - rate_want) / sigma_rate) < 1e-6
    sigma_gyro = math.radians(paper.yaw_rate_sigma_degps)
    assert np.max(np.abs(noise_of(noisy, clean, "yaw_rate") - noise_of(epochs, exact, "yaw_rate"))) < 1e-6 * sigma_gyro
    sigma_force = math.radians(paper.tilt_noise_deg) * rover.gravity
    assert np.max(np.abs(noise_of(noisy, clean, "specific_force") - noise_of(epochs, exact, "specific_force"))) < 0.05 * sigma_force
    assert np.std(rate_want / sigma_rate) > 0.5  # the noise is there to compare


def test_sensor_rate_path_without_noise_is_the_60s_contract():
    """Perfect sensors at 10 Hz (joint_states) / 50 Hz (imu/data), 1 ms jitter, random phases,
    over rows 25-39 of the reference traverse (t_0 = 1500 s; the turn's steer starts at row 34):
    the integrated periods are the 60 s epochs (row k-1's rates and steering, the period's mean
    yaw rate, the specific force; the first epoch row 0's), each within the straddle bound
    ``(|c_k - c_(k-1)| + |c_(k+1) - c_k|) ds / T`` (ds the longest sample interval, 1.9 / f: the
    sample after a node describes the interval before it, and the boundary angle is
    interpolated across it), at most 6e-5 of the steer's 0.0177 rad step: a period off by one fails."""
    rover = load_rover()
    truth = run_traverse(rover, replace(TraverseConfig.load(), max_duration=39 * 60.0)).trajectory
    tr = _rows_from(truth, 25)
    assert len(tr.t) == 15 and tr.t[0] == 1500.0
    rates = {"joint_rate_hz": 10.0, "imu_rate_hz": 50.0}
    got, record = sensor_rate_measurements(tr, SensorNoise.perfect(), 3, rover.wheel_radius, rover.gravity, stamp_jitter_s=1e-3, **rates)
    want = sample_measurements(tr, SensorNoise.perfect(), 3, rover.wheel_radius, rover.gravity)
    assert [m.stamp for m in got] == [m.stamp for m in want] == list(tr.t)
    T = 60.0
    for name, rate in (("wheel_rates", "joint_rate_hz"), ("steer", "joint_rate_hz"), ("yaw_rate", "imu_rate_hz"),
                       ("specific_force", "imu_rate_hz")):
        c = np.array([np.atleast_1d(getattr(m, name)) for m in want])
        g = np.array([np.atleast_1d(getattr(m, name)) for m in got])
        step = np.abs(np.diff(c, axis=0))
        bound = (np.vstack([0 * c[:1], step]) + np.vstack([step, 0 * c[:1]])) * (1.0 + 2.0 * JITTER_CLIP) / (rates[rate] * T) + 1e-9
        assert np.all(np.abs(g - c) <= bound), name
    steer = np.array([m.steer for m in want])
    assert np.max(np.abs(np.diff(steer, axis=0))) == pytest.approx(0.0177, abs=1e-4)
    assert np.max(np.abs(np.array([m.steer for m in got]) - steer)) < 6e-5
    assert record["seed"] == 3 and record["stream_seeds"]["gyro"] == [3, 106]
    samples = record["samples"]
    assert samples["joint_states"]["used"] == pytest.approx(10.0 * 15 * T, abs=1) and samples["imu/data"]["used"] == pytest.approx(50.0 * 15 * T, abs=1)


def test_a_sensor_rate_study(tmp_path):
    """``--sensor-rates 1,2`` (1 seed): every row's period integrated from 1 Hz / 2 Hz samples, all
    used; the rates and each seed's streams (phases, stream seeds) reach results.json and
    study_config.json; the slip correction still ends within 3 % of the distance."""
    assert main(["--sensor-rates", "1,2", "--seeds", "1", "--workers", "1", "--no-figures", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    config = json.loads((tmp_path / "study_config.json").read_text())
    assert results["sensor_rates"] == config["sensor_rates"] == {"joint_states_hz": 1.0, "imu_hz": 2.0, "stamp_jitter_s": 0.001}
    streams = config["sensor_streams"]["1000"]
    assert streams["stream_seeds"]["joint_states_stamps"] == [1000, 101] and 0.0 <= streams["phase_s"]["imu/data"] < 0.5
    duration = results["traverse"]["duration_h"] * 3600.0 + 60.0  # the periods (t_k - T, t_k] of every row
    assert streams["samples"]["joint_states"]["used"] == pytest.approx(duration, abs=1)
    assert streams["samples"]["imu/data"]["used"] == pytest.approx(2.0 * duration, abs=1)
    assert sum(streams["samples"]["imu/data"].values()) == streams["samples"]["imu/data"]["used"]
    assert 0.0 < results["summary"]["slip_corrected"]["final_error_pct_of_distance"]["median"] < 3.0


def test_the_set_point_rate_is_the_scenario_guidance_s():
    """The study's filters assume the set-point rate of the scenario's own guidance (its
    proportional approach, Vd^2 / r): the reference traverse's is the estimators' default to 0.1 %,
    a route at twice the speed gets four times it, a world its own guidance's."""
    from rover_slip_loc.estimation.estimators import ModelUncertainty
    from rover_sim.studies.localization_study import guidance_set_point_rate
    from rover_sim.world.traverse import TraverseRun
    from rover_sim.world.world_traverse import WorldRun
    from rover_sim.world.worlds import load_world

    cfg = TraverseConfig.load()
    reference = guidance_set_point_rate(TraverseRun(cfg, None, None, None))
    assert reference == pytest.approx(cfg.target_speed**2 / cfg.approach_radius) == pytest.approx(ModelUncertainty.set_point_rate, rel=1e-3)
    fast = guidance_set_point_rate(TraverseRun(replace(cfg, target_speed=2 * cfg.target_speed), None, None, None))
    assert fast == pytest.approx(4 * reference)
    world = load_world("patches_flat")
    assert guidance_set_point_rate(WorldRun(world, None)) == pytest.approx(world.guidance.target_speed**2 / world.guidance.approach_radius)


def test_a_route_study(tmp_path, capsys):
    """``--scenario`` on a generated route (seed 389: about 200 m in about 4 h, the shortest
    max_duration_h of seeds 1-999; 1 seed): the truth is the route's traverse (its length, hazards and target), the
    slip-corrected estimator assumes the route's soil and its soil error, and study_config.json
    records the file and the route's draws."""
    from rover_sim.world.routes import draw_route, write_route

    spec = draw_route(389)
    route = write_route(spec, tmp_path / "route_389.yaml")
    out = tmp_path / "study"
    assert main(["--scenario", str(route), "--seeds", "1", "--first-seed", "1", "--no-figures", "--workers", "1", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    config = json.loads((out / "study_config.json").read_text())
    truth = run_traverse(load_rover(), TraverseConfig.load(route))
    assert results["traverse"]["length_m"] == pytest.approx(truth.trajectory.distance, rel=1e-9)
    assert results["traverse"]["target_reached"] is True
    assert results["traverse"]["duration_h"] == pytest.approx(truth.trajectory.t[-1] / 3600.0)
    assert results["mismodel"]["assumed_soil"] == config["assumed_soil"] == spec.soil
    assert results["mismodel"]["soil_error"] == config["soil_error"] == spec.soil_error != 0.1
    assert config["scenario"] == str(route) and config["route"]["seed"] == 389 and config["hazard_seed"] == spec.hazard_seed
    assert [r["seed"] for r in results["runs"]] == [1]
    assert f"traverse {route}:" in capsys.readouterr().out


def test_scenario_arguments_exit_2(tmp_path, capsys):
    from rover_slip_loc.resources import config_path

    bad_soil = tmp_path / "mud.yaml"
    bad_soil.write_text(config_path("scenarios", "reference_traverse.yaml").read_text().replace("soil: drift", "soil: mud"))
    for argv, word in ((["--scenario", str(config_path("scenarios", "reference_traverse.yaml")), "--world", "rolling"], "allowed is one of them"),
                       (["--scenario", str(tmp_path / "none.yaml")], "cannot read config file"),
                       (["--scenario", str(config_path("scenarios", "loop_cloddy.yaml"))], "expected 'traverse'"),
                       (["--scenario", str(bad_soil)], "known soils")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert word in err and err.count("\n") == 1, err
