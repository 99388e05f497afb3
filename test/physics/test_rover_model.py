"""Wheel kinematics, slip (Eq. 5), sideslip, Ackermann steering and the forces of Eqs. 10–11.

Wheels are ordered 1L, 1R, 2L, 2R, 3L, 3R; body frame x forward, y left (METHOD §2, §4).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.quasi_static import kinematic_velocity
from rover_slip_loc.physics.rover_model import SPEED_EPS, RoverModel, batch_accelerations, gravity_in_body, sideslip_angle, slip_ratio, world_velocity
from rover_slip_loc.physics.steering import Turn, bicycle_rates, front_rear_turn, front_turn

ROVER = load_rover()
MIRROR_WHEELS = [1, 0, 3, 2, 5, 4]  # 1L <-> 1R, 2L <-> 2R, 3L <-> 3R
SPEED = ROVER.v_nominal  # 1.1 cm/s
# Six-wheel Ackermann about one centre (steered_axles "all"): every wheel can roll without sideslip.
TURNS = {
    "straight": Turn(0.0, 0.0),
    "front 2 deg": front_turn(ROVER, math.radians(2.0), "all"),
    "front -7 deg": front_turn(ROVER, math.radians(-7.0), "all"),
    "front-rear 4 deg": front_rear_turn(ROVER, math.radians(4.0), "all"),
    "centre ahead, tight": Turn(1.0 / 3.0, 1.5),
}


# --- slip, Eq. 5 ------------------------------------------------------------------------------


def test_slip_driving_branch_is_relative_to_the_rim_speed():
    rim, ground = np.array([0.01, 0.02, 0.011]), np.array([0.008, 0.005, 0.011])
    np.testing.assert_allclose(slip_ratio(rim, ground), (rim - ground) / rim, rtol=1e-8, atol=1e-15)
    assert slip_ratio(0.01, 0.0) == pytest.approx(1.0)  # spinning in place: pure slip


def test_slip_braking_branch_is_relative_to_the_ground_speed():
    rim, ground = np.array([0.008, 0.005, 0.0]), np.array([0.01, 0.02, 0.01])
    np.testing.assert_allclose(slip_ratio(rim, ground), (rim - ground) / ground, rtol=1e-8)
    assert slip_ratio(0.0, 0.01) == pytest.approx(-1.0)  # locked wheel: pure skid


def test_slip_is_continuously_differentiable_where_rim_and_ground_speed_meet():
    rim = 0.011
    h = 1e-7 * rim
    left = (slip_ratio(rim, rim) - slip_ratio(rim, rim - h)) / h  # driving side (V < R Omega)
    right = (slip_ratio(rim, rim + h) - slip_ratio(rim, rim)) / h  # braking side
    assert slip_ratio(rim, rim) == 0.0
    assert left == pytest.approx(-1.0 / rim, rel=1e-5)
    assert right == pytest.approx(-1.0 / rim, rel=1e-5)


def test_slip_is_finite_and_bounded_at_and_near_standstill():
    speeds = np.array([0.0, 1e-15, 1e-9, SPEED_EPS, 1e-3, -1e-9])
    rim, ground = np.meshgrid(speeds, speeds)
    with np.errstate(all="raise"):
        slip = slip_ratio(rim, ground)
    assert np.all(np.isfinite(slip)) and np.all(np.abs(slip) <= 1.0)
    assert slip_ratio(0.0, 0.0) == 0.0
    # Far below SPEED_EPS the slip fades to 0 instead of jumping between +-1.
    assert abs(slip_ratio(1e-12, 0.0)) < 1e-5


# --- sideslip and wheel velocities ------------------------------------------------------------


def test_sideslip_is_the_angle_of_the_centre_velocity_in_the_wheel_frame():
    v_long = np.array([0.01, 0.01, 0.01, -0.01, 0.0])
    v_lat = np.array([0.0, 0.01, -0.0025, 0.01, 0.0])
    expected = np.array([0.0, math.pi / 4, -math.atan(0.25), math.pi / 4, 0.0])  # reverse: |V_long|
    np.testing.assert_allclose(sideslip_angle(v_long, v_lat), expected, rtol=1e-8, atol=1e-12)
    sideways = sideslip_angle(0.0, np.array([0.01, -0.01]))
    assert np.all(np.abs(sideways) < 0.5 * math.pi) and sideways[0] == pytest.approx(0.5 * math.pi, abs=1e-3)


@pytest.mark.parametrize("vehicle_model", ["paper", "per_wheel"])
def test_wheel_velocities_are_the_centre_velocity_rotated_into_the_wheel_frame(vehicle_model):
    model = RoverModel(ROVER, load_soil("drift"), vehicle_model=vehicle_model)
    u, v, r = 0.011, -0.0007, 0.002
    delta = np.radians([3.0, 2.0, 1.0, -1.0, -2.5, 0.5])
    state = model.wheel_state(u, v, r, np.full(6, 0.08), delta, np.full(6, 190.0))
    for i in range(6):
        x, y = ROVER.wheel_x[i], ROVER.wheel_y[i]
        centre = np.array([u - r * y, v + r * x])  # body frame
        heading = np.array([math.cos(delta[i]), math.sin(delta[i])])
        left = np.array([-math.sin(delta[i]), math.cos(delta[i])])
        assert state.v_long[i] == pytest.approx(centre @ heading, rel=1e-14)
        assert state.v_lat[i] == pytest.approx(centre @ left, rel=1e-12, abs=1e-18)
    if vehicle_model == "per_wheel":  # each wheel against its own centre's speed along its heading
        np.testing.assert_allclose(state.slip, slip_ratio(0.08 * ROVER.wheel_radius, state.v_long))
    else:  # Eq. 5: one slip, against the rover's speed hypot(u, v)
        np.testing.assert_array_equal(state.slip, slip_ratio(0.08 * ROVER.wheel_radius, math.hypot(u, v)))
    np.testing.assert_allclose(state.sideslip, sideslip_angle(state.v_long, state.v_lat))  # per wheel in both


def test_wheel_velocities_are_the_time_derivative_of_the_wheel_positions():
    """Second method: move the rover rigidly (body velocity (u, v), yaw rate r, Eq. 11 integrated
    in closed form along its circle), follow each wheel centre's world position
    P(t) + Rot(psi(t)) (x_i, y_i), differentiate it numerically (central difference) and project
    it on the wheel's heading psi + delta_i and on its left: that is V_long and V_lat."""
    model = RoverModel(ROVER, load_soil("drift"), vehicle_model="per_wheel")  # slip per wheel, as checked below
    u, v, r = 0.011, -0.0007, 0.002
    delta = np.radians([3.0, 2.0, 1.0, -1.0, -2.5, 0.5])
    rate = 0.09  # rad/s: every rim (12.8 mm/s) faster than its centre
    state = model.wheel_state(u, v, r, np.full(6, rate), delta, np.full(6, 190.0))
    psi0 = 0.7

    def wheel_positions(t: float) -> np.ndarray:  # (6, 2) world positions at time t
        psi = psi0 + r * t
        centre = np.array([u * (math.sin(psi) - math.sin(psi0)) + v * (math.cos(psi) - math.cos(psi0)),
                           -u * (math.cos(psi) - math.cos(psi0)) + v * (math.sin(psi) - math.sin(psi0))]) / r
        c, s = math.cos(psi), math.sin(psi)
        return centre + np.column_stack([c * ROVER.wheel_x - s * ROVER.wheel_y, s * ROVER.wheel_x + c * ROVER.wheel_y])

    h = 0.01  # s: the central difference's error ~ (r h)^2 / 6 relative
    world = (wheel_positions(h) - wheel_positions(-h)) / (2.0 * h)
    heading = psi0 + delta
    np.testing.assert_allclose(state.v_long, world[:, 0] * np.cos(heading) + world[:, 1] * np.sin(heading), rtol=1e-9)
    np.testing.assert_allclose(state.v_lat, -world[:, 0] * np.sin(heading) + world[:, 1] * np.cos(heading), rtol=1e-8)
    # Eq. 5 as printed (the rim is faster than the centre here: driving) and alpha = atan(V_lat / V_long).
    rim = rate * ROVER.wheel_radius
    assert np.all(rim > state.v_long)
    np.testing.assert_allclose(state.slip, (rim - state.v_long) / rim, rtol=1e-8)
    np.testing.assert_allclose(state.sideslip, np.arctan(state.v_lat / state.v_long), rtol=1e-8)


