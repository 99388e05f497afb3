"""The slip_estimator parameter schema: one table for the node, the YAML and evaluate --params."""
from __future__ import annotations

import math

import pytest
import yaml

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation import parameters as schema
from rover_slip_loc.estimation.inputs import DRIVE_JOINTS, STEER_JOINTS
from rover_slip_loc.estimation.parameters import (
    BY_VALUE,
    DEFAULTS,
    SCHEMA,
    SOIL_VALUE_PARAMETERS,
    load_params_yaml,
    parse_parameter_rule,
    read_params_file,
    ros_scalar,
    soil_from_parameters,
    validate,
)
from rover_slip_loc.evaluation.rerun import node_parameters
from rover_slip_loc.physics.config import load_soil
from rover_slip_loc.resources import config_path
from rover_sim.apps.evaluate_cli import main as evaluate_main


def test_the_yaml_holds_exactly_the_schema_keys():
    values = read_params_file(config_path("slip_estimator.yaml"))
    assert list(values) == [spec.name for spec in SCHEMA]  # same keys, same order
    params, warnings = validate(values)
    assert warnings == [] and params == DEFAULTS  # the file documents the defaults


def test_every_row_is_complete_and_its_default_allowed():
    assert len({spec.name for spec in SCHEMA}) == len(SCHEMA)
    for spec in SCHEMA:
        assert spec.type in (bool, int, float, str) and spec.description and spec.read_only
        assert spec.check(spec.default) == spec.default
        values = spec.default if spec.length else (spec.default,)
        assert isinstance(values, tuple) and len(values) == max(spec.length, 1), spec.name
        if spec.type in (int, float):
            assert spec.low is not None and spec.high is not None, spec.name
            assert all(spec.low <= v <= spec.high for v in values), spec.name


def test_an_array_row_checks_its_length_and_each_value():
    """``length``: a list (tuple, array.array: as rclpy holds one) of that many values, each
    checked as one (an integer for a float: that float), back as a tuple; one line otherwise."""
    import array

    angles = schema.ParameterSpec("angles", float, (0.0, 0.0), "two angles [deg]", -10.0, 10.0, length=2)
    assert angles.check([1, -2.5]) == (1.0, -2.5) and angles.check(array.array("d", [3.0, 4.0])) == (3.0, 4.0)
    assert angles.allowed == "a list of 2 values, each a finite float in [-10, 10]"
    names = schema.ParameterSpec("names", str, ("a", "b"), "two names", nonempty=True, length=2, distinct=True)
    assert names.check(("x", "y")) == ("x", "y")
    for spec, bad in ((angles, [1.0]), (angles, [1.0, 11.0]), (angles, 1.0), (names, ["x", "x"]), (names, ["x", ""]),
                      (names, ["x", 1])):
        with pytest.raises(ConfigError) as info:
            spec.check(bad)
        assert str(info.value) == f"{spec.name} = {list(bad) if isinstance(bad, list) else bad!r}: allowed is {spec.allowed}"


def test_soil_by_value_defaults_are_drift():
    by_value = soil_from_parameters({**DEFAULTS, "soil": BY_VALUE})
    drift = load_soil("drift")
    for field in ("c", "phi", "n", "kc", "kphi", "kx", "ky", "rho"):
        assert getattr(by_value, field) == pytest.approx(getattr(drift, field), rel=1e-12), field
    assert soil_from_parameters({**DEFAULTS, "soil": BY_VALUE, "soil_c_pa": 100.0}).c == 100.0
    assert soil_from_parameters(DEFAULTS) == drift  # by name, the soil_* values are not used
    assert len(SOIL_VALUE_PARAMETERS) == 8


