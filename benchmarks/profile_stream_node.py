"""Where the slip_estimator process's CPU per message goes (one-off profile, beside bench_stream_node.py).

The node runs as in ``bench_stream_node.py`` (its own process, this benchmark's ``ROS_DOMAIN_ID``,
``-p sensor_timeout_s:=1.0``), but started through this script (``--node``), which wraps its
input callbacks, the stream calls in them and the odometry conversion with a timer of the main
thread's CPU (``time.thread_time``; about half a microsecond per call is the timer's) and
writes, when the node exits, calls, seconds and microseconds per call of each, beside the main
thread's CPU and the cyclic garbage collector's (``gc.callbacks``). This process feeds it the
warm-up of ``bench_stream_node.py`` and then ``--minutes`` of input at real time; the totals
include the warm-up. ``--perf FILE``: also ``perf record -g`` of the node process over the
measured input, and its CPU by thread and by shared object (``perf report``).

    .venv/bin/python benchmarks/profile_stream_node.py [--minutes 1] [--perf /tmp/node.perf]
"""
from __future__ import annotations

import argparse
import gc
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench_stream_node as bench  # noqa: E402 - sets the benchmark's ROS environment first

TIMED_NODE = ("_on_imu", "_on_joint_state", "_publish_propagated", "_publish_diagnostics")
TIMED_STREAM = ("add_imu", "add_joint_state", "propagated")


def run_node(report: Path, ros_args: list[str]) -> int:
    """The node's process: ``slip_estimator.main`` with the timers; the report into ``report``."""
    from rover_slip_loc.estimation.measurement_stream import MeasurementStream
    from rover_slip_loc.ros import slip_estimator

    totals: dict[str, list[float]] = {}

    def timed(name, function):
        def wrapper(*args, **kwargs):
            start = time.thread_time()
            try:
                return function(*args, **kwargs)
            finally:
                total = totals.setdefault(name, [0, 0.0])
                total[0] += 1
                total[1] += time.thread_time() - start
        return wrapper

    for name in TIMED_NODE:
        setattr(slip_estimator.SlipEstimatorNode, name, timed(name, getattr(slip_estimator.SlipEstimatorNode, name)))
    for name in TIMED_STREAM:
        setattr(MeasurementStream, name, timed(f"MeasurementStream.{name}", getattr(MeasurementStream, name)))
    slip_estimator.odometry_from_estimate = timed("odometry_from_estimate", slip_estimator.odometry_from_estimate)
    collections, gc_start = [0, 0.0], [0.0]

    def on_gc(phase, _info):
        if phase == "start":
            gc_start[0] = time.thread_time()
        else:
            collections[0] += 1
            collections[1] += time.thread_time() - gc_start[0]

    gc.callbacks.append(on_gc)
    start = time.thread_time()
    status = slip_estimator.main(["slip_estimator", *ros_args])
    lines = [f"main thread CPU {time.thread_time() - start:.2f} s; garbage collector {collections[0]} collections, "
             f"{collections[1]:.3f} s"]
    lines += [f"{name:<40} {n:>7} calls {s:8.3f} s {1e6 * s / n:8.1f} us per call" for name, (n, s) in totals.items()]
    report.write_text("\n".join(lines) + "\n")
    return status


def perf_report(data: Path, key: str) -> str:
    done = subprocess.run(["perf", "report", "-i", str(data), "--stdio", "--sort", key, "--no-children", "-g", "none"],
                          capture_output=True, text=True)
    return "\n".join(line for line in done.stdout.splitlines() if line.strip() and not line.startswith("#"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=1.0, help="minutes of measured input (whole periods; default 1)")
    parser.add_argument("--perf", type=Path, help="also perf record the node over the measured input into this file")
    parser.add_argument("--node", type=Path, help=argparse.SUPPRESS)  # the node's own process: its report file
    args, rest = parser.parse_known_args()
    if args.node is not None:
        return run_node(args.node, rest)
    import rclpy
    from rclpy.context import Context

    messages, stamps = bench.build_inputs(args.minutes)
    n_warm = bench.closing_index(messages, stamps, bench.WARMUP_PERIODS * bench.PERIOD_S) + 1
    context = Context()
    rclpy.init(context=context)
    feeder = bench.Feeder(context, [bench.NODE_NAME])
    with tempfile.TemporaryDirectory() as tmp:
        report, log = Path(tmp) / "report.txt", Path(tmp) / "node.log"
        node = bench.start_process([str(Path(__file__).resolve()), "--node", str(report), *bench.ros_args(bench.BASE_PARAMS)], log)
        perf = None
        try:
            feeder.wait_ready({bench.NODE_NAME: node}, {bench.NODE_NAME: log})
            feeder.publish_paced(messages[:n_warm], stamps[:n_warm], bench.WARMUP_SPEEDUP)
            feeder.wait_taken()
            if args.perf is not None:
                perf = subprocess.Popen(["perf", "record", "-F", "997", "-g", "-p", str(node.pid), "-o", str(args.perf)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
                time.sleep(1.0)
            cpu0, before = bench.cpu_seconds(node.pid), sum(feeder.received(bench.NODE_NAME))
            feeder.publish_paced(messages[n_warm:], stamps[n_warm:], 1.0)
            feeder.wait_taken()
            cpu, taken = bench.cpu_seconds(node.pid) - cpu0, sum(feeder.received(bench.NODE_NAME)) - before
            if perf is not None:
                perf.send_signal(2)
                perf.wait(timeout=60)
        finally:
            bench.stop_process(node)
            feeder.close()
            rclpy.try_shutdown(context=context)
        print(f"node process: {cpu:.2f} s of CPU for {taken} of {len(messages) - n_warm} messages of the measured input "
              f"({1e6 * cpu / max(taken, 1):.0f} us per message, the timers' cost included); {n_warm + taken} messages in all")
        print(report.read_text() if report.exists() else f"no report: the node's log:\n{log.read_text()[-3000:]}", end="")
    if args.perf is not None:
        print(perf_report(args.perf, "comm"))
        print(perf_report(args.perf, "dso")[:3000])
    return 0


if __name__ == "__main__":
    sys.exit(main())