def test_gravity_in_the_body_frame_and_static_wheel_loads():
    slope, psi = math.radians(10.0), math.radians(60.0)
    g = gravity_in_body(slope, psi, ROVER.gravity)
    assert np.linalg.norm(g) == pytest.approx(ROVER.gravity)
    assert gravity_in_body(slope, 0.5 * math.pi, ROVER.gravity)[0] == pytest.approx(-ROVER.gravity * math.sin(slope))  # uphill
    assert gravity_in_body(slope, 0.0, ROVER.gravity)[1] == pytest.approx(-ROVER.gravity * math.sin(slope))  # slope to the left
    loads = RoverModel(ROVER, load_soil("drift")).wheel_loads(g)
    np.testing.assert_allclose(loads, ROVER.static_wheel_load(slope), rtol=1e-14)
    assert world_velocity(1.0, 0.0, 0.5 * math.pi) == pytest.approx((0.0, 1.0), abs=1e-16)


def _tilted_body_gravity(slope: float, azimuth: float, psi: float, g: float) -> np.ndarray:
    """Independent construction: the body axes are the level frame yawed by psi, then rotated
    by the slope about the level line (horizontal, perpendicular to the uphill azimuth), so
    that the body z axis is the surface normal; gravity is projected on them."""
    axis = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])  # level line; rotating +slope about it lifts the uphill side
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    tilt = np.eye(3) + math.sin(-slope) * k + (1.0 - math.cos(-slope)) * k @ k  # Rodrigues
    yaw = np.array([[math.cos(psi), -math.sin(psi), 0.0], [math.sin(psi), math.cos(psi), 0.0], [0.0, 0.0, 1.0]])
    body = tilt @ yaw  # columns: body x, y, z in the world
    normal = body[:, 2]
    uphill = np.array([math.cos(azimuth), math.sin(azimuth)])
    assert normal[2] > 0.0 and normal[:2] @ uphill <= 1e-12  # the normal leans downhill: z up, uphill side raised
    return body.T @ np.array([0.0, 0.0, -g])


