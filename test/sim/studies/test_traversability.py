"""The study's numbers (rover_sim.studies.traversability): trafficability limits, metrics, loop geometry."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import MH, load_rover, load_soil
from rover_slip_loc.physics.rover_model import RoverModel
from rover_sim.world.runner import Trajectory
from rover_sim.world.scenarios import load_scenario
from rover_sim.studies.traversability import (
    ackermann_reference,
    bicycle_reference,
    drive_metrics,
    is_trafficable,
    run_trafficability,
    steady_uphill,
)

ROVER = load_rover()


@pytest.fixture(scope="module")
def limits():
    study = load_scenario("trafficability", {"tolerance_deg": 0.05, "sweep_step_deg": 2.0})
    return study, run_trafficability(study, ROVER)


# docs/traversability.md, "Scenario 3" (reproduce, bisection to 0.01 deg), rounded to 0.01 deg.
PUBLISHED_LIMITS_DEG = {"cloddy": 30.23, "mixed": 26.87, "drift": 21.76}


def test_trafficability_limits_are_the_published_ones(limits):
    """Both bisections return the lower end of a bracket around the same limit L: the published
    value P in [L - 0.01, L] (rounded to +-0.005), this fixture's F in [L - tolerance, L]; so
    P - tolerance - 0.005 <= F <= P + 0.015. Ordered as the soils' strength."""
    study, found = limits
    by_soil = {limit.soil: math.degrees(limit.limit) for limit in found}
    tolerance = math.degrees(study.tolerance)
    assert set(by_soil) == set(PUBLISHED_LIMITS_DEG)
    for soil, published in PUBLISHED_LIMITS_DEG.items():
        assert published - tolerance - 0.005 <= by_soil[soil] <= published + 0.015, soil
    assert by_soil["cloddy"] > by_soil["mixed"] > by_soil["drift"]


def test_trafficability_limit_is_where_the_slip_reaches_the_threshold(limits):
    study, found = limits
    for limit in found:
        assert limit.bracket_note == ""
        assert is_trafficable(limit.at_limit, study.slip_threshold)
        assert not is_trafficable(limit.beyond, study.slip_threshold)
        assert limit.beyond.slope - limit.at_limit.slope <= study.tolerance + 1e-12
        assert limit.at_limit.slip < study.slip_threshold
        # Near the limit the loop cannot reach Vd: it is held at v_max.
        assert limit.at_limit.held_at_v_max


def test_steady_uphill_slip_grows_with_the_slope(limits):
    """The bisection assumes it: where a balance exists the slip increases with the slope, and
    past the first slope without one there is none."""
    _, found = limits
    for limit in found:
        balanced = [s.balanced for s in limit.sweep]
        first_unbalanced = balanced.index(False) if False in balanced else len(balanced)
        assert not any(balanced[first_unbalanced:])
        slips = [s.slip for s in limit.sweep[:first_unbalanced]]
        assert np.all(np.diff(slips) > 0.0)
        assert 0.0 < slips[0] < 0.1  # level ground: compaction resistance only


def test_no_balance_means_untrafficable():
    model = RoverModel(ROVER, load_soil("drift"))
    state = steady_uphill(model, math.radians(40.0), 40.0 * MH, 3.6 * MH)
    assert not state.balanced and state.slip == math.inf
    assert not is_trafficable(state, 0.9)
    easy = steady_uphill(model, math.radians(5.0), 40.0 * MH, 3.6 * MH)
    assert easy.balanced and not easy.held_at_v_max
    assert easy.speed == pytest.approx(40.0 * MH, rel=1e-6)  # the speed loop's fixed point


def _trajectory(t, psi, speed, commanded, slip) -> Trajectory:
    n = len(t)
    zeros = np.zeros(n)
    return Trajectory(
        t=np.asarray(t, float), x=zeros, y=zeros, psi=np.asarray(psi, float), u=np.asarray(speed, float), v=zeros,
        r=zeros, commanded_speed=np.asarray(commanded, float), target_speed=zeros, wheel_rates=np.ones((n, 6)),
        steer=np.zeros((n, 6)), slip=np.asarray(slip, float), sideslip=np.zeros((n, 6)),
    )


def test_drive_metrics():
    t = [0.0, 60.0, 120.0]
    # The heading wraps: +170 deg, -170 deg (= +190), -150 deg (= +210): 40 deg turned in all.
    psi = np.radians([170.0, -170.0, -150.0])
    slip = np.array([[0.1] * 6, [0.2, -0.3, 0.0, 0.0, 0.0, 0.0], [0.05] * 6])
    metrics = drive_metrics(_trajectory(t, psi, [30 * MH, 40 * MH, 60 * MH], [35 * MH, 50 * MH, 45 * MH], slip))
    assert metrics.heading_change_deg == pytest.approx(40.0)
    assert metrics.max_slip == pytest.approx(0.2) and metrics.min_slip == pytest.approx(-0.3)
    assert metrics.max_commanded_speed_mh == pytest.approx(50.0)
    assert metrics.mean_speed_mh == pytest.approx((35.0 + 50.0) / 2)  # trapezoidal time average
    assert set(metrics.as_dict()) == {"max_slip", "min_slip", "heading_change_deg", "max_commanded_speed_mh", "mean_speed_mh"}


def test_bicycle_and_no_slip_references_differ_by_the_reference_point_only():
    scenario = load_scenario("loop_cloddy")
    period = 2 * math.pi * ROVER.wheelbase / math.tan(scenario.steer) / (40.0 * MH)
    t = np.linspace(0.0, period, 200)
    bicycle = bicycle_reference(scenario, ROVER, t)
    no_slip = ackermann_reference(scenario, ROVER, t)
    assert np.hypot(bicycle[-1, 0], bicycle[-1, 1]) < 1e-9  # one full kinematic loop closes
    assert bicycle[-1, 2] - bicycle[0, 2] == pytest.approx(2 * math.pi)
    gap = np.hypot(no_slip[:, 0] - bicycle[:, 0], no_slip[:, 1] - bicycle[:, 1])
    x_rear = ROVER.axle_x[2]
    assert np.max(gap) == pytest.approx(2 * abs(x_rear), rel=0.02)  # (I - Rot(pi)) x_c at half a loop
    # The CoM circle: radius hypot(R_turn, x_rear), as on hard ground.
    r_turn = ROVER.wheelbase / math.tan(scenario.steer)
    centre = np.array([-r_turn, x_rear])
    assert np.allclose(np.hypot(no_slip[:, 0] - centre[0], no_slip[:, 1] - centre[1]), math.hypot(r_turn, x_rear))


@pytest.mark.parametrize("soil", ["cloddy", "mixed", "drift"])
def test_straight_uphill_is_the_same_in_both_vehicle_models(soil):
    """Straight uphill every wheel centre moves at u (no steering, no yaw, no sideslip), so the
    paper's one slip against hypot(u, v) and the per-wheel slips are the same: the steady
    states of the trafficability study agree to the solvers' tolerance at every slope."""
    models = [RoverModel(ROVER, load_soil(soil), vehicle_model=m) for m in ("paper", "per_wheel")]
    for slope_deg in (0.0, 10.0, 20.0, 25.0):
        paper, per_wheel = (steady_uphill(m, math.radians(slope_deg), 40.0 * MH, 3.6 * MH) for m in models)
        assert paper.balanced == per_wheel.balanced
        if paper.balanced:
            assert paper.slip == pytest.approx(per_wheel.slip, rel=1e-9)
            assert paper.commanded_speed == pytest.approx(per_wheel.commanded_speed, rel=1e-9)
