"""The slip_estimator parameter schema: one table for the node, the YAML and evaluate --params."""
from __future__ import annotations

import math

import pytest
import yaml

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation import parameters as schema
from rover_slip_loc.estimation.parameters import (
    BY_VALUE,
    DEFAULTS,
    SCHEMA,
    SOIL_VALUE_PARAMETERS,
    read_params_file,
    soil_from_parameters,
    validate,
)
from rover_slip_loc.evaluation.rerun import node_parameters
from rover_slip_loc.physics.config import load_soil
from rover_slip_loc.resources import config_path
from rover_sim.evaluate_cli import main as evaluate_main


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
        if spec.type in (int, float):
            assert spec.low is not None and spec.high is not None and spec.low <= spec.default <= spec.high, spec.name


def test_soil_by_value_defaults_are_drift():
    by_value = soil_from_parameters({**DEFAULTS, "soil": BY_VALUE})
    drift = load_soil("drift")
    for field in ("c", "phi", "n", "kc", "kphi", "kx", "ky", "rho"):
        assert getattr(by_value, field) == pytest.approx(getattr(drift, field), rel=1e-12), field
    assert soil_from_parameters({**DEFAULTS, "soil": BY_VALUE, "soil_c_pa": 100.0}).c == 100.0
    assert soil_from_parameters(DEFAULTS) == drift  # by name, the soil_* values are not used
    assert len(SOIL_VALUE_PARAMETERS) == 8


@pytest.mark.parametrize("key, value, allowed", [
    ("soil_error", -5.0, "a finite float (with a decimal point) in [-0.9, 0.9]"),
    ("soil_error", math.nan, "a finite float"),
    ("soil_error", 0, "a finite float (with a decimal point)"),  # an int where a float is expected
    ("max_pending", 0, "an integer in [1, 1000]"),
    ("max_pending", 2.0, "an integer"),
    ("publish_tf", "yes", "true or false"),
    ("input_qos", "fast", "one of reliable, best_effort"),
    ("odom_frame", "", "a non-empty string"),
    ("soil", "mud", "one of cloddy"),
])
def test_a_bad_value_is_one_line_naming_key_value_and_rule(key, value, allowed):
    with pytest.raises(ConfigError) as info:
        validate({key: value})
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{key} = {value!r}: allowed is ") and allowed in text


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
        "/**": {"ros__parameters": {"soil_error": 0.2, "max_pending": 4}},
        "/rover/slip_estimator": {"ros__parameters": {"soil_error": 0.1}},
        "other_node": {"ros__parameters": {"soil_error": 0.5}},
    }))
    assert read_params_file(path) == {"soil_error": 0.1, "max_pending": 4}
    path.write_text(yaml.safe_dump({"other_node": {"ros__parameters": {"x": 1}}}))
    with pytest.raises(ConfigError, match="no slip_estimator.ros__parameters"):
        read_params_file(path)
    assert read_params_file(path, strict=False) == {}


def test_evaluate_params_uses_the_same_check(tmp_path, capsys):
    """A bad params file stops evaluate with one line and exit 2 before any bag is read; an
    unknown key is a warning naming it."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("slip_estimator:\n  ros__parameters:\n    max_pending: 0\n")
    assert evaluate_main([str(tmp_path / "no_bag"), "--rerun", "--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"evaluate: error: {bad}: max_pending = 0: allowed is an integer in [1, 1000]"
    typo = tmp_path / "typo.yaml"
    typo.write_text("slip_estimator:\n  ros__parameters:\n    soil_eror: 0.1\n")
    with pytest.warns(schema.ParameterWarning, match="'soil_eror'"):
        assert node_parameters(typo) == DEFAULTS