@pytest.mark.parametrize("slope_deg", [0.0, 3.0, 15.0])
@pytest.mark.parametrize("azimuth_deg", [-170.0, 0.0, 37.0, 90.0, 200.0])
def test_gravity_on_a_plane_rising_towards_any_azimuth(slope_deg, azimuth_deg):
    g, slope, azimuth = ROVER.gravity, math.radians(slope_deg), math.radians(azimuth_deg)
    for psi in np.radians([-135.0, 0.0, 20.0, 90.0, 181.0]):
        body = gravity_in_body(slope, psi, g, uphill_azimuth=azimuth)
        assert np.linalg.norm(body) == pytest.approx(g, rel=1e-14)  # |g| preserved
        np.testing.assert_allclose(body, _tilted_body_gravity(slope, azimuth, psi, g), atol=1e-12)
        # Rotating the heading and the uphill azimuth together changes nothing.
        np.testing.assert_allclose(gravity_in_body(slope, psi + 0.7, g, uphill_azimuth=azimuth + 0.7), body, atol=1e-14)
    np.testing.assert_allclose(gravity_in_body(0.0, 1.3, g, uphill_azimuth=azimuth), [0.0, 0.0, -g], atol=0.0)  # level
    if slope_deg > 0.0:
        up = gravity_in_body(slope, azimuth, g, uphill_azimuth=azimuth)
        assert up[0] == pytest.approx(-g * math.sin(slope)) and abs(up[1]) < 1e-15  # heading uphill: pulled back
        across = gravity_in_body(slope, azimuth - 0.5 * math.pi, g, uphill_azimuth=azimuth)  # uphill on the left
        assert across[1] == pytest.approx(-g * math.sin(slope)) and abs(across[0]) < 1e-15  # pulled to the right


