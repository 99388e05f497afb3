"""The `reproduce` executable: the whole study against its published numbers, single scenarios, errors."""
from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_sim.studies import reproduce
from rover_sim.studies.progress import ProgressBar
from rover_sim.studies.traversability import kinematic_radius, kinematic_speed, scenario_command
from rover_sim.world.scenarios import load_scenario

METRIC_KEYS = {"max_slip", "min_slip", "heading_change_deg", "max_commanded_speed_mh", "mean_speed_mh"}
FIGURES = (
    "loop_paths.png", "loop_differences.png",
    "slope_10_paths_3d.png", "slope_10_speeds.png", "slope_10_slip.png",
    "slope_20_paths_3d.png", "slope_20_speeds.png", "slope_20_slip.png",
    "trafficability.png",
)


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "rover_sim.studies.reproduce", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def _assert_float(value, where: str) -> None:
    assert isinstance(value, float) and math.isfinite(value), f"{where} = {value!r}"


# docs/traversability.md, "Results", as printed there (`reproduce --out out`), with the half unit
# of the last digit printed as the tolerance: the study is deterministic (no noise, fixed
# steps), so beyond rounding only floating-point differences between machines (~1e-12) remain.
PUBLISHED_LOOP = {"dx_m": (-7.966, 5e-4), "dy_m": (-9.582, 5e-4), "dpsi_deg": (-17.208, 5e-4)}
PUBLISHED_SLOPES = {  # slope -> soil -> (max slip, min slip, heading change [deg], max Vbar [m/h]); paper model
    "10": {"cloddy": (0.093, -0.028, 695.2, 44.08), "mixed": (0.111, -0.033, 686.5, 44.99), "drift": (0.153, -0.042, 659.2, 47.23)},
    "20": {"cloddy": (0.223, -0.102, 468.7, 51.48), "mixed": (0.293, 0.025, 93.1, 56.57), "drift": (0.558, 0.193, 56.2, 90.56)},
}
PUBLISHED_LIMITS_DEG = {"cloddy": 30.23, "mixed": 26.87, "drift": 21.76}


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """`reproduce --out DIR`: the paper's whole set in full, in the 2-worker pool (the
    trafficability bisection dominates: about as long as the set shortened by --hours 0.2)."""
    out = tmp_path_factory.mktemp("reproduce")
    result = _run("--out", str(out / "study"), cwd=out)
    assert result.returncode == 0, result.stderr
    assert "\r" not in result.stderr  # no progress bar when stderr is not a terminal
    return out / "study"


def test_study_gives_the_published_numbers(study: Path):
    results = json.loads((study / "results.json").read_text())
    for key, (published, tolerance) in PUBLISHED_LOOP.items():
        assert results["loop"][key] == pytest.approx(published, abs=tolerance), key
    for deg, by_soil in PUBLISHED_SLOPES.items():
        for soil, (max_slip, min_slip, heading_change, max_vbar) in by_soil.items():
            metrics = results["slopes"][deg][soil]
            where = f"{deg} deg {soil}"
            assert metrics["max_slip"] == pytest.approx(max_slip, abs=5e-4), where
            assert metrics["min_slip"] == pytest.approx(min_slip, abs=5e-4), where
            assert metrics["heading_change_deg"] == pytest.approx(heading_change, abs=0.05), where
            assert metrics["max_commanded_speed_mh"] == pytest.approx(max_vbar, abs=5e-3), where
            assert metrics["mean_speed_mh"] == pytest.approx(40.0, abs=5e-3), where  # the speed loop holds Vd
    for soil, limit in PUBLISHED_LIMITS_DEG.items():
        assert results["trafficability_deg"][soil] == pytest.approx(limit, abs=5e-3), soil