@pytest.mark.parametrize("key, value, allowed", [
    ("soil_error", -5.0, "a finite float in [-0.9, 0.9]"),
    ("soil_error", math.nan, "a finite float"),
    ("soil_error", 5, "a finite float in [-0.9, 0.9]"),  # an int is its float, then checked
    ("soil_error", "8.2e5", "a finite float"),  # a string stays a string
    ("soil_error", True, "a finite float"),  # a bool is no number
    ("input_depth", 0, "an integer in [1, 1000000]"),
    ("input_depth", 2.0, "an integer"),
    ("publish_tf", "yes", "true or false"),
    ("imu_qos", "fast", "one of reliable, best_effort"),
    ("odom_frame", "", "a non-empty string"),
    ("soil", "mud", "one of cloddy"),
    ("drive_joints", ["a", "b", "c", "d", "e"], "a list of 6 values, each a non-empty string, all distinct"),
    ("drive_joints", ["a", "b", "c", "d", "e", ""], "a list of 6 values, each a non-empty string"),
    ("drive_joints", ["a", "b", "c", "d", "e", "a"], "all distinct"),
    ("drive_joints", [1, 2, 3, 4, 5, 6], "each a non-empty string"),  # unquoted numbers are numbers, as for ROS
    ("drive_joints", "wheel_1L_drive", "a list of 6 values"),
    ("steer_joints", ["a", "b", "c", "d", "e", "f", "g"], "a list of 6 values"),
    ("imu_frame", 5, "a string"),
    ("imu_rotation_rpy_deg", [0.0, 90.0], "a list of 3 values, each a finite float in [-360, 360]"),
    ("imu_rotation_rpy_deg", [0.0, 0.0, 400.0], "a list of 3 values, each a finite float in [-360, 360]"),
    ("imu_rotation_rpy_deg", [0.0, 0.0, math.nan], "each a finite float"),
    ("imu_rotation_rpy_deg", ["0", "0", "90"], "each a finite float"),
    ("imu_rotation_rpy_deg", 90.0, "a list of 3 values"),
])
def test_a_bad_value_is_one_line_naming_key_value_and_rule(key, value, allowed):
    with pytest.raises(ConfigError) as info:
        validate({key: value})
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{key} = {value!r}: allowed is ") and allowed in text


def test_a_steering_joint_that_is_also_a_drive_joint_is_refused():
    steer = ["wheel_1L_steer", "wheel_1R_steer", "wheel_2L_steer", "wheel_2R_steer", "wheel_3L_steer", "wheel_1L_drive"]
    with pytest.raises(ConfigError) as info:
        validate({"steer_joints": steer})
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"steer_joints = {steer!r}: allowed is 6 names none of which is in drive_joints")
    assert text.endswith("(all 12 joints distinct; also in drive_joints: wheel_1L_drive)")


def test_arrays_from_a_file_and_from_p_are_the_same_tuples(tmp_path):
    """A list in a params file and ``-p NAME:=[a, b]`` alike; integers for the float array are
    those floats (the node hands rclpy the floats)."""
    names = "[fl_drive, fr_drive, ml_drive, mr_drive, rl_drive, rr_drive]"
    path = tmp_path / "p.yaml"
    path.write_text(f"slip_estimator:\n  ros__parameters:\n    drive_joints: {names}\n    imu_rotation_rpy_deg: [180, 0, -90]\n")
    from_file = validate(read_params_file(path))[0]
    from_p = validate({key: parse_parameter_rule(f"{key}:={text}")[2]
                       for key, text in (("drive_joints", names), ("imu_rotation_rpy_deg", "[180, 0, -90]"))})[0]
    for params in (from_file, from_p):
        assert params["drive_joints"] == ("fl_drive", "fr_drive", "ml_drive", "mr_drive", "rl_drive", "rr_drive")
        assert params["imu_rotation_rpy_deg"] == (180.0, 0.0, -90.0)
        assert all(type(a) is float for a in params["imu_rotation_rpy_deg"])
    assert DEFAULTS["drive_joints"] == DRIVE_JOINTS and DEFAULTS["steer_joints"] == STEER_JOINTS
    assert DEFAULTS["imu_frame"] == "base_link" and DEFAULTS["imu_rotation_rpy_deg"] == (0.0, 0.0, 0.0)