def test_gravity_rising_towards_plus_y_is_the_old_formula():
    slope = math.radians(12.0)
    for psi in np.radians(np.linspace(-360.0, 360.0, 49)):
        np.testing.assert_allclose(gravity_in_body(slope, psi, ROVER.gravity, uphill_azimuth=0.5 * math.pi),
                                   gravity_in_body(slope, psi, ROVER.gravity), rtol=0.0, atol=1e-15)


# --- Ackermann steering -----------------------------------------------------------------------


@pytest.mark.parametrize("turn", TURNS.values(), ids=TURNS.keys())
def test_ackermann_wheels_roll_without_sideslip_at_the_kinematic_velocity(turn):
    """Six-wheel Ackermann with the electronic differential (the per_wheel model): the
    kinematic motion has every wheel rolling at its rim speed without sideslip."""
    delta = turn.wheel_angles(ROVER)
    omega = turn.wheel_rate_ratios(ROVER) * SPEED / ROVER.wheel_radius
    u, v, r = kinematic_velocity(ROVER, omega, delta, "per_wheel")
    vx, vy = u - r * ROVER.wheel_y, v + r * ROVER.wheel_x
    v_long = np.cos(delta) * vx + np.sin(delta) * vy
    v_lat = -np.sin(delta) * vx + np.cos(delta) * vy
    np.testing.assert_allclose(v_lat, 0.0, atol=1e-15)
    np.testing.assert_allclose(v_long, ROVER.wheel_radius * omega, rtol=1e-12)
    assert math.hypot(u, v) == pytest.approx(SPEED, rel=1e-12)
    assert r == pytest.approx(turn.yaw_rate(SPEED), rel=1e-12, abs=1e-18)


def test_front_steering_by_2_degrees_turns_about_the_rear_axle_at_38_66_m():
    turn = front_turn(ROVER, math.radians(2.0), "all")
    delta = turn.wheel_angles(ROVER)
    u, v, r = kinematic_velocity(ROVER, turn.wheel_rate_ratios(ROVER) * SPEED / ROVER.wheel_radius, delta, "per_wheel")
    rear_x = ROVER.axle_x[2]
    assert v + r * rear_x == pytest.approx(0.0, abs=1e-16)  # the rear axle's centre moves straight ahead
    assert u / r == pytest.approx(38.66, abs=0.005)
    assert u / turn.yaw_rate(SPEED) == pytest.approx(ROVER.wheelbase / math.tan(math.radians(2.0)), rel=1e-12)
    # The bicycle model at the rear axle's speed turns at the same rate.
    assert bicycle_rates(0.0, u, math.radians(2.0), ROVER.wheelbase)[2] == pytest.approx(r, rel=1e-12)
    # Rear wheels straight; inner (left) wheels steer more than outer ones: cot(d_out) - cot(d_in) = track / L'.
    np.testing.assert_array_equal(delta[4:], 0.0)
    assert delta[0] > math.radians(2.0) > delta[1] > 0.0
    track = ROVER.side_y[0] - ROVER.side_y[1]
    assert 1.0 / math.tan(delta[1]) - 1.0 / math.tan(delta[0]) == pytest.approx(track / ROVER.wheelbase, rel=1e-12)
    assert 0.0 < delta[3] < delta[2] < delta[1]  # the middle axle, ahead of the centre, steers a little
    # The paper's front steering: the same front and rear angles, the middle wheels at 0.
    paper = front_turn(ROVER, math.radians(2.0)).wheel_angles(ROVER)
    np.testing.assert_array_equal(paper[[0, 1, 4, 5]], delta[[0, 1, 4, 5]])
    np.testing.assert_array_equal(paper[2:4], 0.0)


