"""The truth on terrain worlds (rover_sim.world.world_traverse, runner.simulate with a Terrain): the
rover completes every world, holds the line on 15° side slopes in drift, its wheel rates are
open loop (no slip in them), the ground it records is the world's, the terrain path agrees with
the plane path, and no estimator reads the truth."""
from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rover_slip_loc.estimation.estimators import Measurement
from rover_slip_loc.physics.config import MH, load_rover, load_soil
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_slip_loc.physics.steering import turn
from rover_sim.studies.localization_study import make_estimators
from rover_sim.world.controllers import Command, PathGains, line_steer
from rover_sim.world.runner import Terrain, simulate
from rover_sim.world.sensors import SensorNoise, sample_measurements
from rover_sim.world.world_traverse import SEGMENT_TYPES, run_world, segment_shares, segment_types
from rover_sim.world.worlds import list_worlds, load_world, world_dir

ROVER = load_rover()
R = ROVER.wheel_radius


@pytest.fixture(scope="module")
def runs():
    """Every world's full truth (about 0.5 s each)."""
    return {name: run_world(load_world(name), ROVER) for name in list_worlds()}


def test_the_rover_completes_every_world(runs):
    for name, run in runs.items():
        tr, world = run.trajectory, run.world
        assert run.target_reached, (name, run.final_distance_to_target)
        assert 300.0 <= tr.distance <= 450.0 and 9.5 <= tr.t[-1] / 3600.0 <= 12.5, name
        assert run.hazard_clearance > 0.0, name  # no hazard touched
        assert np.all(tr.speed[:-1] > 0.5 * 3.6 * MH), name  # never stalls
        # On every leg, away from its ends, the rover stays near the leg's line (Eq. 14).
        route = world.route
        for (ax, ay), (bx, by) in zip(route[:-1], route[1:]):
            heading, length = math.atan2(by - ay, bx - ax), math.hypot(bx - ax, by - ay)
            along = (tr.x - ax) * math.cos(heading) + (tr.y - ay) * math.sin(heading)
            across = -(tr.x - ax) * math.sin(heading) + (tr.y - ay) * math.cos(heading)
            mid = (along > 20.0) & (along < length - 20.0) & (np.abs(across) < 10.0)
            assert mid.sum() > 20 and np.max(np.abs(across[mid])) < 2.5, (name, np.max(np.abs(across[mid])))


def test_worlds_span_the_slopes_they_promise(runs):
    g = runs["slopes"].trajectory.gravity_body
    roll = np.degrees(np.arcsin(np.abs(g[:, 1]) / ROVER.gravity))
    assert roll.max() > 13.0  # side slopes of ~15 degrees under the wheels
    assert segment_shares(runs["slopes"].trajectory, runs["slopes"].world)["across"] > 0.8
    assert segment_shares(runs["rolling"].trajectory, runs["rolling"].world)["up_down"] > 0.1
    assert set(runs["patches_flat"].trajectory.soil) == {"drift", "mixed", "cloddy"}
    assert np.all(runs["patches_flat"].trajectory.gravity_body[:, :2] == 0.0)


def test_the_recorded_ground_is_the_world_s(runs):
    for run in runs.values():
        tr, w = run.trajectory, run.world
        assert tr.soil.shape == tr.t.shape and tr.gravity_body.shape == (len(tr.t), 3)
        for k in range(0, len(tr.t), 37):
            assert tr.soil[k] == w.soil_at(tr.x[k], tr.y[k])
            np.testing.assert_array_equal(tr.gravity_body[k], w.gravity_body(tr.x[k], tr.y[k], tr.psi[k], ROVER.gravity))


def test_wheel_rates_are_open_loop_and_carry_no_slip(runs):
    """The commanded speed is Vd (R Omega = Vd) before the final approach, whatever the soil and
    slope do to the true speed; the wheel rates are exactly the commanded speed over R."""
    for run in runs.values():
        tr, g = run.trajectory, run.world.guidance
        np.testing.assert_array_equal(tr.wheel_rates, np.repeat(tr.commanded_speed[:, None] / R, 6, axis=1))
        far = np.hypot(tr.x - run.world.target[0], tr.y - run.world.target[1]) > g.approach_radius + 1.0
        assert np.all(tr.commanded_speed[far] == g.target_speed)
        assert np.std(tr.speed[far]) > 1e-4 * g.target_speed and np.all(np.isnan(tr.target_speed))  # the truth varies; no loop on it


