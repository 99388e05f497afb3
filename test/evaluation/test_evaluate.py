"""rover_slip_loc.evaluation: metrics against ground truth, offline rerun, TUM export, CLI errors."""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rover_slip_loc import evaluation as ev
from rover_slip_loc.bags import BagWriter, jazzy_typestore
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.estimation.estimators import DeadReckoning, SlipCorrectedOdometry
from rover_slip_loc.estimation.inputs import ALL_JOINTS, contract_wheel_angles
from rover_slip_loc.estimation.parameters import soil_from_parameters
from rover_sim.apps import evaluate_cli
from rover_sim.world.sensors import SensorNoise, sample_measurements
from rover_sim.world.traverse import TraverseConfig, run_traverse

store = jazzy_typestore()
T = store.types
Time = T["builtin_interfaces/msg/Time"]
Header = T["std_msgs/msg/Header"]
JointState = T["sensor_msgs/msg/JointState"]
Imu = T["sensor_msgs/msg/Imu"]
Odometry = T["nav_msgs/msg/Odometry"]
Quaternion = T["geometry_msgs/msg/Quaternion"]
Vector3 = T["geometry_msgs/msg/Vector3"]
Point = T["geometry_msgs/msg/Point"]
Pose = T["geometry_msgs/msg/Pose"]
PoseWithCovariance = T["geometry_msgs/msg/PoseWithCovariance"]
Twist = T["geometry_msgs/msg/Twist"]
TwistWithCovariance = T["geometry_msgs/msg/TwistWithCovariance"]

T0 = 1020.0  # the bag's first stamp [s]: on the period grid (multiples of 60 s), as the simulator's epochs are
BAD_EPOCH = 10  # its joint_states hold a NaN steering angle: the sample is skipped
OTHER_OFFSET_M = 1.0  # /odometry/other = truth shifted east by this
# The bag's "recorded" node outputs are NOT the library's estimates: each differs from them at
# one epoch by a known amount (topic -> epoch, dx [m], dy [m], dyaw [rad]), so the report's
# rerun-vs-recorded difference has a value known in advance instead of 0 by construction.
RECORDED_OFFSETS = {"odometry/slip_corrected": (7, 0.25, 0.0, 0.0), "odometry/wheel_imu": (12, 0.0, -0.01, 0.03)}


def _key(seconds: float) -> tuple[int, int]:
    return divmod(int(round(seconds * 1e9)), 1_000_000_000)


def _header(seconds: float, frame: str = "base_link"):
    sec, nsec = _key(seconds)
    return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame)


def _quat_euler(roll: float, pitch: float, yaw: float):
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return Quaternion(
        x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
        z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy,
    )


def _joint_state(m, angles, nan: bool = False):
    steer = np.asarray(m.steer, dtype=float).copy()
    if nan:
        steer[2] = math.nan
    return JointState(
        header=_header(m.stamp), name=list(ALL_JOINTS),
        position=np.concatenate([angles, steer]).astype(float),
        velocity=np.concatenate([m.wheel_rates, np.zeros(6)]).astype(float),
        effort=np.zeros(0),
    )


def _imu(m):
    fx, fy, fz = (float(f) for f in m.specific_force)
    roll, pitch = math.atan2(fy, fz), math.atan2(-fx, math.hypot(fy, fz))
    zeros = np.zeros(9)
    no_heading = m.heading is None  # the paper sensor set: orientation not provided (REP 145)
    return Imu(
        header=_header(m.stamp), orientation=_quat_euler(roll, pitch, 0.0 if no_heading else float(m.heading)),
        orientation_covariance=np.array([-1.0] + [0.0] * 8) if no_heading else zeros, angular_velocity=Vector3(x=0.0, y=0.0, z=float(m.yaw_rate)),
        angular_velocity_covariance=zeros, linear_acceleration=Vector3(x=fx, y=fy, z=fz),
        linear_acceleration_covariance=zeros,
    )


def _odometry(seconds: float, x: float, y: float, yaw: float):
    return Odometry(
        header=_header(seconds, "odom"), child_frame_id="base_link",
        pose=PoseWithCovariance(pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=_quat_euler(0.0, 0.0, yaw)), covariance=np.zeros(36)),
        twist=TwistWithCovariance(twist=Twist(linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36)),
    )