def test_front_rear_steering_turns_about_the_midpoint_of_the_axles():
    turn = front_rear_turn(ROVER, math.radians(4.0))
    delta = turn.wheel_angles(ROVER)
    np.testing.assert_allclose(delta[4:], -delta[:2], rtol=1e-12)  # the axles are symmetric about the centre
    np.testing.assert_array_equal(delta[2:4], 0.0)  # the paper's steering: middle wheels at 0
    assert front_rear_turn(ROVER, math.radians(4.0), "all").wheel_angles(ROVER)[2] > 0.0  # six-wheel Ackermann
    assert 1.0 / turn.curvature == pytest.approx(0.5 * ROVER.wheelbase / math.tan(math.radians(4.0)), rel=1e-12)


# --- mirror symmetry of the forces ------------------------------------------------------------


def test_mirrored_steering_gives_mirrored_forces():
    """Reflecting y -> -y maps wheel 1L onto 1R, (u, v, r) onto (u, -v, -r), delta onto -delta and
    the body gravity (gx, gy, gz) onto (gx, -gy, gz): Fx and du/dt stay, Fy, Mz, dv/dt, dr/dt flip."""
    model = RoverModel(ROVER, load_soil("drift"))
    turn = front_rear_turn(ROVER, math.radians(4.0))
    mirrored_turn = front_rear_turn(ROVER, math.radians(-4.0))
    delta = turn.wheel_angles(ROVER)
    mirrored_delta = mirrored_turn.wheel_angles(ROVER)
    np.testing.assert_allclose(mirrored_delta, -delta[MIRROR_WHEELS], rtol=1e-14)
    ratios = turn.wheel_rate_ratios(ROVER)
    np.testing.assert_allclose(mirrored_turn.wheel_rate_ratios(ROVER), ratios[MIRROR_WHEELS], rtol=1e-14)

    omega = ratios * SPEED / ROVER.wheel_radius
    u, v, r = kinematic_velocity(ROVER, omega, delta) * np.array([0.93, 1.4, 0.8])  # slipping, off balance
    gravity = gravity_in_body(math.radians(12.0), math.radians(35.0), ROVER.gravity)
    mirrored_gravity = gravity * np.array([1.0, -1.0, 1.0])

    acc, wheels = model.accelerations(u, v, r, omega, delta, gravity)
    m_acc, m_wheels = model.accelerations(u, -v, -r, omega[MIRROR_WHEELS], mirrored_delta, mirrored_gravity)
    assert np.all(np.abs(acc) > 1e-6), "a non-trivial state"
    np.testing.assert_allclose(m_acc, acc * np.array([1.0, -1.0, -1.0]), rtol=1e-10)
    np.testing.assert_allclose(m_wheels.slip, wheels.slip[MIRROR_WHEELS], rtol=1e-10)
    np.testing.assert_allclose(m_wheels.sideslip, -wheels.sideslip[MIRROR_WHEELS], rtol=1e-10)
    np.testing.assert_allclose(m_wheels.contact.fx, wheels.contact.fx[MIRROR_WHEELS], rtol=1e-10)
    np.testing.assert_allclose(m_wheels.contact.fy, -wheels.contact.fy[MIRROR_WHEELS], rtol=1e-10)
    np.testing.assert_allclose(m_wheels.contact.mz, -wheels.contact.mz[MIRROR_WHEELS], rtol=1e-10)