def _side_slope_world(tmp_path: Path, heading_deg: float) -> Path:
    """A drift world whose one mode (400 m wavelength) makes slopes rising north or south, and a
    route straight across (east or west) along the line where the slope is steepest, 15 deg."""
    text = (world_dir() / "slopes.yaml").read_text()
    for old, new in [("classes: [drift, mixed, cloddy]", "classes: [drift]"), ("area_fractions: [0.40, 0.35, 0.25]", "area_fractions: [1.0]"),
                     ("modes: 2 ", "modes: 1 "), ("wavelength_m: [200.0, 300.0]", "wavelength_m: [400.0, 400.0]"),
                     ("gradient_azimuth_deg: [75.0, 105.0]", "gradient_azimuth_deg: [90.0, 90.0]"),
                     ("area_m: [-30.0, 430.0, -30.0, 90.0]", "area_m: [-220.0, 220.0, -120.0, 120.0]"),
                     ("waypoints_m: [[150.0, 0.0], [230.0, 60.0], [400.0, 60.0]]", "waypoints_m: [[WAYPOINT]]")]:
        assert old in text, old
        text = text.replace(old, new)
    probe = tmp_path / "probe.yaml"
    probe.write_text(text.replace("WAYPOINT", "100.0, 0.0"))
    ys = np.linspace(-100.0, 100.0, 20001)  # more than half a wavelength: a steepest line lies inside
    steepest = float(ys[np.argmax(load_world(probe).slope(np.zeros_like(ys), ys))])
    x0 = -200.0 * math.cos(math.radians(heading_deg))
    text = text.replace("start: {x_m: 0.0, y_m: 0.0, heading_deg: 0.0}", f"start: {{x_m: {x0}, y_m: {steepest}, heading_deg: {heading_deg}}}")
    text = text.replace("WAYPOINT", f"{-x0}, {steepest}")
    path = tmp_path / f"side_slope_{int(heading_deg)}.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("heading_deg", [0.0, 180.0])
def test_the_paper_rover_holds_the_line_across_15_degrees_of_drift(tmp_path, heading_deg):
    world = load_world(_side_slope_world(tmp_path, heading_deg))
    run = run_world(world, ROVER)
    tr = run.trajectory
    slope = np.degrees(np.arccos(-tr.gravity_body[:, 2] / ROVER.gravity))
    roll = np.degrees(np.arcsin(np.abs(tr.gravity_body[:, 1]) / ROVER.gravity))
    assert slope.min() > 14.9 and slope.max() <= 15.0 + 1e-9  # the whole way across a 15 deg slope,
    assert roll.min() > 13.0  # the rover crabbing a few degrees uphill of the across-slope heading
    assert set(tr.soil) == {"drift"}
    assert run.target_reached and np.max(np.abs(tr.y - world.start[1])) < 2.0  # reaches the far side on the line
    assert np.min(tr.speed[:-1]) > 0.5 * world.guidance.v_min and np.mean(tr.speed[:-25]) > 0.85 * world.guidance.target_speed


def _line_run(gains: PathGains, offset: float):
    model = RoverModel(ROVER, load_soil("drift"))

    def controller(t, x, y, psi):
        delta = line_steer(x, y, psi, (0.0, 0.0), 0.0, gains, math.radians(20.0))
        return Command(turn(ROVER, "front_rear", delta, "front_rear", "ackermann"), wheel_rate=40.0 * MH / R)

    return simulate(model, 0.0, (0.0, offset, 0.0), 4 * 3600.0, controller)