def test_a_soil_that_cannot_bear_the_wheel_is_refused():
    with pytest.raises(ConfigError, match=r"soil_kc = 0.0, soil_kphi = 0.0: allowed is soil_kc / 0.12 m"):
        validate({"soil": BY_VALUE, "soil_kc": 0.0, "soil_kphi": 0.0})


def test_unknown_keys_are_warnings_naming_them_and_ros_own_keys_are_not():
    params, warnings = validate({"soil_eror": 0.1, "use_sim_time": True, "start_type_description_service": True})
    assert params == DEFAULTS
    assert len(warnings) == 1 and "'soil_eror'" in warnings[0]


def test_params_file_sections(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({
        "/**": {"ros__parameters": {"soil_error": 0.2, "input_depth": 4}},
        "/rover/slip_estimator": {"ros__parameters": {"soil_error": 0.1}},
        "other_node": {"ros__parameters": {"soil_error": 0.5}},
    }))
    assert read_params_file(path) == {"soil_error": 0.1, "input_depth": 4}
    path.write_text(yaml.safe_dump({"other_node": {"ros__parameters": {"x": 1}}}))
    with pytest.raises(ConfigError, match="no slip_estimator.ros__parameters"):
        read_params_file(path)
    assert read_params_file(path, strict=False) == {}