def test_lateral_forces_resist_a_sideways_slide_and_a_spin():
    """Eqs. 10–11 with straight wheels on flat ground, each wheel turning at its own centre's
    forward speed (no longitudinal slip, so the drawbar pulls are equal and exert no yaw moment):
    a sideways slide (v > 0) is braked, m dv/dt = sum Fy < 0 (Newton's second law with delta = 0,
    r = 0, no gravity along the plane); a spin (r > 0: front wheels slide left, rear ones right)
    is braked, Jz dr/dt < 0. Standing still on the balance, nothing accelerates sideways."""
    model = RoverModel(ROVER, load_soil("drift"))
    flat = gravity_in_body(0.0, 0.0, ROVER.gravity)
    straight = np.zeros(6)

    def own_rates(u, r):  # rim speed = the wheel centre's forward speed u - r y
        return (u - r * ROVER.wheel_y) / ROVER.wheel_radius

    (du, dv, dr), wheels = model.accelerations(SPEED, 0.2 * SPEED, 0.0, own_rates(SPEED, 0.0), straight, flat)
    assert np.all(wheels.sideslip > 0.0) and np.all(wheels.contact.fy < 0.0)
    assert dv == pytest.approx(wheels.contact.fy.sum() / ROVER.mass, rel=1e-12)
    assert du == pytest.approx(wheels.contact.fx.sum() / ROVER.mass, rel=1e-12)
    assert dv < 0.0
    spin = 0.5 * SPEED  # rad/s: the front wheels slide sideways at 0.38 V
    (_, dv, dr), wheels = model.accelerations(SPEED, 0.0, spin, own_rates(SPEED, spin), straight, flat)
    front, rear = slice(0, 2), slice(4, 6)
    assert np.all(wheels.contact.fy[front] < 0.0) and np.all(wheels.contact.fy[rear] > 0.0)
    assert dr < 0.0
    (_, dv, dr), _ = model.accelerations(SPEED, 0.0, 0.0, own_rates(SPEED, 0.0), straight, flat)
    assert dv == 0.0 and dr == 0.0


@pytest.mark.parametrize("vehicle_model", ["paper", "per_wheel"])
def test_a_batch_of_points_on_many_soils_is_each_point_alone(vehicle_model):
    """batch_accelerations (one kernel call for every wheel of every point, each point on its own
    model's soil) gives each point's RoverModel.accelerations: the same arithmetic, wheel by wheel."""
    models = [RoverModel(ROVER, load_soil(name), vehicle_model=vehicle_model) for name in ("drift", "cloddy", "mixed")]
    rng = np.random.default_rng(7)
    n = 7
    which = rng.integers(0, len(models), n)
    u, v, r = 0.011 * (1 + 0.1 * rng.standard_normal(n)), 1e-4 * rng.standard_normal(n), 1e-4 * rng.standard_normal(n)
    omega = 0.08 * (1 + 0.05 * rng.standard_normal((n, 6)))
    delta = np.radians(5.0) * rng.standard_normal((n, 6))
    gravity = np.array([gravity_in_body(math.radians(s), math.radians(h), ROVER.gravity)
                        for s, h in zip(rng.uniform(0, 20, n), rng.uniform(-180, 180, n))])
    acc, wheels = batch_accelerations(models, which, u, v, r, omega, delta, gravity)
    assert acc.shape == (n, 3) and wheels.slip.shape == (n, 6)
    for k in range(n):
        alone, alone_wheels = models[which[k]].accelerations(u[k], v[k], r[k], omega[k], delta[k], gravity[k])
        np.testing.assert_allclose(acc[k], alone, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(wheels.point(k).contact.fx, alone_wheels.contact.fx, rtol=1e-13, atol=1e-12)
    # A point on another soil is another answer (the rows do select the models).
    other = (which + 1) % len(models)
    assert not np.allclose(batch_accelerations(models, other, u, v, r, omega, delta, gravity)[0], acc, rtol=1e-6)
