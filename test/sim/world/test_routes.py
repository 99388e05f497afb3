"""Generated traverse routes (issue 20 item 1): drawn from a recorded seed within documented
ranges, written as traverse scenarios the reference's loader reads unchanged, and driven to
their targets clear of their hazards by the reference's guidance."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.config import MH, load_rover, load_soils, load_yaml
from rover_slip_loc.resources import config_path
from rover_sim.world import routes
from rover_sim.world.routes import (DISTANCE_M, SOIL_ERROR, SPEED_FRACTION, TABLE2_SOILS, TURN_ANGLE_DEG, TURN_STEER_DEG, draw_route,
                                    initial_heading, main, route_config, route_scenario, route_yaml, turn_radius, write_route)
from rover_sim.world.traverse import TraverseConfig, make_hazards, planned_route, run_traverse

SEEDS = range(1, 11)  # tuning seeds (< 1000); each route's traverse takes about a second


def test_routes_reach_their_targets_clear_of_hazards(tmp_path):
    """Every route of seeds 1-10, read back from its file: the target 200-600 m away, the speed,
    steer, soil and soil error within their ranges, the planned turn the drawn one; its truth
    reaches the target, drives the planned route's length and never touches a hazard
    (TraverseRun.hazard_clearance: the path's gap to a hazard's edge minus the rover's half width)."""
    rover = load_rover()
    for seed in SEEDS:
        spec = draw_route(seed)
        cfg = TraverseConfig.load(write_route(spec, tmp_path / f"route_{seed}.yaml"))
        assert DISTANCE_M[0] <= spec.distance_m <= DISTANCE_M[1]
        assert math.hypot(*cfg.target) == pytest.approx(spec.distance_m, abs=0.01)
        assert math.degrees(math.atan2(cfg.target[1], cfg.target[0])) % 360.0 == pytest.approx(spec.bearing_deg, abs=0.01)
        assert cfg.v_min < SPEED_FRACTION[0] * rover.v_max <= cfg.target_speed <= SPEED_FRACTION[1] * rover.v_max < rover.v_max
        assert spec.soil in TABLE2_SOILS and spec.soil in load_soils() and cfg.soil == spec.soil
        assert SOIL_ERROR[0] <= spec.soil_error <= SOIL_ERROR[1]
        assert math.radians(TURN_STEER_DEG[0]) <= cfg.turn_steer <= math.radians(TURN_STEER_DEG[1]) < cfg.max_steer
        route = planned_route(cfg, rover)
        straight = route[-1] - route[-2]
        turned = math.degrees(math.atan2(straight[1], straight[0]) - cfg.start[2]) % 360.0
        assert TURN_ANGLE_DEG[0] <= spec.turn_angle_deg <= TURN_ANGLE_DEG[1]
        assert turned == pytest.approx(spec.turn_angle_deg, abs=math.degrees(math.pi / 399))  # planned_route's arc step

        run = run_traverse(rover, cfg)
        assert run.target_reached, seed
        assert run.trajectory.t[-1] < cfg.max_duration
        assert len(run.hazards.radii) > 10, seed
        assert run.hazard_clearance > 0.0, seed  # the rover's side never touches a hazard
        hazards = make_hazards(cfg, route)  # the field traverse.py clears around the planned route
        np.testing.assert_array_equal(run.hazards.centres, hazards.centres)
        assert run.hazards.seed == spec.hazard_seed
        length = float(np.sum(np.hypot(*np.diff(route, axis=0).T)))
        assert run.trajectory.distance == pytest.approx(length, rel=0.02)


def test_a_seed_gives_one_file_and_seeds_differ(tmp_path):
    a = write_route(draw_route(7), tmp_path / "a.yaml").read_bytes()
    b = write_route(draw_route(7), tmp_path / "b.yaml").read_bytes()
    assert a == b
    texts = {route_yaml(draw_route(seed)) for seed in SEEDS}
    assert len(texts) == len(SEEDS)
    assert len({draw_route(seed).target_m for seed in SEEDS}) == len(SEEDS)


def test_the_file_has_every_key_of_the_reference_and_records_the_draws(tmp_path):
    """The reference traverse's keys, nested the same way and in its order, plus ``route``: the
    generator, the seed and every draw; the header names the seed; YAML and TraverseConfig read
    back what route_scenario and route_config say."""
    spec = draw_route(4)
    path = write_route(spec, tmp_path / "route.yaml")
    text = path.read_text()
    assert text.startswith("# A generated traverse route, generator seed 4: `python -m rover_sim.world.routes --seed 4")
    data = yaml.safe_load(text)
    reference = load_yaml(config_path("scenarios", "reference_traverse.yaml"))
    assert list(data)[:-1] == list(reference) and list(data)[-1] == "route"
    for key, value in reference.items():
        if isinstance(value, dict):
            assert list(data[key]) == list(value), key
    assert data == route_scenario(spec) and data["kind"] == "traverse"
    assert TraverseConfig.load(path) == route_config(spec)
    record = data["route"]
    assert record["generator"] == "rover_sim.world.routes" and record["seed"] == 4 and data["hazards"]["seed"] == record["hazard_seed"]
    for name in ("distance_m", "bearing_deg", "turn_angle_deg", "turn_steer_deg", "first_leg_m", "target_speed_mh", "soil", "soil_error",
                 "hazard_seed"):
        assert record[name] == getattr(spec, name), name
    assert data["target_speed_mh"] * MH == pytest.approx(route_config(spec).target_speed)


def test_the_hazard_field_scales_with_the_area_and_clears_the_guidance_s_drift():
    """The count is the reference's density times the field's area; the field covers the planned
    route with the margin; the clearance is the reference's plus the straight leg's worst drift."""
    reference = load_yaml(config_path("scenarios", "reference_traverse.yaml"))["hazards"]
    rover = load_rover()
    for seed in (1, 2, 3):
        spec = draw_route(seed)
        x0, x1, y0, y1 = spec.hazard_area_m
        assert spec.hazard_count == round(routes.reference_hazard_density() * (x1 - x0) * (y1 - y0))
        route = planned_route(route_config(spec), rover)
        assert (route.min(axis=0) - (x0, y0) >= routes.HAZARD_MARGIN_M).all() and ((x1, y1) - route.max(axis=0) >= routes.HAZARD_MARGIN_M).all()
        assert spec.hazard_clearance_m >= reference["clearance_m"]
    assert routes.hazard_clearance(0.0, 1.0, 1.0, 60.0) == reference["clearance_m"]
    assert routes.hazard_clearance(100.0, 0.01, 0.02, 60.0) == pytest.approx(reference["clearance_m"] + 100.0 * math.sin(0.012), abs=0.1)


def test_the_ranges_leave_a_straight_leg_before_the_approach():
    """At every corner of the ranges (the nearest target, the longest leg, both steers, the turn
    angle on a grid) the turn ends well outside the approach radius."""
    rover = load_rover()
    approach = TraverseConfig.load().approach_radius
    for radius in (turn_radius(rover, TURN_STEER_DEG[0]), turn_radius(rover, TURN_STEER_DEG[1])):
        for leg in routes.FIRST_LEG_M:
            for angle in np.radians(np.linspace(*TURN_ANGLE_DEG, 101)):
                psi0 = initial_heading(DISTANCE_M[0], 0.0, angle, radius, leg)
                qx, qy = leg + radius * math.sin(angle), radius * (1.0 - math.cos(angle))  # the turn's end in the start's frame
                ex, ey = qx * math.cos(psi0) - qy * math.sin(psi0), qx * math.sin(psi0) + qy * math.cos(psi0)
                assert math.hypot(DISTANCE_M[0] - ex, -ey) > 2.0 * approach
    with pytest.raises(ConfigError, match="allowed are targets farther than that"):
        initial_heading(50.0, 0.0, math.radians(120.0), 77.0, 50.0)


def test_bad_seeds_are_refused():
    for seed in (-1, 1.5, True, "3"):
        with pytest.raises(ConfigError, match="must be an integer >= 0"):
            draw_route(seed)  # type: ignore[arg-type]


def test_cli_writes_the_route_and_refuses_bad_arguments(tmp_path, capsys):
    out = tmp_path / "route_3.yaml"
    assert main(["--seed", "3", "--out", str(out)]) == 0
    assert out.read_text() == route_yaml(draw_route(3))
    assert "route 3" in capsys.readouterr().out
    for argv, word in ((["--seed", "-1", "--out", str(out)], "--seed -1: must be an integer >= 0"),
                       (["--seed", "x", "--out", str(out)], "invalid int value"),
                       (["--seed", "3"], "--out"),
                       (["--out", str(out)], "--seed"),
                       (["--seed", "3", "--out", str(tmp_path / "missing" / "r.yaml")], "does not exist")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert word in err and err.count("\n") == 1, err