def test_evaluate_params_uses_the_same_check(tmp_path, capsys):
    """A bad params file stops evaluate with one line and exit 2 before any bag is read; an
    unknown key is a warning naming it."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("slip_estimator:\n  ros__parameters:\n    input_depth: 0\n")
    assert evaluate_main([str(tmp_path / "no_bag"), "--rerun", "--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"evaluate: error: {bad}: input_depth = 0: allowed is an integer in [1, 1000000]"
    typo = tmp_path / "typo.yaml"
    typo.write_text("slip_estimator:\n  ros__parameters:\n    soil_eror: 0.1\n")
    with pytest.warns(schema.ParameterWarning, match="'soil_eror'"):
        assert node_parameters(typo) == DEFAULTS


# -- values as ROS reads them (rcl's parser; test/ros/test_parameter_errors.py compares with rcl) --


@pytest.mark.parametrize("text, expected", [
    ("8.2e5", 820000.0), ("-1.0e7", -1.0e7), ("1e-3", 0.001), ("1E5", 1e5), ("5.", 5.0), (".5", 0.5),
    ("inf", math.inf), ("-.inf", -math.inf), ("0x1p3", 8.0), ("99999999999999999999", 1e20),
    ("0", 0), ("-3", -3), ("010", 8), ("0x1A", 26), ("08", 8.0),
    ("true", True), ("yes", True), ("y", True), ("Off", False),
    ("null", "null"), ("~", "~"), ("1_000", "1_000"), ("1:30", "1:30"), ("0o17", "0o17"), ("tRue", "tRue"),
    ("1e400", "1e400"), ("1e-310", "1e-310"), ("", None),
])
def test_a_value_reads_as_rcl_reads_it(text, expected):
    value = ros_scalar(text)
    assert value == expected and type(value) is type(expected), (text, value)


def test_nan_reads_as_a_float():
    assert math.isnan(ros_scalar("nan")) and math.isnan(ros_scalar(".NaN")) and ros_scalar(".Nan") == ".Nan"


@pytest.mark.parametrize("key, text", [
    ("soil_kphi", "8.2e5"), ("initial_x_m", "-1.0e7"), ("sample_period_s", "1e-3"), ("soil_error", "0"), ("soil_c_pa", "530"),
])
def test_every_float_form_of_ros_is_accepted_from_a_file_and_from_p(tmp_path, key, text):
    """PyYAML reads 8.2e5 as a string, rcl as a double; an integer for a float parameter is that
    float: the same value from a params file and from -p (one parser)."""
    path = tmp_path / "p.yaml"
    path.write_text(f"slip_estimator:\n  ros__parameters:\n    {key}: {text}\n")
    from_file = validate(read_params_file(path))[0][key]
    from_p = validate({key: parse_parameter_rule(f"{key}:={text}")[2]})[0][key]
    assert from_file == from_p == float(text) and type(from_file) is type(from_p) is float


def test_quoted_values_are_strings_and_keys_are_names(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("slip_estimator:\n  ros__parameters:\n    soil_kphi: '8.2e5'\n    n: 1\n    y: 2\n")
    assert read_params_file(path) == {"soil_kphi": "8.2e5", "n": 1, "y": 2}
    with pytest.raises(ConfigError, match=r"soil_kphi = '8.2e5': allowed is a finite float"):
        validate(read_params_file(path))


BAD_FILES = {
    "missing": (None, "cannot read params file (No such file or directory)"),
    "yaml-syntax": ("slip_estimator:\n  ros__parameters:\n    soil_error: [0.1\n", "not valid YAML at line 4, column 1"),
    "tab-indent": ("slip_estimator:\n\tros__parameters:\n", "found character '\\t'"),
    "top-level-list": ("- soil_error\n- 0.1\n", "the top level is a list, not a mapping"),
    "top-level-scalar": ("42\n", "the top level is a single value (42), not a mapping"),
    "no-ros-parameters": ("slip_estimator:\n  soil_error: 0.1\n", "slip_estimator.soil_error: no ros__parameters (found 0.1)"),
    "null-section": ("slip_estimator:\n", "slip_estimator: no ros__parameters (found None)"),
    "empty-ros-parameters": ("slip_estimator:\n  ros__parameters:\n", "ros__parameters = None: allowed is a mapping"),
    "no-value": ("slip_estimator:\n  ros__parameters:\n    soil:\n", "ros__parameters.soil: no value"),
    "mixed-list": ("slip_estimator:\n  ros__parameters:\n    x: [1, a]\n", "ros__parameters.x: the list [1, 'a'] mixes kinds"),
    "binary": (b"\xf0\x9f\x00\xff\xfe garbage \x00\x01", "not a text file (byte 0xf0 at offset 0 is not UTF-8)"),
    "control-characters": ("slip_estimator:\x00\x01\n", "character"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_params_file_is_one_line_naming_the_file(tmp_path, case):
    content, expected = BAD_FILES[case]
    path = tmp_path / "bad.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError) as info:
        load_params_yaml(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{path}: ") and expected in text and "allowed is" in text, text


def test_an_empty_params_file_is_no_values_as_for_rcl(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("")
    assert load_params_yaml(path) == {} and read_params_file(path, strict=False) == {}


@pytest.mark.parametrize("rule, expected", [
    ("soil=drift", "-p soil=drift: no ':='; allowed is -p NAME:=VALUE"),
    ("soil:=", "-p soil:=: no value after ':='; allowed is -p NAME:=VALUE (an empty string: soil:=\"''\")"),
    (":=drift", "-p :=drift: no parameter name"),
    ("soil:=[drift", "-p soil:=[drift: not a YAML value"),
    ("soil:={a: 1}", "-p soil:={a: 1}: {'a': 1} is no ROS parameter value"),
])
def test_a_malformed_p_is_one_line_naming_it(rule, expected):
    with pytest.raises(ConfigError) as info:
        parse_parameter_rule(rule)
    assert "\n" not in str(info.value) and str(info.value).startswith(expected), str(info.value)


def test_p_rules():
    assert parse_parameter_rule("soil_kphi:=8.2e5") == ("", "soil_kphi", 820000.0)
    assert parse_parameter_rule("slip_estimator:soil:=''") == ("slip_estimator", "soil", "")
    assert parse_parameter_rule("/ns/slip_estimator:x:=[1, 2]") == ("/ns/slip_estimator", "x", [1, 2])