@dataclasses.dataclass
class Scenario:
    bag: Path
    truth: object  # Trajectory
    measurements: list
    used: list  # the measurements the node uses (BAD_EPOCH dropped)
    reference: dict  # topic -> list[Estimate] from the library estimators
    recorded: dict  # topic -> list of (stamp, x, y, yaw) written as the node's output


def _library_estimates(used, soil):
    rover = load_rover()
    sc, dr = SlipCorrectedOdometry(rover, soil, (0.0, 0.0, 0.0)), DeadReckoning(rover, (0.0, 0.0, 0.0))
    return {ev.SLIP_ODOM_TOPIC: [sc.step(m) for m in used], ev.DR_ODOM_TOPIC: [dr.step(m) for m in used]}


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Scenario:
    rover = load_rover()
    run = run_traverse(rover, dataclasses.replace(TraverseConfig.load(), max_duration=1800.0))
    tr = run.trajectory
    measurements = [dataclasses.replace(m, stamp=m.stamp + T0)
                    for m in sample_measurements(tr, SensorNoise(), 5, rover.wheel_radius, rover.gravity)]
    # Without BAD_EPOCH's joint_states its period has no wheel sample: it merges into the next
    # (periods R2), whose wheel rates are then the angle increment over both periods (R3) and
    # whose steering is the next sample's, held back over both; the IMU's period BAD_EPOCH is unpaired.
    bad, after = measurements[BAD_EPOCH], measurements[BAD_EPOCH + 1]
    merged = dataclasses.replace(after, wheel_rates=0.5 * (np.asarray(bad.wheel_rates) + np.asarray(after.wheel_rates)))
    used = [merged if k == BAD_EPOCH + 1 else m for k, m in enumerate(measurements) if k != BAD_EPOCH]
    reference = _library_estimates(used, load_soil(ev.node_parameters()["soil"]))
    estimate_at = {topic: {_key(e.stamp): e for e in estimates} for topic, estimates in reference.items()}
    recorded: dict = {topic: [] for topic in ev.NODE_OUTPUT_TOPICS}
    bag = tmp_path_factory.mktemp("eval") / "run"
    with BagWriter(bag) as w:
        w.add_topic("joint_states", "sensor_msgs/msg/JointState")
        w.add_topic("imu/data", "sensor_msgs/msg/Imu")
        w.add_topic("ground_truth/odom", "nav_msgs/msg/Odometry")
        for topic in (*ev.NODE_OUTPUT_TOPICS, "odometry/other"):
            w.add_topic(topic, "nav_msgs/msg/Odometry")
        for k, (m, angles) in enumerate(zip(measurements, contract_wheel_angles(measurements))):
            ns = int(round(m.stamp * 1e9))
            w.write("joint_states", ns, _joint_state(m, angles, nan=k == BAD_EPOCH))
            w.write("imu/data", ns, _imu(m))
            w.write("ground_truth/odom", ns, _odometry(m.stamp, float(tr.x[k]), float(tr.y[k]), float(tr.psi[k])))
            w.write("odometry/other", ns + 1, _odometry(m.stamp, float(tr.x[k]) + OTHER_OFFSET_M, float(tr.y[k]), float(tr.psi[k])))
            for topic in ev.NODE_OUTPUT_TOPICS:
                e = estimate_at[topic].get(_key(m.stamp))
                if e is not None:
                    epoch, dx, dy, dyaw = RECORDED_OFFSETS[topic]
                    row = (e.stamp, e.x + dx, e.y + dy, e.psi + dyaw) if k == epoch else (e.stamp, e.x, e.y, e.psi)
                    recorded[topic].append(row)
                    w.write(topic, ns + 2, _odometry(*row))
    return Scenario(bag, tr, measurements, used, reference, recorded)


