"""`demo`: the whole pipeline in one process — simulator → slip_estimator → bag_recorder — on
the reference traverse, then the offline evaluation of the recorded bag.

The three nodes share one executor. The simulator is stepped one 60 s epoch at a time, and
the next epoch is published only when the estimator has answered the last one and the
recorder holds every message of it: nothing is lost and the run is as fast as the machine.
On a real ROS install, ``launch/demo.launch.py`` starts the same three executables.

    demo [--out bags/demo] [--seed 1] [--soil-error 0.1] [--max-epochs N]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from rover_slip_loc.errors import BagWriteError
from rover_slip_loc.evaluation import evaluate
from rover_sim.apps.evaluate_cli import load_scene
from rover_slip_loc.ros.bag_recorder import BagRecorderNode
from rover_slip_loc.ros.slip_estimator import SLIP_ODOM_TOPIC, SlipEstimatorNode
from rover_sim.apps.simulator_node import SimulatorNode

EPOCH_TIMEOUT_S = 10.0  # wall time an epoch may take through the pipeline before we give up
EXPECTED_PER_EPOCH = ("joint_states", "imu/data", "ground_truth/odom", SLIP_ODOM_TOPIC, "odometry/wheel_imu", "wheel_slip", "/clock")


def _spin_until(executor: SingleThreadedExecutor, condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def run_pipeline(out: Path, *, seed: int = 1, soil_error: float = 0.1, max_epochs: int = 0, context: Context | None = None) -> dict[str, float]:
    """Simulate, estimate and record into the bag ``out``; returns the wall time of each stage [s]."""
    stages: dict[str, float] = {}
    started = time.perf_counter()
    simulator = SimulatorNode(autostart=False, context=context, parameter_overrides=[
        Parameter("seed", value=seed), Parameter("max_epochs", value=max_epochs)])
    stages["simulate ground truth"] = time.perf_counter() - started
    estimator = SlipEstimatorNode(context=context, parameter_overrides=[
        Parameter("soil_error", value=soil_error), Parameter("use_sim_time", value=True)])
    if out.exists():
        shutil.rmtree(out)
    recorder_node = BagRecorderNode(context=context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("overwrite", value=True),
        Parameter("use_sim_time", value=True)])  # log times in simulation time, as launch/demo.launch.py records
    recorder = recorder_node.recorder
    executor = SingleThreadedExecutor(context=context)
    for node in (simulator, estimator, recorder_node):
        executor.add_node(node)
    try:
        started = time.perf_counter()
        ready = _spin_until(executor, lambda: not recorder.waiting_topics and simulator.joint_pub.get_subscription_count() >= 2
                            and simulator.imu_pub.get_subscription_count() >= 2, EPOCH_TIMEOUT_S)
        if not ready:
            raise RuntimeError(f"the recorder did not find every topic: still waiting for {sorted(recorder.waiting_topics)}")
        for k in range(simulator.epochs):
            simulator.publish_next()
            # Every topic of the epoch recorded (the estimator answers each measurement).
            done = _spin_until(executor, lambda: all(recorder.message_counts.get(_abs(t), 0) > k for t in EXPECTED_PER_EPOCH), EPOCH_TIMEOUT_S)
            if not done:
                missing = [t for t in EXPECTED_PER_EPOCH if recorder.message_counts.get(_abs(t), 0) <= k]
                raise RuntimeError(f"epoch {k}: nothing on {missing} within {EPOCH_TIMEOUT_S:g} s")
        _spin_until(executor, lambda: False, 0.1)  # let the last diagnostics in
        stages["estimate and record"] = time.perf_counter() - started
    finally:
        executor.shutdown()
        for node in (recorder_node, estimator, simulator):
            node.destroy_node()  # the recorder closes the bag
    return stages


def _abs(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description="Simulate the reference traverse, estimate, record bags/demo and evaluate it.")
    parser.add_argument("--out", type=Path, default=Path("bags/demo"), help="bag directory (default bags/demo; replaced if it exists)")
    parser.add_argument("--seed", type=int, default=1, help="sensor noise seed (default 1)")
    parser.add_argument("--soil-error", type=float, default=0.1, help="mis-modelling of the estimator's soil (default 0.1, METHOD §7)")
    parser.add_argument("--max-epochs", type=int, default=0, help="stop after this many 60 s epochs (default 0: the whole traverse)")
    args = parser.parse_args(argv)
    if not -0.9 < args.soil_error < 0.9:
        parser.error(f"--soil-error {args.soil_error}: allowed range is (-0.9, 0.9)")
    if args.max_epochs < 0 or args.seed < 0:
        parser.error("--max-epochs and --seed must be >= 0")
    total = time.perf_counter()
    context = Context()
    rclpy.init(context=context)
    try:
        stages = run_pipeline(args.out, seed=args.seed, soil_error=args.soil_error, max_epochs=args.max_epochs, context=context)
    except BagWriteError as exc:  # disk full while recording: one line (the bag is recoverable)
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown(context=context)
    started = time.perf_counter()
    report_dir = args.out.parent / f"{args.out.name}_eval"
    metrics = evaluate(args.out, report_dir, do_rerun=True, soil_error=args.soil_error, scene_loader=load_scene)
    stages["evaluate"] = time.perf_counter() - started
    print(f"\nBag: {args.out}   report and figures: {report_dir}")
    print(f"{'method':<30} {'final error [m]':>16} {'RMSE [m]':>10} {'% of distance':>14}")
    for topic, label in (("odometry/wheel_imu", "dead reckoning (WO + IMU)"), ("odometry/slip_corrected", "model-based slip correction")):
        m = metrics[topic]
        print(f"{label:<30} {m['final_error_m']:>16.2f} {m['rmse_m']:>10.2f} {m['error_pct_of_distance']:>14.2f}")
    gt = metrics["ground_truth"]
    print(f"ground truth: {gt['distance_m']:.1f} m in {gt['duration_h']:.2f} h")
    print("stage times: " + ", ".join(f"{name} {seconds:.1f} s" for name, seconds in stages.items())
          + f"; total {time.perf_counter() - total:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