def test_loop_heading_lag_is_that_of_one_force_balance(study: Path):
    """A second method for the loop's dpsi: on flat ground the balanced motion is steady, so the
    dynamic heading runs ahead of the kinematic bicycle's by (r_balance - V_c / R_turn) t, with
    r_balance from one quasi-static solve at the loop's wheel rates (no runner, no integration)."""
    rover = load_rover()
    scenario = load_scenario("loop_cloddy")
    command = scenario_command(scenario, rover)
    model = RoverModel(rover, load_soil(scenario.soil), vehicle_model=scenario.vehicle_model)
    balance = QuasiStaticSolver(model).solve(
        model.rate_ratios(command.turn) * command.wheel_rate, command.turn.wheel_angles(rover),
        gravity_in_body(0.0, 0.0, rover.gravity))
    lag = (balance.r - kinematic_speed(scenario) / kinematic_radius(scenario, rover)) * scenario.duration
    results = json.loads((study / "results.json").read_text())
    assert results["loop"]["dpsi_deg"] == pytest.approx(math.degrees(lag), abs=1e-6)


def test_study_writes_results_with_exactly_the_keys(study: Path):
    results = json.loads((study / "results.json").read_text())
    assert set(results) == {"loop", "slopes", "trafficability_deg", "trafficability_slip_threshold", "vehicle_model", "steered_axles"}
    assert results["vehicle_model"] == "paper"  # the default everywhere
    assert results["steered_axles"] == {"loop": "front", "slopes": "front_rear"}  # METHOD §6.1, §6.2
    assert set(results["loop"]) == {"duration_h", "kinematic_radius_m", "dx_m", "dy_m", "dpsi_deg"}
    for key, value in results["loop"].items():
        _assert_float(value, f"loop.{key}")
    assert results["loop"]["duration_h"] == pytest.approx(5.5)
    assert results["loop"]["kinematic_radius_m"] == pytest.approx(38.66, abs=0.01)
    assert set(results["slopes"]) == {"10", "20"}
    for deg, by_soil in results["slopes"].items():
        assert set(by_soil) == {"cloddy", "mixed", "drift"}
        for soil, metrics in by_soil.items():
            assert set(metrics) == METRIC_KEYS
            for key, value in metrics.items():
                _assert_float(value, f"slopes.{deg}.{soil}.{key}")
            assert metrics["max_commanded_speed_mh"] <= 100.0 + 1e-9  # v_max
    assert set(results["trafficability_deg"]) == {"cloddy", "mixed", "drift"}
    for value in results["trafficability_deg"].values():
        _assert_float(value, "trafficability_deg")
    limits = results["trafficability_deg"]
    assert limits["cloddy"] > limits["mixed"] > limits["drift"]
    _assert_float(results["trafficability_slip_threshold"], "trafficability_slip_threshold")
    assert results["trafficability_slip_threshold"] == 0.9


def test_study_writes_the_figures_and_details(study: Path):
    for name in FIGURES:
        path = study / name
        assert path.is_file() and path.stat().st_size > 10_000, name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    details = json.loads((study / "details.json").read_text())
    assert "loop_cloddy" in details["runs"] and "trafficability" in details


def test_single_scenario_with_overrides(tmp_path: Path):
    code = reproduce.main(["--out", str(tmp_path), "--scenario", "slope_10_cloddy", "--slope-deg", "12",
                           "--steer-deg", "3", "--hours", "0.1", "--soil", "mixed"])
    assert code == 0
    data = json.loads((tmp_path / "slope_10_cloddy.json").read_text())
    assert data["slope_deg"] == pytest.approx(12.0) and data["steer_deg"] == pytest.approx(3.0)
    assert data["soil"] == "mixed" and data["duration_h"] == pytest.approx(0.1)
    for suffix in ("_paths_3d.png", "_speeds.png", "_slip.png"):
        assert (tmp_path / f"slope_10_cloddy{suffix}").is_file()


def test_vehicle_model_and_steered_axles_options(tmp_path: Path):
    """--vehicle-model and --steered-axles replace the files' keys; per_wheel with all six
    steered is the six-wheel-Ackermann rover with the differential: its inner and outer wheels
    turn at different rates, the paper's all at one."""
    assert reproduce.main(["--out", str(tmp_path / "pw"), "--scenario", "slope_10_drift", "--hours", "0.05",
                           "--vehicle-model", "per_wheel", "--steered-axles", "all"]) == 0
    assert reproduce.main(["--out", str(tmp_path / "paper"), "--scenario", "slope_10_drift", "--hours", "0.05"]) == 0
    per_wheel, paper = (json.loads((tmp_path / d / "slope_10_drift.json").read_text()) for d in ("pw", "paper"))
    assert (per_wheel["vehicle_model"], per_wheel["steered_axles"]) == ("per_wheel", "all")
    assert (paper["vehicle_model"], paper["steered_axles"], paper["pair_angles"]) == ("paper", "front_rear", "ackermann")
    assert per_wheel["final_pose"] != paper["final_pose"]
    assert reproduce.main(["--out", str(tmp_path / "t"), "--scenario", "trafficability", "--vehicle-model", "per_wheel"]) == 0
    data = json.loads((tmp_path / "t" / "trafficability.json").read_text())
    assert data["vehicle_model"] == "per_wheel"