@pytest.fixture(scope="module")
def evaluated(scenario, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "eval"
    assert evaluate_cli.main([str(scenario.bag), "--out", str(out), "--rerun"]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def _wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def test_metrics_equal_hand_computed_errors(scenario, evaluated) -> None:
    _, metrics = evaluated
    tr = scenario.truth
    index = {_key(m.stamp): k for k, m in enumerate(scenario.measurements)}
    distance = float(np.sum(np.hypot(np.diff(tr.x), np.diff(tr.y))))
    assert metrics["ground_truth"]["distance_m"] == pytest.approx(distance, rel=1e-12)
    assert metrics["ground_truth"]["duration_h"] == pytest.approx((tr.t[-1] - tr.t[0]) / 3600.0, rel=1e-12)
    assert metrics["bag"] == str(scenario.bag)
    for topic, estimates in scenario.reference.items():
        # The recorded topic's metrics from what was written, the rerun's from the library's estimates.
        for name, rows in ((topic, scenario.recorded[topic]), ("rerun/" + topic, [(e.stamp, e.x, e.y, e.psi) for e in estimates])):
            ks = [index[_key(stamp)] for stamp, *_ in rows]
            err = np.array([math.hypot(x - tr.x[k], y - tr.y[k]) for (_, x, y, _), k in zip(rows, ks)])
            m = metrics[name]
            assert m["samples"] == len(scenario.used) == len(scenario.measurements) - 1
            assert m["final_error_m"] == pytest.approx(err[-1], abs=1e-9)
            assert m["rmse_m"] == pytest.approx(math.sqrt(np.mean(err**2)), abs=1e-9)
            assert m["final_heading_error_deg"] == pytest.approx(math.degrees(_wrap(rows[-1][3] - tr.psi[ks[-1]])), abs=1e-7)
            assert m["error_pct_of_distance"] == pytest.approx(100.0 * err[-1] / distance, rel=1e-9)
        assert metrics[topic]["final_error_m"] > 0.01  # a real error, not a trivially zero one
        assert metrics[topic]["rmse_m"] != metrics["rerun/" + topic]["rmse_m"]  # the offset epoch counts
    other = metrics["odometry/other"]
    assert other["samples"] == len(scenario.measurements)
    assert other["final_error_m"] == pytest.approx(OTHER_OFFSET_M, abs=1e-9)
    assert other["rmse_m"] == pytest.approx(OTHER_OFFSET_M, abs=1e-9)
    assert other["final_heading_error_deg"] == pytest.approx(0.0, abs=1e-9)
    assert "ground_truth/odom" not in metrics


def test_rerun_equals_library_estimators(scenario, evaluated) -> None:
    result = ev.rerun(scenario.bag)
    assert set(result) == {"odometry/slip_corrected", "odometry/wheel_imu"}
    for topic, expected in scenario.reference.items():
        got = result[topic]
        assert len(got) == len(expected) == len(scenario.used)
        for a, b in zip(got, expected):
            assert a.stamp == b.stamp
            for f in ("x", "y", "psi", "u", "v", "yaw_rate"):
                assert abs(getattr(a, f) - getattr(b, f)) <= 1e-12, f
            np.testing.assert_allclose(a.covariance, b.covariance, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.slip, b.slip, rtol=0, atol=1e-12)
    _, metrics = evaluated
    diffs = metrics["rerun_vs_recorded_max_abs_diff"]
    assert set(diffs) == set(ev.NODE_OUTPUT_TOPICS)
    for topic, (_, dx, dy, dyaw) in RECORDED_OFFSETS.items():  # the one offset epoch, nothing else
        assert diffs[topic] == pytest.approx(max(abs(dx), abs(dy), abs(dyaw)), abs=1e-9), topic
    assert metrics["rerun_vs_recorded_samples"] == dict.fromkeys(ev.NODE_OUTPUT_TOPICS, len(scenario.used))
    # the NaN joint_states is skipped as the node skips it; its IMU period then has no partner
    assert metrics["rerun_rejected"] == {"non_finite": 1, "unpaired": 1}


def test_rerun_soil_and_initial_pose(scenario) -> None:
    soil = load_soil("drift").scaled(0.1)
    got = ev.rerun(scenario.bag, soil=soil, initial_pose=(5.0, -2.0, 0.0))
    rover = load_rover()
    sc = SlipCorrectedOdometry(rover, soil, (5.0, -2.0, 0.0))
    expected = [sc.step(m) for m in scenario.used]
    for a, b in zip(got["odometry/slip_corrected"], expected, strict=True):
        assert max(abs(a.x - b.x), abs(a.y - b.y), abs(a.psi - b.psi)) <= 1e-12
    assert got["odometry/wheel_imu"][0].x == 5.0 and got["odometry/wheel_imu"][0].y == -2.0
    # a soil by name plus soil_error is the scaled soil
    by_name = ev.rerun(scenario.bag, soil="drift", soil_error=0.1, initial_pose=(5.0, -2.0, 0.0))
    assert by_name["odometry/slip_corrected"][-1].x == got["odometry/slip_corrected"][-1].x
    default = ev.rerun(scenario.bag)
    assert default["odometry/slip_corrected"][-1].x != got["odometry/slip_corrected"][-1].x - 5.0


def test_tum_files(scenario, evaluated) -> None:
    out, _ = evaluated
    n = len(scenario.measurements)
    expected = {
        "ground_truth_odom.tum": n, "odometry_other.tum": n,
        "odometry_slip_corrected.tum": n - 1, "odometry_wheel_imu.tum": n - 1,
        "rerun_odometry_slip_corrected.tum": n - 1, "rerun_odometry_wheel_imu.tum": n - 1,
    }
    assert {p.name for p in out.glob("*.tum")} == set(expected)
    for name, count in expected.items():
        rows = [line.split() for line in (out / name).read_text().splitlines()]
        assert len(rows) == count, name
        assert all(len(r) == 8 for r in rows), name
        table = np.array(rows, dtype=float)
        assert np.all(np.diff(table[:, 0]) > 0)
        np.testing.assert_allclose(np.linalg.norm(table[:, 4:8], axis=1), 1.0, atol=1e-12)
    truth = np.loadtxt(out / "ground_truth_odom.tum")
    np.testing.assert_allclose(truth[:, 0], [m.stamp for m in scenario.measurements], rtol=0, atol=1e-9)
    np.testing.assert_allclose(truth[:, 1], scenario.truth.x, rtol=0, atol=1e-12)


def test_figures_written(evaluated) -> None:
    out, _ = evaluated
    for name in ("trajectories.png", "errors.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_default_output_dir_and_summary(scenario, capsys) -> None:
    default = scenario.bag.parent / "run_eval"
    assert ev.default_output_dir(scenario.bag) == default.resolve()
    assert evaluate_cli.main([str(scenario.bag), "--no-figures"]) == 0
    printed = capsys.readouterr().out
    assert "odometry/slip_corrected" in printed and "RMSE" in printed and str(default.resolve()) in printed
    assert (default / "metrics.json").is_file()
    assert "rerun/odometry/slip_corrected" not in json.loads((default / "metrics.json").read_text())
    assert {p.name for p in scenario.bag.iterdir()} == {"metadata.yaml", "run_0.mcap"}  # bag untouched


@pytest.mark.parametrize("case", ["missing", "not_a_bag", "no_ground_truth", "unknown_soil", "bad_option", "bad_scenario"])
def test_bad_arguments_exit_2(case, scenario, tmp_path, capsys) -> None:
    out = ["--out", str(tmp_path / "o"), "--no-figures"]
    if case == "missing":
        argv = [str(tmp_path / "nope"), *out]
    elif case == "not_a_bag":
        (tmp_path / "empty").mkdir()
        argv = [str(tmp_path / "empty"), *out]
    elif case == "no_ground_truth":
        bag = tmp_path / "bag"
        with BagWriter(bag) as w:
            w.add_topic("odometry/wheel_imu", "nav_msgs/msg/Odometry")
            w.write("odometry/wheel_imu", 1, _odometry(0.0, 0.0, 0.0, 0.0))
        argv = [str(bag), *out]
    elif case == "unknown_soil":
        argv = [str(scenario.bag), "--rerun", "--soil", "no_such_soil", *out]
    elif case == "bad_option":
        argv = [str(scenario.bag), "--frobnicate"]
    else:
        argv = [str(scenario.bag), "--scenario", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]
    assert evaluate_cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    if case != "bad_option":
        assert err.startswith("evaluate: error:") and "\n" not in err, err
    assert not (tmp_path / "o").exists()


def test_node_parameters_from_params_file(tmp_path) -> None:
    p = tmp_path / "params.yaml"
    p.write_text("slip_estimator:\n  ros__parameters:\n    soil: cloddy\n    soil_error: 0.1\n    sensor_timeout_s: 3.0\n")
    params = ev.node_parameters(p)
    assert params["soil"] == "cloddy" and params["sensor_timeout_s"] == 3.0 and params["sample_period_s"] == 60.0
    soil = soil_from_parameters(params)
    assert soil == load_soil("cloddy").scaled(0.1)


def test_imports_no_rclpy() -> None:
    """The project rule: no rclpy outside the node modules (message packages are fine)."""
    code = ("import sys, rover_slip_loc.evaluation; bad = [m for m in sys.modules if m.split('.')[0] == 'rclpy' "
            "or m.startswith('rover_slip_loc.ros')]; print(bad); assert not bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