def test_the_paper_s_line_gains_oscillate_under_the_60_s_hold_the_worlds_do_not():
    """Why the worlds state their own Eq. 14 gains (config/worlds/*.yaml)."""
    paper = _line_run(PathGains(), 2.0)
    assert np.max(np.abs(paper.y[-60:])) > 2.0  # a 2 m offset grows on level ground
    world = load_world("patches_flat").guidance.line_gains
    settled = _line_run(world, 2.0)
    assert np.max(np.abs(settled.y[40:])) < 0.1


def test_a_uniform_terrain_is_the_plane():
    """The terrain code path (ground looked up at every substep) on a uniform soil and a plane's
    gravity gives the plane path exactly."""
    soil, slope = load_soil("mixed"), math.radians(12.0)
    model = RoverModel(ROVER, soil)

    def controller(t, x, y, psi):
        return Command(turn(ROVER, "front_rear", math.radians(3.0), "front_rear", "ackermann"), wheel_rate=40.0 * MH / R)

    plane = simulate(model, slope, (0.0, 0.0, 0.3), 3600.0, controller, substeps=2)
    terrain = Terrain(soil_at=lambda x, y: soil, gravity_body=lambda x, y, psi: gravity_in_body(slope, psi, ROVER.gravity))
    ground = simulate(RoverModel(ROVER, soil), 0.0, (0.0, 0.0, 0.3), 3600.0, controller, substeps=2, terrain=terrain)
    for name in ("x", "y", "psi", "u", "v", "r", "slip"):
        np.testing.assert_array_equal(getattr(ground, name), getattr(plane, name))
    assert plane.soil is None and set(ground.soil) == {"mixed"}


def test_segment_types():
    w = load_world("slopes")
    x, y = 100.0, 40.0
    gx, gy = w.gradient(x, y)
    uphill = math.atan2(gy, gx)
    assert math.degrees(w.slope(x, y)) > 2.0
    psi = np.array([uphill, uphill + math.pi, uphill + 0.5 * math.pi, uphill - 0.5 * math.pi, uphill + math.radians(40.0), uphill + math.radians(50.0)])
    stub = _stub(len(psi))
    tr = dataclasses.replace(stub, x=np.full(len(psi), x), y=np.full(len(psi), y), psi=psi)
    assert list(segment_types(tr, w)) == ["up_down", "up_down", "across", "across", "up_down", "across"]
    assert set(segment_types(stub, load_world("patches_flat"))) == {"flat"}
    shares = segment_shares(tr, w)
    assert set(shares) == set(SEGMENT_TYPES) and sum(shares.values()) == pytest.approx(1.0)


def _stub(n: int):
    from rover_sim.world.runner import Trajectory

    z = np.zeros(n)
    return Trajectory(t=np.arange(n) * 60.0, x=z + 10.0, y=z + 10.0, psi=z, u=z, v=z, r=z, commanded_speed=z, target_speed=z,
                      wheel_rates=np.zeros((n, 6)), steer=np.zeros((n, 6)), slip=np.zeros((n, 6)), sideslip=np.zeros((n, 6)))


# -- no estimator reads the truth -------------------------------------------------------------------


def _tracks(measurements: list[Measurement], pose, soil):
    out = {}
    for name, estimator in make_estimators(ROVER, pose, SensorNoise(), soil).items():
        out[name] = np.array([(e.x, e.y, e.psi, e.u, e.v, e.yaw_rate) for e in map(estimator.step, measurements)])
    return out


