"""localization_campaign (issue 20, item 2): routes x seeds, pooled as the study pools seeds, on a
process pool or a Dask cluster with the same numbers. Two short routes (1004, 1005: about 4 h each)
x 2 seeds keep it to seconds; the accuracy of a full campaign is docs/localization.md's."""
from __future__ import annotations

import json

import numpy as np
import pytest

from rover_sim.studies.localization_campaign import main, route_shares
from rover_sim.studies.localization_metrics import nees_band
from rover_sim.studies.localization_study import METHODS, pooled_summary
from rover_sim.studies.localization_study import main as study_main

ROUTES = ["--routes", "2", "--first-route", "1004", "--seeds", "2"]


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign_local")
    assert main([*ROUTES, "--workers", "2", "--out", str(out)]) == 0
    return out, json.loads((out / "campaign.json").read_text())


def test_the_campaign_pools_every_run_of_every_route(local_campaign):
    """campaign.json: the runs asked for; its summary has the study's keys and is the pool of the
    routes' runs, each run's error as a share of its own route's distance (computed here by hand);
    every route entry carries its parameters and the summary of its results file; figures drawn."""
    out, campaign = local_campaign
    meta = campaign["campaign"]
    assert (meta["route_seeds"], meta["seeds"], meta["runs"], meta["scheduler"]) == ([1004, 1005], [1000, 1001], 4, "local")
    assert [r["seed"] for r in campaign["routes"]] == [1004, 1005]
    shares, nees = [], []
    for route in campaign["routes"]:
        results = json.loads((out / "routes" / f"route_{route['seed']}.json").read_text())
        assert route["summary"] == results["summary"] and set(route["summary"]) == set(campaign["summary"])
        assert route["parameters"]["seed"] == route["seed"] and route["traverse"]["target_reached"]
        assert (out / route["scenario"]).read_text().startswith("#")
        distance = results["traverse"]["length_m"]
        shares += [100.0 * r["slip_corrected"]["final_error_m"] / distance for r in results["runs"]]
        nees += [r["slip_corrected"]["nees_position"] for r in results["runs"]]
    pooled = campaign["summary"]["slip_corrected"]
    assert pooled["final_error_pct_of_distance"]["median"] == pytest.approx(np.median(shares), rel=1e-12)
    assert pooled["final_error_pct_of_distance"]["p95"] == pytest.approx(np.percentile(shares, 95), rel=1e-12)
    assert list(pooled["nees_position"].values()) == pytest.approx(np.mean(nees, axis=0).tolist(), rel=1e-12)
    assert campaign["summary"]["nees_band_95"]["position_2dof"] == pytest.approx(list(nees_band(4, 2)))
    for name in ("fig_campaign_error.png", "fig_campaign_nees.png"):
        assert (out / name).stat().st_size > 10_000


def assert_same_numbers(a, b, path="summary"):
    """Two JSON values equal but for their floats, which agree to 1e-9 (relative): a route's seeds
    stepped as one batch or in other batches are the same runs to rounding."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for key in a:
            assert_same_numbers(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b)):
            assert_same_numbers(x, y, f"{path}[{k}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


def test_a_campaign_route_is_the_study_of_its_scenario_file(local_campaign, tmp_path):
    """One code path: ``localization_study --scenario routes/route_1005.yaml`` with the same seeds
    gives that route's summary (the file written is the route that ran), to rounding: the study
    steps its seeds in one batch per worker, the campaign a route's seeds in one batch."""
    out, campaign = local_campaign
    assert study_main(["--scenario", str(out / "routes" / "route_1005.yaml"), "--seeds", "2", "--workers", "1", "--no-figures",
                       "--out", str(tmp_path)]) == 0
    assert_same_numbers(json.loads((tmp_path / "results.json").read_text())["summary"], campaign["routes"][1]["summary"])


def test_a_route_s_own_soil_error_as_its_tolerance(tmp_path):
    """``--soil-tolerance route``: route 1004 (soil error 0.112) runs with tolerance 0.112, as
    ``localization_study --scenario`` of its file with ``--soil-tolerance 0.112``."""
    out = tmp_path / "campaign"
    assert main(["--routes", "1", "--first-route", "1004", "--seeds", "1", "--soil-tolerance", "route", "--workers", "1", "--no-figures",
                 "--out", str(out)]) == 0
    route = json.loads((out / "campaign.json").read_text())["routes"][0]
    assert route["mismodel"]["soil_error"] == route["mismodel"]["soil_tolerance"] == 0.112
    assert study_main(["--scenario", str(out / "routes" / "route_1004.yaml"), "--seeds", "1", "--soil-tolerance", "0.112", "--workers", "1",
                       "--no-figures", "--out", str(tmp_path / "study")]) == 0
    assert json.loads((tmp_path / "study" / "results.json").read_text())["summary"] == route["summary"]


