"""Issue 19's acceptance run: the simulator at sensor rate, slip_estimator and bag_recorder as three
processes over DDS (their default parameters, as a user starts them), then the bag checked.

    .venv/bin/python tools/sensor_rate_acceptance.py [--epochs 60] [--joint-hz 50] [--imu-hz 200] [--out DIR]

Checks and prints, each with its number: every message the estimator received used, counted by
reason or pending (its last /diagnostics); the propagated odometry's rate in message time; the
jump at each close (within 3 sigma and 5 cm) and every step between consecutive odometry
messages (within 3 sigma); the bag's per-topic counts against what the simulator published (the IMU is best effort:
SensorDataQoS, as an IMU driver publishes, so the estimator and the recorder may each lose some:
printed, not hidden); ``evaluate --rerun`` against the node's own period outputs; a
``bag_player`` replay of the bag into a fresh estimator against the rerun. Exit 0 when all hold.
Its own ROS_DOMAIN_ID (from the pid), localhost discovery only.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's package, also where another is installed


def ros_env() -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", ROS_DOMAIN_ID=str(101 + os.getpid() % 100), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def start(module: str, params: dict, log: Path) -> subprocess.Popen:
    args = [sys.executable, "-m", module, "--ros-args"]
    for key, value in params.items():
        args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=log.open("w"), env=ros_env(), cwd=REPO)


def stop(process: subprocess.Popen, timeout_s: float = 30.0) -> int:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode


def check(name: str, ok: bool, detail: str, failures: list[str]) -> None:
    print(f"[{'ok' if ok else 'FAIL'}] {name}: {detail}")
    if not ok:
        failures.append(name)


def _moved(before, after) -> tuple[float, float]:
    """How far the pose moved from odometry message ``before`` to ``after``: (distance [m], in
    sigmas of ``before``'s position covariance)."""
    dx, dy = after.pose.pose.position.x - before.pose.pose.position.x, after.pose.pose.position.y - before.pose.pose.position.y
    c = before.pose.covariance
    det = c[0] * c[7] - c[1] * c[6]
    maha = (c[7] * dx * dx - 2 * c[1] * dx * dy + c[0] * dy * dy) / det
    return math.hypot(dx, dy), math.sqrt(maha)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--epochs", type=int, default=60, help="periods of 60 s of the reference traverse (60 = 1 h)")
    ap.add_argument("--joint-hz", type=float, default=50.0)
    ap.add_argument("--imu-hz", type=float, default=200.0)
    ap.add_argument("--real-time-factor", type=float, default=10.0,
                    help="the simulator's pacing: sim seconds per wall second (a best-effort IMU loses messages in a burst)")
    ap.add_argument("--replay-rate", type=float, default=10.0, help="bag_player's rate (sim seconds per wall second)")
    ap.add_argument("--out", type=Path, default=None, help="work directory (default: a temporary one)")
    args = ap.parse_args(argv)

    from rover_slip_loc import bags
    from rover_slip_loc.estimation.inputs import seconds_from_time
    from rover_slip_loc.evaluation.rerun import rerun

    out = args.out or Path(tempfile.mkdtemp(prefix="sensor_rate_"))
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    sim_params = {"seed": 1, "wait_for_subscribers": 2, "exit_at_end": True, "max_epochs": args.epochs + 1,
                  "joint_states_rate_hz": args.joint_hz, "imu_rate_hz": args.imu_hz, "stamp_jitter_s": 0.002,
                  "imu_qos": "best_effort", "real_time_factor": args.real_time_factor}
    t0 = time.monotonic()
    # The recorder first, so that it has subscribed to every topic (/clock too) before anything is published.
    recorder = start("rover_slip_loc.ros.bag_recorder", {"output": bag, "overwrite": True, "use_sim_time": True}, out / "recorder.log")
    estimator = start("rover_slip_loc.ros.slip_estimator", {"use_sim_time": True}, out / "estimator.log")
    time.sleep(5.0)
    simulator = start("rover_sim.apps.simulator_node", sim_params, out / "simulator.log")
    try:
        simulator.wait(timeout=3600 * 6)
        time.sleep(max(5.0, 0.05 * (time.monotonic() - t0)))  # the recorder drains what it has queued
    finally:
        codes = {"recorder": stop(recorder), "estimator": stop(estimator), "simulator": stop(simulator)}
    wall = time.monotonic() - t0
    print(f"pipeline: {args.epochs} periods at {args.joint_hz:g} Hz joint_states + {args.imu_hz:g} Hz imu/data in {wall:.0f} s wall; "
          f"exit codes {codes}; logs and bag in {out}")
    failures: list[str] = []
    check("exit codes", all(c == 0 for c in codes.values()), str(codes), failures)
    published_line = (out / "simulator.log").read_text().split("traverse published: ")[-1].split("\n")[0]
    published = dict((topic, int(n)) for n, topic in (item.strip().split(" ")[:2] for item in published_line.split("(")[1].split(";")[0].split(",")))
    counts = bags.message_counts(bag)
    for topic in ("joint_states", "ground_truth/odom", "/clock"):
        check(f"bag count {topic}", counts.get("/" + topic.lstrip("/"), 0) == published[topic],
              f"{counts.get('/' + topic.lstrip('/'), 0)} recorded of {published[topic]} published", failures)
    imu_recorded = counts.get("/imu/data", 0)
    check("bag count imu/data (best effort)", imu_recorded >= 0.99 * published["imu/data"],
          f"{imu_recorded} recorded of {published['imu/data']} published ({published['imu/data'] - imu_recorded} lost on the way)", failures)
    diagnostics = [{kv.key: kv.value for kv in m.status[0].values} for _, _, m in bags.read_messages(bag, ["/diagnostics"])
                   if m.status and "localization" in m.status[0].name]
    d = diagnostics[-1]
    received = int(d["joint_states_received"]) + int(d["imu_received"])
    accounted = int(d["samples_used"]) + int(d["rejected_total"]) + int(d["pending"])
    reasons = {k[len("rejected_"):]: v for k, v in d.items() if k.startswith("rejected_") and k != "rejected_total" and v != "0"}
    check("estimator accounting", accounted == received,
          f"received {d['joint_states_received']} joint_states + {d['imu_received']} imu/data; used {d['samples_used']}, "
          f"rejected {d['rejected_total']} {reasons}, pending {d['pending']}; periods {d['measurements_used']}, "
          f"held {d['gaps_held']}, refused {d['periods_refused']}", failures)
    odometry = [(seconds_from_time(m.header.stamp), m) for _, _, m in bags.read_messages(bag, ["/odometry/slip_corrected"])]
    stamps = [s for s, _ in odometry]
    periods = {s: m for s, m in odometry if abs(s / 60.0 - round(s / 60.0)) < 1e-9}
    moving = [s for s in stamps if s > 120.0]
    rate = (len(moving) - 1) / (moving[-1] - moving[0]) if len(moving) > 1 else 0.0
    check("odometry at control rate", rate >= 10.0, f"{len(stamps)} messages, {len(periods)} at period closes, "
          f"{rate:.1f} Hz of message time after the second period", failures)
    jumps = []
    for s_close, m in periods.items():
        before = [(s, o) for s, o in odometry if s_close - 60.0 < s < s_close]
        if before:
            s, o = before[-1]
            jumps.append((*_moved(o, m), s_close))
    if jumps:
        worst = max(jumps)
        check("jump at a close within 3 sigma and 5 cm", max(j[1] for j in jumps) <= 3.0 and worst[0] <= 0.05,
              f"largest jump {worst[0] * 100:.1f} cm at {worst[2]:.0f} s; largest in sigmas {max(j[1] for j in jumps):.2f}; "
              f"median {sorted(j[0] for j in jumps)[len(jumps) // 2] * 100:.1f} cm over {len(jumps)} closes", failures)
    ordered = sorted(odometry, key=lambda item: item[0])
    steps = [(*_moved(a, b), t) for (_, a), (t, b) in zip(ordered, ordered[1:])]
    if steps:
        step, sigmas, at = max(steps)
        check("every step between consecutive odometry messages within 3 sigma", max(st[1] for st in steps) <= 3.0,
              f"largest {step * 100:.2f} cm (at {at:.2f} s) over {len(steps)} steps, the rover's own motion included; "
              f"largest in sigmas {max(st[1] for st in steps):.2f}", failures)
    result = rerun(bag)
    slip = result["odometry/slip_corrected"]
    diff = max((max(abs(e.x - periods[e.stamp].pose.pose.position.x), abs(e.y - periods[e.stamp].pose.pose.position.y))
                for e in slip if e.stamp in periods), default=math.inf)
    check("evaluate --rerun equals the node's period outputs", len(slip) == len(periods) and diff <= 1e-9,
          f"{len(slip)} rerun periods, {len(periods)} recorded; max |diff| {diff:.3g} m", failures)
    # bag_player into a fresh estimator: its period outputs against the rerun
    replay = out / "replay"
    estimator2 = start("rover_slip_loc.ros.slip_estimator", {"use_sim_time": True}, out / "estimator2.log")
    recorder2 = start("rover_slip_loc.ros.bag_recorder", {"output": replay, "overwrite": True, "use_sim_time": True,
                                                          "topics": "['/odometry/slip_corrected','/diagnostics']"}, out / "recorder2.log")
    # At sensor rate the in-flight window (one answer per 60 s epoch) does not apply: paced by rate.
    player = start("rover_slip_loc.ros.bag_player", {"bag": bag, "topics": "['/joint_states','/imu/data']",
                                                     "wait_for_subscribers": 1, "rate": args.replay_rate, "max_in_flight": 0},
                   out / "player.log")
    try:
        player.wait(timeout=3600 * 6)
        time.sleep(5.0)
    finally:
        codes2 = {"recorder": stop(recorder2), "estimator": stop(estimator2), "player": stop(player)}
    replayed = {seconds_from_time(m.header.stamp): m for _, _, m in bags.read_messages(replay, ["/odometry/slip_corrected"])}
    diff2 = max((max(abs(e.x - replayed[e.stamp].pose.pose.position.x), abs(e.y - replayed[e.stamp].pose.pose.position.y))
                 for e in slip if e.stamp in replayed), default=math.inf)
    matched = sum(e.stamp in replayed for e in slip)
    check("bag_player replay equals evaluate --rerun", matched == len(slip) and diff2 <= 1e-9 and all(c == 0 for c in codes2.values()),
          f"{matched} of {len(slip)} periods; max |diff| {diff2:.3g} m; exit codes {codes2}", failures)
    print("all acceptance checks hold" if not failures else f"FAILED: {', '.join(failures)}")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
