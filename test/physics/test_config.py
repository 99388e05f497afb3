"""Soil and rover configuration (METHOD §2–§3): the shipped files load, bad values are refused.

Every refusal must be a :class:`ConfigError` whose message names the offending key, the value
that was given and what is allowed, so that a user can fix the file from the message alone.
Bad files are written to ``tmp_path`` from a copy of the real ones with one value changed.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import yaml

from rover_slip_loc.physics.config import KMH, load_rover, load_soil, load_soils, load_yaml
from rover_slip_loc.errors import ConfigError, UnknownNameError
from rover_slip_loc.resources import config_path

PAPER_SOILS = ("cloddy", "mixed", "drift")


@pytest.fixture(scope="module")
def soils_yaml() -> dict:
    return load_yaml(config_path("soils.yaml"))


@pytest.fixture(scope="module")
def rover_yaml() -> dict:
    return load_yaml(config_path("rover_exomars.yaml"))


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def with_soil_value(soils_yaml: dict, soil: str, key: str, value) -> dict:
    data = copy.deepcopy(soils_yaml)
    data["soils"][soil][key] = value
    return data


def with_rover_value(rover_yaml: dict, key: str, value) -> dict:
    data = copy.deepcopy(rover_yaml)
    data["rover"][key] = value
    return data


# --- the shipped files ----------------------------------------------------------------------


def test_real_soils_load_with_table_2_values_in_si():
    soils = load_soils()
    assert set(PAPER_SOILS) <= set(soils)
    drift = soils["drift"]
    assert drift.c == 530.0
    assert drift.phi == pytest.approx(math.radians(26.4), rel=1e-15)
    assert (drift.n, drift.kc, drift.kphi, drift.kx, drift.ky, drift.rho) == (1.0, 1400.0, 820000.0, 0.016, 0.016, 1150.0)
    assert soils["cloddy"].phi == pytest.approx(math.radians(37.0))
    assert soils["mixed"].c == 220.0
    for name, soil in soils.items():
        assert soil.name == name
        assert 0.0 < soil.phi < 0.5 * math.pi


def test_real_rover_loads_with_table_1_values_in_si():
    rover = load_rover()
    assert rover.mass == 310.0 and rover.yaw_inertia == 93.0
    assert rover.axle_x == (0.76, 0.14, -0.59) and rover.side_y == (0.6, -0.6)
    assert rover.wheelbase == pytest.approx(rover.axle_x[0] - rover.axle_x[2])
    assert (rover.wheel_radius, rover.wheel_width, rover.tyre_pressure) == (0.1425, 0.12, 14600.0)
    assert rover.v_max == pytest.approx(0.1 * KMH) and rover.v_nominal == pytest.approx(0.04 / 3.6)
    assert rover.gravity == 3.711
    assert rover.static_wheel_load() == pytest.approx(310.0 * 3.711 / 6.0)
    assert rover.static_wheel_load(math.radians(20.0)) == pytest.approx(310.0 * 3.711 * math.cos(math.radians(20.0)) / 6.0)


def test_loading_a_copy_of_the_real_files_from_a_path_gives_the_same(tmp_path, soils_yaml, rover_yaml):
    assert load_soils(write_yaml(tmp_path / "soils.yaml", soils_yaml)) == load_soils()
    assert load_rover(write_yaml(tmp_path / "rover.yaml", rover_yaml)) == load_rover()


def test_scaled_drift_is_the_mismodelled_soil_of_section_7():
    drift = load_soil("drift")
    wrong = drift.scaled(0.1)
    assert wrong.c == pytest.approx(583.0)
    assert math.degrees(wrong.phi) == pytest.approx(23.76)
    assert wrong.rho == pytest.approx(1035.0)
    # Everything else is unchanged, and the original is not modified.
    assert (wrong.n, wrong.kc, wrong.kphi, wrong.kx, wrong.ky) == (drift.n, drift.kc, drift.kphi, drift.kx, drift.ky)
    assert drift.c == 530.0


# --- refusals: each names the key, the value and what is allowed ------------------------------


def assert_message_names(error: pytest.ExceptionInfo, *parts: str) -> None:
    message = str(error.value)
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"


def test_negative_mass_is_refused(tmp_path, rover_yaml):
    path = write_yaml(tmp_path / "rover.yaml", with_rover_value(rover_yaml, "mass_kg", -310.0))
    with pytest.raises(ConfigError) as error:
        load_rover(path)
    assert_message_names(error, "mass_kg", "-310.0", "(0.0, inf]")


@pytest.mark.parametrize("key", ["yaw_inertia_kgm2", "wheel_radius_m", "tyre_ground_pressure_pa", "gravity_mps2"])
def test_zero_is_refused_for_positive_rover_quantities(tmp_path, rover_yaml, key):
    path = write_yaml(tmp_path / "rover.yaml", with_rover_value(rover_yaml, key, 0.0))
    with pytest.raises(ConfigError) as error:
        load_rover(path)
    assert_message_names(error, key, "0.0", "(0.0, inf]")


@pytest.mark.parametrize("phi_deg", [0.0, -5.0, 90.0, 120.0])
def test_friction_angle_outside_0_to_90_degrees_is_refused(tmp_path, soils_yaml, phi_deg):
    path = write_yaml(tmp_path / "soils.yaml", with_soil_value(soils_yaml, "drift", "phi_deg", phi_deg))
    with pytest.raises(ConfigError) as error:
        load_soils(path)
    assert_message_names(error, "soils.drift.phi_deg", repr(phi_deg), "(0.0, 90.0)")


@pytest.mark.parametrize("n", [0.0, -1.0])
def test_sinkage_exponent_not_positive_is_refused(tmp_path, soils_yaml, n):
    path = write_yaml(tmp_path / "soils.yaml", with_soil_value(soils_yaml, "cloddy", "n", n))
    with pytest.raises(ConfigError) as error:
        load_soils(path)
    assert_message_names(error, "soils.cloddy.n", repr(n), "(0.0, inf]")


@pytest.mark.parametrize(("key", "value", "allowed"), [
    ("c", -1.0, "[0.0, inf]"),
    ("shear_modulus_x_m", 0.0, "(0.0, inf]"),
    ("shear_modulus_y_m", -0.016, "(0.0, inf]"),
    ("density_kgm3", 0.0, "(0.0, inf]"),
])
def test_other_soil_ranges_are_enforced(tmp_path, soils_yaml, key, value, allowed):
    path = write_yaml(tmp_path / "soils.yaml", with_soil_value(soils_yaml, "mixed", key, value))
    with pytest.raises(ConfigError) as error:
        load_soils(path)
    assert_message_names(error, f"soils.mixed.{key}", repr(value), allowed)


def test_unknown_soil_name_lists_the_known_ones():
    with pytest.raises(UnknownNameError) as error:
        load_soil("regolith")
    assert isinstance(error.value, ConfigError)
    assert_message_names(error, "regolith", *PAPER_SOILS)


def test_unknown_soil_name_in_a_custom_file_lists_that_files_soils(tmp_path, soils_yaml):
    data = {"soils": {"sand": copy.deepcopy(soils_yaml["soils"]["drift"])}}
    path = write_yaml(tmp_path / "soils.yaml", data)
    assert set(load_soils(path)) == {"sand"}
    with pytest.raises(UnknownNameError) as error:
        load_soil("drift", path)
    assert_message_names(error, "drift", "sand")


def test_missing_soil_key_is_named(tmp_path, soils_yaml):
    data = copy.deepcopy(soils_yaml)
    del data["soils"]["drift"]["kphi"]
    with pytest.raises(ConfigError) as error:
        load_soils(write_yaml(tmp_path / "soils.yaml", data))
    assert_message_names(error, "soils.drift", "missing key 'kphi'")


def test_missing_rover_key_is_named(tmp_path, rover_yaml):
    data = copy.deepcopy(rover_yaml)
    del data["rover"]["wheel_width_m"]
    with pytest.raises(ConfigError) as error:
        load_rover(write_yaml(tmp_path / "rover.yaml", data))
    assert_message_names(error, "rover", "missing key 'wheel_width_m'")


def test_missing_top_level_sections_are_named(tmp_path):
    with pytest.raises(ConfigError) as error:
        load_soils(write_yaml(tmp_path / "soils.yaml", {"soil": {}}))
    assert_message_names(error, "missing key 'soils'")
    with pytest.raises(ConfigError) as error:
        load_rover(write_yaml(tmp_path / "rover.yaml", {"vehicle": {}}))
    assert_message_names(error, "missing key 'rover'")


@pytest.mark.parametrize("value", ["stiff", True, None, [1.0], float("nan"), float("inf")])
def test_non_number_soil_value_is_refused(tmp_path, soils_yaml, value):
    path = write_yaml(tmp_path / "soils.yaml", with_soil_value(soils_yaml, "drift", "kc", value))
    with pytest.raises(ConfigError) as error:
        load_soils(path)
    assert_message_names(error, "soils.drift.kc", repr(value), "must be a finite number")


def test_non_number_rover_value_is_refused(tmp_path, rover_yaml):
    path = write_yaml(tmp_path / "rover.yaml", with_rover_value(rover_yaml, "v_max_kmh", "fast"))
    with pytest.raises(ConfigError) as error:
        load_rover(path)
    assert_message_names(error, "rover.v_max_kmh", "'fast'", "must be a finite number")


@pytest.mark.parametrize(("key", "value", "length"), [
    ("axle_x_m", [0.76, 0.14], 3),
    ("axle_x_m", [0.76, 0.14, -0.59, -1.0], 3),
    ("wheel_y_m", [0.6], 2),
    ("wheel_y_m", 0.6, 2),
])
def test_wrong_list_length_is_refused(tmp_path, rover_yaml, key, value, length):
    path = write_yaml(tmp_path / "rover.yaml", with_rover_value(rover_yaml, key, value))
    with pytest.raises(ConfigError) as error:
        load_rover(path)
    assert_message_names(error, f"rover.{key}", repr(value), f"must be a list of {length} numbers")


def test_non_number_inside_a_list_names_its_index(tmp_path, rover_yaml):
    path = write_yaml(tmp_path / "rover.yaml", with_rover_value(rover_yaml, "axle_x_m", [0.76, "middle", -0.59]))
    with pytest.raises(ConfigError) as error:
        load_rover(path)
    assert_message_names(error, "rover.axle_x_m.1", "'middle'", "must be a finite number")


def test_unreadable_or_malformed_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError) as error:
        load_soils(tmp_path / "absent.yaml")
    assert_message_names(error, "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("soils: [unclosed\n")
    with pytest.raises(ConfigError) as error:
        load_soils(bad)
    assert_message_names(error, "bad.yaml", "not valid YAML")
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("42\n")
    with pytest.raises(ConfigError) as error:
        load_rover(scalar)
    assert_message_names(error, "scalar.yaml", "mapping")