def test_no_estimator_reads_the_truth(runs):
    """The estimators see the Measurement fields only, and those carry nothing of the truth
    beyond the sensor model: (1) perturbing every true field of the trajectory after sampling
    leaves the estimates unchanged; (2) the fields the sensors do not measure (position, body
    velocities, slip, sideslip, soil) do not change the measurements; (3) the wheel rates are
    Vd / R times noise, independent of the true slip."""
    run = runs["slopes"]
    tr = copy.deepcopy(run.trajectory)
    tr_short = dataclasses.replace(tr, **{f: getattr(tr, f)[:240] for f in ("t", "x", "y", "psi", "u", "v", "r", "commanded_speed", "target_speed",
                                                                           "wheel_rates", "steer", "slip", "sideslip", "soil", "gravity_body", "wheel_torques")})
    assert {f.name for f in dataclasses.fields(Measurement)} == {"stamp", "wheel_rates", "steer", "yaw_rate", "heading", "specific_force", "wheel_torques", "commanded_wheel_rate"}
    ms = sample_measurements(tr_short, SensorNoise(), 1001, R, ROVER.gravity)
    pose = (float(tr_short.x[0]), float(tr_short.y[0]), float(tr_short.psi[0]))
    before = _tracks(ms, pose, load_soil("drift"))
    rng = np.random.default_rng(0)
    for name in ("x", "y", "psi", "u", "v", "r", "slip", "sideslip", "gravity_body"):
        getattr(tr_short, name)[...] += rng.normal(size=getattr(tr_short, name).shape)  # in place: a view would show
    tr_short.soil[...] = "cloddy"
    after = _tracks(ms, pose, load_soil("drift"))
    for name in before:
        np.testing.assert_array_equal(before[name], after[name])
    # (2) sampling a trajectory whose unmeasured fields are garbage gives the same measurements.
    truth = run.trajectory
    garbage = dataclasses.replace(truth, x=truth.x * 0 + 1e3, y=truth.y * 0 - 7.0, u=truth.u * 3.0, v=truth.v + 1.0,
                                  slip=truth.slip * 0 + 0.9, sideslip=truth.sideslip + 0.2, soil=np.full(len(truth.t), "hard"))
    a = sample_measurements(truth, SensorNoise(), 1002, R, ROVER.gravity)
    b = sample_measurements(garbage, SensorNoise(), 1002, R, ROVER.gravity)
    for ma, mb in zip(a, b):
        for f in ("wheel_rates", "steer", "specific_force"):
            np.testing.assert_array_equal(getattr(ma, f), getattr(mb, f))
        assert (ma.stamp, ma.yaw_rate, ma.heading) == (mb.stamp, mb.yaw_rate, mb.heading)
    # (3) wheel rates: the commanded rate times (1 + noise of the METHOD §7 law), uncorrelated with the slip.
    rates = np.array([m.wheel_rates for m in a])[1:]
    commanded = truth.commanded_speed[:-1, None] / R
    relative = rates / commanded - 1.0
    sigma = 0.0025 / (R * 0.0779)  # relative sigma of the rate noise law (0.25 cm/s at 0.0779 rad/s)
    assert np.std(relative) == pytest.approx(sigma, rel=0.05) and abs(np.mean(relative)) < 4.0 * sigma / math.sqrt(relative.size)
    slip = truth.slip[:-1]
    assert np.ptp(slip) > 0.05  # the slip does vary along the world
    assert abs(np.corrcoef(relative.ravel(), slip.ravel())[0, 1]) < 0.05


def test_the_terrain_truth_and_the_estimator_agree_where_the_model_is_exact(tmp_path):
    """On a one-soil 15 deg world with perfect sensors, the slip-corrected
    estimator on the true soil reads the slope from the accelerometer and follows the truth to
    centimetres; on a wrong soil it does not (this test can fail)."""
    text = (world_dir() / "slopes.yaml").read_text()
    path = tmp_path / "one_soil.yaml"
    path.write_text(text.replace("classes: [drift, mixed, cloddy]", "classes: [drift]").replace("area_fractions: [0.40, 0.35, 0.25]", "area_fractions: [1.0]"))
    tr = run_world(load_world(path), ROVER).trajectory
    assert np.max(np.abs(tr.gravity_body[:, 1])) > ROVER.gravity * math.sin(math.radians(8.0))
    ms = sample_measurements(tr, SensorNoise.perfect(), 0, R, ROVER.gravity)
    pose = (0.0, 0.0, float(tr.psi[0]))

    def final_error(soil):
        from rover_slip_loc.estimation.estimators import SlipCorrectedOdometry

        est = SlipCorrectedOdometry(ROVER, soil, pose, noise=SensorNoise.perfect().filter_noise())
        e = [est.step(m) for m in ms][-1]
        return math.hypot(e.x - tr.x[-1], e.y - tr.y[-1])

    assert final_error(load_soil("drift")) < 0.05
    assert final_error(load_soil("cloddy")) > 1.0