def test_routes_stepped_as_one_batch_are_the_routes_stepped_alone(tmp_path):
    """``--routes-per-task 2``: both routes' runs one batch (each run on its route's soil, pose,
    tolerance and set-point rate; the shorter route's runs leave the batch when it ends) give
    the campaign of one route per task, to rounding."""
    summaries = {}
    for per_task in ("1", "2"):
        out = tmp_path / per_task
        assert main([*ROUTES, "--soil-tolerance", "route", "--routes-per-task", per_task, "--workers", "1", "--no-figures",
                     "--out", str(out)]) == 0
        summaries[per_task] = json.loads((out / "campaign.json").read_text())
    assert summaries["2"]["campaign"]["routes_per_task"] == 2
    durations = [r["traverse"]["duration_h"] for r in summaries["2"]["routes"]]
    assert durations[0] != durations[1]  # the batch shrinks
    for key in ("summary", "route_shares", "routes"):
        assert_same_numbers(summaries["2"][key], summaries["1"][key], key)


def test_the_campaign_on_a_dask_cluster_equals_the_local_one(local_campaign, tmp_path):
    """``--scheduler ADDRESS`` on a two-worker LocalCluster: the same campaign.json but its record
    of the scheduler and the wall time."""
    from distributed import LocalCluster

    _, local = local_campaign
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert main([*ROUTES, "--scheduler", cluster.scheduler_address, "--no-figures", "--out", str(tmp_path)]) == 0
    remote = json.loads((tmp_path / "campaign.json").read_text())
    assert remote["campaign"]["scheduler"] == cluster.scheduler_address
    for key in ("summary", "route_shares", "routes"):
        assert remote[key] == local[key], key


def test_pooled_summary_takes_each_run_s_share_of_its_own_distance():
    """Runs of 100 m and 400 m: the medians are of each run's share of its distance, the gains of
    those shares; over equal distances the gains are those of metres, as the single-route study's."""
    def run(error_m: float) -> dict:
        return {"final_error_m": error_m, "rmse_m": error_m, "final_heading_error_deg": 1.0, "nees_position": [2.0] * 4, "nees_heading": [1.0] * 4}

    per_run = [{"dead_reckoning": run(10.0), "steering_odometry": run(4.0), "slip_corrected": run(1.0)},
               {"dead_reckoning": run(20.0), "steering_odometry": run(8.0), "slip_corrected": run(4.0)}]
    mixed = pooled_summary(per_run, [100.0, 400.0], METHODS)
    assert mixed["slip_corrected"]["final_error_pct_of_distance"]["median"] == pytest.approx(1.0)  # 1 % and 1 %
    assert mixed["improvement_ratio_median"] == pytest.approx(7.5 / 1.0)  # (10 % + 5 %) / 2 over 1 %
    equal = pooled_summary(per_run, [100.0, 100.0], METHODS)
    assert equal["improvement_ratio_median"] == pytest.approx(15.0 / 2.5)
    assert equal["slip_corrected"]["nees_position_in_band"] and equal["slip_corrected"]["nees_heading_in_band"]


def test_route_shares_count_the_routes_that_meet_each_goal():
    def route(gain: float, steering: float, in_band: bool) -> dict:
        return {"summary": {"improvement_ratio_median": gain, "improvement_ratio_vs_steering_median": steering,
                            "slip_corrected": {"nees_position_in_band": in_band, "nees_heading_in_band": True}},
                "traverse": {"target_reached": True}}

    shares = route_shares([route(12.0, 3.9, True), route(10.0, 4.0, False), route(9.9, 6.0, True), route(30.0, 5.0, True)])
    assert shares["gain_over_dead_reckoning_ge_10"] == 0.75 and shares["gain_over_steering_ge_4"] == 0.75
    assert shares["nees_position_in_band"] == 0.75 and shares["nees_heading_in_band"] == 1.0 and shares["target_reached"] == 1.0
    assert (shares["gain_over_dead_reckoning_min"], shares["gain_over_steering_min"]) == (9.9, 3.9)


@pytest.mark.parametrize("argv, named", [
    (["--routes", "0"], "--routes 0"),
    (["--seeds", "0"], "--seeds 0"),
    (["--first-route", "-1"], "--first-route -1"),
    (["--soil-tolerance", "0"], "--soil-tolerance 0"),
    (["--soil-tolerance", "roads"], "--soil-tolerance roads"),
    (["--soil-error", "1.5"], "--soil-error 1.5"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "--workers 2"),
    (["--routes-per-task", "0"], "--routes-per-task 0"),
    (["--sensors", "no_such_set"], "--sensors"),
])
def test_a_bad_argument_is_one_line_naming_it(argv, named, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--out", "/nonexistent/never_written"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert named in err and err.count("\n") == 1


def test_a_scheduler_address_that_is_not_one_is_one_line(capsys, tmp_path):
    assert main(["--routes", "1", "--seeds", "1", "--scheduler", "nonsense://x", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--scheduler nonsense://x" in err and "tcp://host:8786" in err and err.count("\n") == 1
    assert not (tmp_path / "campaign.json").exists()