def test_overrides_without_scenario_run_the_custom_template(tmp_path: Path):
    assert reproduce.main(["--out", str(tmp_path), "--soil", "drift", "--hours", "0.05"]) == 0
    data = json.loads((tmp_path / "custom.json").read_text())
    assert data["soil"] == "drift"


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--scenario", "nope"], ["unknown scenario 'nope'", "loop_cloddy", "trafficability"]),
        (["--scenario", "slope_10_cloddy", "--soil", "mud"], ["unknown soil 'mud'", "cloddy, drift, hard, mixed"]),
        (["--scenario", "slope_10_cloddy", "--slope-deg", "90"], ["slope_deg = 90.0", "allowed range is [0.0, 45.0]"]),
        (["--scenario", "loop_cloddy", "--steer-deg", "-40"], ["steer_deg = -40.0", "[-30.0, 30.0]"]),
        (["--hours", "0"], ["duration_h = 0.0", "(0.0, 100.0]"]),
        (["--scenario", "slope_10_cloddy", "--hours", "nan"], ["duration_h = nan", "finite number"]),
        (["--scenario", "trafficability", "--hours", "1"], ["--hours does not apply", "trafficability"]),
        (["--slope-deg", "ten"], ["--slope-deg", "invalid float value"]),
        (["--vehicle-model", "rigid"], ["--vehicle-model", "invalid choice: 'rigid'", "'paper', 'per_wheel'"]),
        (["--steered-axles", "middle"], ["--steered-axles", "invalid choice: 'middle'", "'front', 'front_rear', 'all'"]),
        (["--steered-axles", "all"], ["loop_cloddy.steering.steered_axles = 'all'", "vehicle_model 'paper' the allowed values are front"]),
        (["--scenario", "slope_10_cloddy", "--steered-axles", "front"],
         ["steering.steered_axles = 'front'", "mode 'front_rear'", "allowed values are front_rear"]),
        (["--scenario", "trafficability", "--steered-axles", "all"], ["--steered-axles does not apply", "trafficability"]),
    ],
)
def test_bad_names_and_values_exit_2_with_one_line(argv, expected, tmp_path: Path, capsys):
    with pytest.raises(SystemExit) as info:
        reproduce.main(["--out", str(tmp_path), *argv])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("reproduce: error: ")
    for text in expected:
        assert text in err
    assert not list(tmp_path.glob("*.json"))


def test_list_names_the_scenarios(capsys):
    assert reproduce.main(["--list"]) == 0
    out = capsys.readouterr().out
    for name in reproduce.paper_names():
        assert name in out


def test_progress_bar_only_on_a_terminal():
    quiet = io.StringIO()
    with ProgressBar("run", quiet) as bar:
        bar.update(0.5)
        bar(1.0)
    assert quiet.getvalue() == "" and not bar.enabled

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    loud = Terminal()
    with ProgressBar("run", loud, min_interval=0.0) as bar:
        bar.update(0.25, "1/4 runs")
        bar.update(1.0)
    text = loud.getvalue()
    assert text.startswith("\rrun [") and "25.0%" in text and "100.0%" in text and text.endswith("\n")
    assert "1/4 runs" in text and text.count("\n") == 1

    slow = Terminal()  # rate-limited: 1000 updates within min_interval draw the start and 100 % only
    with ProgressBar("run", slow, min_interval=60.0) as bar:
        for i in range(1001):
            bar.update(i / 1000)
    assert slow.getvalue().count("%") <= 3 and "100.0%" in slow.getvalue()
