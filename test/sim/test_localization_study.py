"""The localization study end to end as docs/localization.md publishes it (20 seeds): its
numbers, the JSON shape of the issue and the figures."""
from __future__ import annotations

import json
import math

import pytest

from rover_sim.localization_study import main

FIGURES = ["fig10_traverse.png", "fig11_speed.png", "fig12_steering_1R.png", "fig13_trajectories.png",
           "fig14_errors.png", "fig15_assumed_slope.png", "fig16_speed_yaw_rate.png"]


# docs/localization.md, "Result" (`localization_study --seeds 20`, seeds 1000-1019), as printed,
# with half a unit of the last printed digit as tolerance: every noise draw comes from a fixed
# seed, so the study is deterministic up to floating-point differences between machines.
PUBLISHED = {  # method -> (median final error [m], p95 [m], median % of distance)
    "dead_reckoning": (13.52, 14.95, 3.25),
    "slip_corrected": (1.50, 3.45, 0.36),
}
PUBLISHED_RATIO = 9.0  # "Improvement ratio (median): 9.0x"
PUBLISHED_TRAVERSE = {"length_m": (415.8, 0.05), "duration_h": (11.47, 0.005), "final_distance_to_target_m": (0.44, 0.005)}


def test_published_study(tmp_path, capsys):
    assert main(["--seeds", "20", "--workers", "2", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"traverse", "runs", "summary"}
    assert set(results["traverse"]) == {"length_m", "duration_h", "target_reached", "final_distance_to_target_m"}
    assert results["traverse"]["target_reached"] is True
    for key, (published, tolerance) in PUBLISHED_TRAVERSE.items():
        assert results["traverse"][key] == pytest.approx(published, abs=tolerance), key
    assert [r["seed"] for r in results["runs"]] == list(range(1000, 1020))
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
    for method, (median, p95, percent) in PUBLISHED.items():
        assert summary[method]["final_error_m"]["median"] == pytest.approx(median, abs=5e-3), method
        assert summary[method]["final_error_m"]["p95"] == pytest.approx(p95, abs=5e-3), method
        assert summary[method]["final_error_pct_of_distance"]["median"] == pytest.approx(percent, abs=5e-3), method
    assert summary["improvement_ratio_median"] == pytest.approx(PUBLISHED_RATIO, abs=0.05)
    for name in FIGURES:
        assert (tmp_path / name).stat().st_size > 10_000
    assert "improvement ratio" in capsys.readouterr().out


def test_bad_arguments_exit_2(capsys):
    for argv, word in ((["--seeds", "0"], "--seeds"), (["--assumed-soil", "mud"], "known soils"), (["--soil-error", "5"], "allowed range")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert word in capsys.readouterr().err
