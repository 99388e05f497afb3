"""A short localization study end to end: the JSON shape of the issue and the figures."""
from __future__ import annotations

import json
import math

from rover_sim.localization_study import main

FIGURES = ["fig10_traverse.png", "fig11_speed.png", "fig12_steering_1R.png", "fig13_trajectories.png",
           "fig14_errors.png", "fig15_assumed_slope.png", "fig16_speed_yaw_rate.png"]


def test_short_study(tmp_path, capsys):
    assert main(["--seeds", "2", "--workers", "2", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"truth_model", "traverse", "runs", "summary"}
    assert results["truth_model"] == "paper"
    assert set(results["traverse"]) == {"length_m", "duration_h", "target_reached", "final_distance_to_target_m"}
    assert results["traverse"]["target_reached"] is True
    assert 380 < results["traverse"]["length_m"] < 460
    assert [r["seed"] for r in results["runs"]] == [1000, 1001]
    for run in results["runs"]:
        assert set(run) == {"seed", "dead_reckoning", "slip_corrected"}
        for method in ("dead_reckoning", "slip_corrected"):
            assert set(run[method]) == {"final_error_m", "rmse_m", "final_heading_error_deg"}
            assert all(math.isfinite(v) for v in run[method].values())
    summary = results["summary"]
    assert set(summary) == {"dead_reckoning", "slip_corrected", "improvement_ratio_median"}
    for method in ("dead_reckoning", "slip_corrected"):
        assert set(summary[method]) == {"final_error_m", "final_error_pct_of_distance"}
        assert set(summary[method]["final_error_m"]) == {"median", "p95"}
    assert summary["improvement_ratio_median"] > 1.0
    for name in FIGURES:
        assert (tmp_path / name).stat().st_size > 10_000
    assert "improvement ratio" in capsys.readouterr().out


def test_per_wheel_truth_is_a_structural_model_error(tmp_path):
    """--truth-model per_wheel simulates the world with per-wheel slip and the electronic
    differential while the slip-corrected estimator keeps the paper model: it still runs to
    the target, and the report says which truth it had."""
    assert main(["--seeds", "1", "--workers", "1", "--no-figures", "--truth-model", "per_wheel", "--out", str(tmp_path / "pw")]) == 0
    assert main(["--seeds", "1", "--workers", "1", "--no-figures", "--out", str(tmp_path / "paper")]) == 0
    per_wheel, paper = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("pw", "paper"))
    assert per_wheel["truth_model"] == "per_wheel" and paper["truth_model"] == "paper"
    assert json.loads((tmp_path / "pw" / "study_config.json").read_text())["truth_model"] == "per_wheel"
    assert per_wheel["traverse"]["target_reached"] is True
    assert per_wheel["traverse"]["length_m"] != paper["traverse"]["length_m"]  # another world
    for method in ("dead_reckoning", "slip_corrected"):
        assert math.isfinite(per_wheel["runs"][0][method]["final_error_m"])


def test_bad_arguments_exit_2(capsys):
    import pytest

    for argv, word in ((["--seeds", "0"], "--seeds"), (["--assumed-soil", "mud"], "known soils"), (["--soil-error", "5"], "allowed range"),
                       (["--truth-model", "rigid"], "choose from 'paper', 'per_wheel'")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert word in err and err.count("\n") == 1  # one line
