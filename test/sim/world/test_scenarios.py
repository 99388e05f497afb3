"""Scenario files of the traversability study (rover_sim.world.scenarios): load, validate, tolerate others."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from rover_slip_loc.physics.config import MH, load_yaml
from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_sim.studies.reproduce import paper_names
from rover_sim.world import scenarios
from rover_sim.world.scenarios import (
    DRIVE,
    KNOWN_KINDS,
    TRAFFICABILITY,
    DriveScenario,
    TrafficabilityScenario,
    apply_overrides,
    list_scenarios,
    load_scenario,
)


def test_every_scenario_file_loads_and_validates():
    names = list_scenarios()
    assert set(paper_names()) <= set(names)
    for name in names:
        scenario = load_scenario(name)
        assert scenario.name == name
        assert scenario.kind in KNOWN_KINDS
        if isinstance(scenario, DriveScenario):
            assert scenario.duration > 0 and scenario.control_period > 0
            assert (scenario.speed.target_speed is None) != (scenario.speed.commanded_speed is None)


def test_paper_scenarios_are_the_method_section_6_ones():
    loop = load_scenario("loop_cloddy")
    assert isinstance(loop, DriveScenario)
    assert (loop.soil, loop.slope, loop.steering_mode, loop.speed.mode) == ("cloddy", 0.0, "front", "open_loop")
    assert loop.steer == pytest.approx(math.radians(2.0))
    assert loop.speed.commanded_speed == pytest.approx(40.0 * MH)
    assert loop.psi0 == pytest.approx(math.pi / 2) and loop.kinematic_reference
    assert (loop.vehicle_model, loop.steered_axles, loop.pair_angles) == ("paper", "front", "ackermann")
    for deg in (10, 20):
        for soil in ("cloddy", "mixed", "drift"):
            s = load_scenario(f"slope_{deg}_{soil}")
            assert s.soil == soil and s.slope_deg == pytest.approx(deg)
            assert s.steering_mode == "front_rear" and s.steer == pytest.approx(math.radians(4.0))
            assert (s.vehicle_model, s.steered_axles) == ("paper", "front_rear")  # middle wheels at 0
            assert s.speed.mode == "pd" and s.speed.target_speed == pytest.approx(40.0 * MH)
            assert s.duration == pytest.approx(3 * 3600.0) and s.psi0 == pytest.approx(math.pi / 2)
    study = load_scenario("trafficability")
    assert isinstance(study, TrafficabilityScenario)
    assert study.soils == ("cloddy", "mixed", "drift") and study.slip_threshold == pytest.approx(0.9)
    assert study.vehicle_model == "paper"


def test_every_key_is_documented_inline():
    for name in list_scenarios():
        lines = (scenarios.scenario_dir() / f"{name}.yaml").read_text().splitlines()
        for line in lines:
            if line.strip() and not line.lstrip().startswith("#"):
                assert "#" in line, f"{name}.yaml: undocumented line {line!r}"


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"slope_deg": 90.0}, "slope_deg"),
        ({"slope_deg": -1.0}, "slope_deg"),
        ({"steering.steer_deg": 45.0}, "steer_deg"),
        ({"steering.mode": "rear"}, "mode"),
        ({"speed_control.target_speed_mh": 150.0}, "target_speed_mh"),  # above v_max = 100 m/h
        ({"speed_control.target_speed_mh": 2.0}, "target_speed_mh"),  # below v_min = 3.6 m/h
        ({"speed_control.v_min_mh": 0.0}, "v_min_mh"),
        ({"speed_control.commanded_speed_mh": 40.0}, "commanded_speed_mh"),  # not a pd key
        ({"duration_h": 0.0}, "duration_h"),
        ({"duration_h": "three"}, "duration_h"),
        ({"control_period_s": -60.0}, "control_period_s"),
        ({"initial_pose.heading_deg": 720.0}, "heading_deg"),
        ({"initial_speed_mh": -1.0}, "initial_speed_mh"),
        ({"kinematic_reference": "yes"}, "kinematic_reference"),
        ({"colour": "red"}, "colour"),
        ({"soil": "mud"}, "soil"),
        ({"vehicle_model": "rigid"}, "vehicle_model = 'rigid': allowed values are paper, per_wheel"),
        ({"steering.steered_axles": "middle"}, "steering.steered_axles = 'middle'"),
        ({"steering.steered_axles": "all"}, "steering.steered_axles = 'all': with mode 'front_rear' and vehicle_model 'paper' "
                                            "the allowed values are front_rear"),
        ({"steering.steered_axles": "front"}, "the allowed values are front_rear"),
        ({"steering.steered_axles": "front", "vehicle_model": "per_wheel"}, "the allowed values are front_rear, all"),
        ({"steering.pair_angles": "parallel"}, "steering.pair_angles = 'parallel': allowed values are ackermann, equal"),
    ],
)
def test_bad_drive_values_raise_config_error_naming_the_key(overrides, key):
    with pytest.raises(ConfigError) as info:
        load_scenario("slope_10_cloddy", overrides)
    message = str(info.value)
    assert key in message
    assert "slope_10_cloddy" in message


def test_range_errors_name_value_and_allowed_range():
    with pytest.raises(ConfigError, match=r"slope_10_cloddy\.slope_deg = 90\.0: allowed range is \[0\.0, 45\.0\]"):
        load_scenario("slope_10_cloddy", {"slope_deg": 90.0})
    with pytest.raises(UnknownNameError, match="known soils: cloddy, drift, hard, mixed"):
        load_scenario("slope_10_cloddy", {"soil": "mud"})


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"slip_threshold": 1.5}, "slip_threshold"),
        ({"slope_range_deg": [30.0, 10.0]}, "slope_range_deg"),
        ({"slope_range_deg": [0.0]}, "slope_range_deg"),
        ({"soils": []}, "soils"),
        ({"soils": ["cloddy", "lava"]}, "soils"),
        ({"tolerance_deg": 0.0}, "tolerance_deg"),
    ],
)
def test_bad_trafficability_values_raise_config_error_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key):
        load_scenario("trafficability", overrides)


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(UnknownNameError) as info:
        load_scenario("no_such_scenario")
    assert "loop_cloddy" in str(info.value) and "trafficability" in str(info.value)
    with pytest.raises(UnknownNameError):
        load_scenario("../soils")


def test_overrides_replace_keys_without_touching_the_original():
    data = load_yaml(scenarios.scenario_dir() / "slope_10_cloddy.yaml")
    changed = apply_overrides(data, {"steering.steer_deg": 3.0, "soil": "drift"})
    assert changed["steering"]["steer_deg"] == 3.0 and changed["soil"] == "drift"
    assert data["steering"]["steer_deg"] == 4.0 and data["soil"] == "cloddy"
    scenario = load_scenario("slope_10_cloddy", {"steering.steer_deg": 3.0, "duration_h": 0.5})
    assert scenario.steer == pytest.approx(math.radians(3.0)) and scenario.duration == pytest.approx(1800.0)


def test_files_of_other_kinds_are_tolerated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    source = scenarios.scenario_dir()
    shutil.copy(source / "loop_cloddy.yaml", tmp_path / "loop_cloddy.yaml")
    shutil.copy(source / "trafficability.yaml", tmp_path / "trafficability.yaml")
    (tmp_path / "reference_traverse.yaml").write_text("kind: reference_traverse  # another study's file\ntarget_m: [100, 350]  # x\n")
    (tmp_path / "notes.yaml").write_text("comment: no kind at all  # x\n")
    monkeypatch.setattr(scenarios, "scenario_dir", lambda: tmp_path)
    assert list_scenarios() == ["loop_cloddy", "trafficability"]
    assert list_scenarios(("reference_traverse",)) == ["reference_traverse"]
    with pytest.raises(ConfigError, match="handles the kinds drive, trafficability"):
        load_scenario("reference_traverse")
    assert load_scenario("loop_cloddy").kind == DRIVE
    assert load_scenario("trafficability").kind == TRAFFICABILITY


def test_vehicle_keys_are_optional_with_the_paper_defaults():
    """Without vehicle_model, steered_axles, pair_angles a file means the paper's rover: one
    wheel rate, the mode's own axles steered (middle at 0), Ackermann pair angles."""
    data = load_yaml(scenarios.scenario_dir() / "slope_10_cloddy.yaml")
    del data["vehicle_model"]
    data["steering"] = {k: v for k, v in data["steering"].items() if k in ("mode", "steer_deg")}
    s = scenarios.parse_scenario("bare", data)
    assert (s.vehicle_model, s.steered_axles, s.pair_angles) == ("paper", "front_rear", "ackermann")
    six = load_scenario("slope_10_cloddy", {"vehicle_model": "per_wheel", "steering.steered_axles": "all"})
    assert (six.vehicle_model, six.steered_axles) == ("per_wheel", "all")
