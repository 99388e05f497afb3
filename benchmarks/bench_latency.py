"""Benchmark: the slip_estimator's latency per measurement, as a separate process over DDS.

A ``slip_estimator`` process (default parameters) is fed the reference traverse one epoch at a
time by this process's simulator node (``joint_states``, then ``imu/data``); the latency of an
epoch is the wall time from publishing its ``imu/data`` (the message that completes the pair)
to receiving the estimator's ``odometry/slip_corrected`` for it. One epoch is in flight at a
time, so this is the latency, not a queue. Baseline in the same process: the library alone
(``MeasurementStream.add_*`` on the same messages, no middleware).

    .venv/bin/python benchmarks/bench_latency.py
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from rover_slip_loc.estimation.measurement_stream import MeasurementStream  # noqa: E402
from rover_slip_loc.estimation.parameters import DEFAULTS  # noqa: E402
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement, time_from_seconds  # noqa: E402
from rover_sim.apps.simulator_node import SimulatorNode  # noqa: E402


def spin_until(executor, condition, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError("timed out")
        executor.spin_once(timeout_sec=0.001)


def quantiles(values: list[float]) -> str:
    q = statistics.quantiles(values, n=10)
    return f"median {1e3 * statistics.median(values):.2f} ms, p10 {1e3 * q[0]:.2f} ms, p90 {1e3 * q[-1]:.2f} ms"


def main() -> None:
    rclpy.init()
    estimator = subprocess.Popen([sys.executable, "-m", "rover_slip_loc.ros.slip_estimator"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sim = SimulatorNode(autostart=False)
    got: list[float] = []
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sim.create_subscription(Odometry, "odometry/slip_corrected", lambda _m: got.append(time.perf_counter()), qos)
    executor = SingleThreadedExecutor()
    executor.add_node(sim)
    try:
        spin_until(executor, lambda: sim.joint_pub.get_subscription_count() > 0 and sim.imu_pub.get_subscription_count() > 0
                   and sim.count_publishers("odometry/slip_corrected") > 0)
        latencies = []
        for k, m in enumerate(sim.measurements):
            stamp = time_from_seconds(m.stamp)
            sim.joint_pub.publish(joint_state_from_measurement(m, sim.wheel_angles[k], stamp))
            imu = imu_from_measurement(m, stamp, sim.base_frame, **sim._imu_cov)
            sent = time.perf_counter()
            sim.imu_pub.publish(imu)
            spin_until(executor, lambda: len(got) > k)
            latencies.append(got[k] - sent)
        n = len(latencies)
    finally:
        estimator.terminate()
        estimator.wait(timeout=20)
        executor.shutdown()
        sim.destroy_node()
        rclpy.try_shutdown()

    from rover_slip_loc.physics.config import load_rover

    stream = MeasurementStream.from_parameters(DEFAULTS, load_rover())
    library = []
    for k, m in enumerate(sim.measurements):
        stamp = time_from_seconds(m.stamp)
        js, imu = joint_state_from_measurement(m, sim.wheel_angles[k], stamp), imu_from_measurement(m, stamp, "base_link", **sim._imu_cov)
        stream.add_joint_state(js)
        start = time.perf_counter()
        stream.add_imu(imu)
        library.append(time.perf_counter() - start)
    print(f"slip_estimator process, {n} epochs of the reference traverse, imu/data published -> odometry received:")
    print(f"  {quantiles(latencies)}")
    print(f"library only (MeasurementStream.add_imu completing the pair, same process): {quantiles(library)}; "
          f"node / library (medians) = {statistics.median(latencies) / statistics.median(library):.1f}x")


if __name__ == "__main__":
    main()
