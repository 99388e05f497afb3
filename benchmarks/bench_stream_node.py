"""Benchmark of issue 19: the slip_estimator's CPU per hour of 50 Hz + 200 Hz input, over DDS.

A ``slip_estimator`` process (``python -m rover_slip_loc.ros.slip_estimator --ros-args -p
sensor_timeout_s:=1.0``: at sensor rate the timeout must be a few message intervals, not the
60 s contract's 150 s) runs in this benchmark's own ``ROS_DOMAIN_ID`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. This process feeds it the streams of
``bench_streams.py`` (the reference traverse at 50 Hz ``joint_states`` + 200 Hz ``imu/data``,
1 ms stamp jitter, the ``paper`` sensor set, seed 1), built before they are sent, published in
stamp order and paced at ``--speedup`` times real time (each message once its stamp is due):
``joint_states`` reliable (as ros2_control's joint_state_broadcaster), ``imu/data`` best effort
(SensorDataQoS, as an IMU driver; the node's default ``imu_qos``). What the node received is
read from its ``/diagnostics`` (``joint_states_received``, ``imu_received``); its CPU time is
utime + stime of ``/proc/<pid>/stat`` (all its threads, DDS's included), in clock ticks (10 ms).

Baselines, measured in the same run:

* a *null subscriber*: a second process (this script, ``--null-subscriber``) with an rclpy node
  that subscribes to both topics with the node's QoS and does nothing with a message, spun as
  the node is spun (``SingleThreadedExecutor.spin_once`` in a loop), with a 1 s diagnostics
  timer as the node has. It takes the same messages at the same time, so "node / null" is what
  the estimator does on top of what any rclpy node pays to receive the input;
* the library: ``MeasurementStream`` in this process on the same measured messages (CPU time
  of this thread), after the run: "node / library" is what ROS adds to the estimator's work.

Phases, one after another: start-up (not measured) -> warm-up (``WARMUP_PERIODS`` periods of
input at ``WARMUP_SPEEDUP`` and the message that closes the last of them, the filters' first
real step; in a fresh process that step loads the compiled contact kernel, ~1 s of CPU, reported
as the first step's cost: the feeder waits for it, since input queued up behind it is drained
one message per topic per executor wait, ``joint_states`` get more than the 1 s timeout ahead
of ``imu/data`` and the IMU is timed out, which starts the failure described below) ->
idle (no input for as long as the measured input is planned to take, ``--minutes`` x 60 /
``--speedup`` s of wall time: timers, diagnostics, DDS) -> the measured input (``--minutes`` of
message time) until both subscribers have taken it. Reported per hour of input (message time):
the CPU over the measured input (gross), the same minus the idle rate times its wall time
(net: what the input costs), and the factor faster than real time (an hour of input over its
net CPU, on one core). At real time an hour costs the net CPU plus 3600 s times the idle rate.
The default pace is real time: a rover publishes at real time, so every message wakes the node
on its own, as here. Faster, the node can fall behind on a loaded machine, its input history
(``input_depth`` 2000) overflows, best-effort IMU messages are lost, and the losses (timeouts,
stale samples: each rejection a throttled warning and a /diagnostics) make it slower still; a
run that lost messages says ``LOST`` and shows the node's first warnings.

    .venv/bin/python benchmarks/bench_stream_node.py [--minutes 2] [--speedup 1] [-p NAME:=VALUE ...]

Hook for the third measurement of issue 19, "the propagated output's cost per message"
(odometry published at control rate between period closes, node parameter ``publish_rate_hz``,
not yet on this branch): :func:`propagated_output_cost`, also ``--propagated-output RATE_HZ``,
runs :func:`node_cpu` twice on the same input, ``-p publish_rate_hz:=RATE_HZ`` and ``:=0``, and
divides the extra net CPU by the extra output messages received on :data:`OUTPUT_TOPICS`.
"""
from __future__ import annotations

import argparse
import gc
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ["ROS_DOMAIN_ID"] = os.environ.get("BENCH_ROS_DOMAIN_ID", str(101 + os.getpid() % 100))  # not the tests' 1..100
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; would override the range

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's package (the venv's editable install may point at another worktree)

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import Executor, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

from rover_slip_loc.estimation.measurement_stream import MeasurementStream  # noqa: E402
from rover_slip_loc.estimation.parameters import DEFAULTS, SCHEMA, ros_scalar, validate  # noqa: E402
from rover_slip_loc.physics.config import load_rover  # noqa: E402
from bench_streams import (IMU, IMU_RATE_HZ, JOINT_RATE_HZ, SENSOR_TIMEOUT_S, WHEELS, sample_inputs, sensor_messages,  # noqa: E402
                           stamp_order)

NODE_MODULE = "rover_slip_loc.ros.slip_estimator"
NODE_NAME = "slip_estimator"
NULL_NAME = "bench_null_subscriber"
BASE_PARAMS: dict[str, Any] = {"sensor_timeout_s": SENSOR_TIMEOUT_S}
PERIOD_S = float(DEFAULTS["sample_period_s"])  # [s] the node's period (60 s)
WARMUP_PERIODS = 2  # periods of input before the measurement: the first's close initialises the filters, the second's is
# their first real step, which in a fresh process loads the compiled contact kernel (~1 s)
WARMUP_SPEEDUP = 2.0  # the warm-up's pace, times real time (whatever the measured pace: two periods in 60 s of wall time)
OUTPUT_TOPICS = ("odometry/slip_corrected", "odometry/wheel_imu")  # counted: the outputs per message of the hook
READY_TIMEOUT_S = 60.0  # [s] start-up of the processes on a loaded 2-core machine
SETTLE_S = 2.0  # [s] after discovery, before the first message (best-effort samples sent before a reader matched are lost)
QUIET_S = 3.0  # [s] counts unchanged this long (three diagnostics periods): a subscriber took what it will take
DRAIN_TIMEOUT_S = 120.0  # [s] at most, for the subscribers to take the input after the last message was sent
MAX_WARNINGS = 5  # of the node's WARN lines, reported
PUBLISH_TICK_S = 0.002  # [s] of wall time between pacing checks
DIAGNOSTICS_PERIOD_S = 1.0  # [s] the null subscriber's diagnostics timer (the node's period)
SPIN_TIMEOUT_S = 0.1  # [s] the null subscriber's spin_once timeout (rover_slip_loc.ros.run.run_node's)
DEPTH = int(DEFAULTS["input_depth"])
JOINT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE)
IMU_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)


def cpu_seconds(pid: int) -> float:
    """CPU time [s] (utime + stime, all threads) of process ``pid`` from ``/proc/<pid>/stat``."""
    with open(f"/proc/{pid}/stat") as f:
        stat = f.read()
    fields = stat[stat.rindex(")") + 2:].split()  # after the command name: field 3 (state) onwards
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def ros_args(params: Mapping[str, Any]) -> list[str]:
    """``--ros-args -p NAME:=VALUE ...`` of ``params`` (booleans as ROS writes them)."""
    args = ["--ros-args"]
    for name, value in params.items():
        args += ["-p", f"{name}:={str(value).lower() if isinstance(value, bool) else value}"]
    return args


def start_process(args: Sequence[str], log: Path) -> subprocess.Popen:
    """``python ARGS`` from this checkout in this process's DDS domain, its output to ``log`` (a
    pipe could fill up and stall it)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", BENCH_ROS_DOMAIN_ID=os.environ["ROS_DOMAIN_ID"],
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    with open(log, "w") as out:
        return subprocess.Popen([sys.executable, *args], cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, text=True)


def stop_process(process: subprocess.Popen) -> None:
    """SIGTERM (both processes end their spin on it), then SIGKILL after 20 s."""
    if process.poll() is None:
        process.terminate()
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


# -- the null subscriber (its own process) -----------------------------------------------------


class NullSubscriber(Node):
    """Subscribes ``joint_states`` and ``imu/data`` with the node's QoS, counts the messages and
    publishes the counts on /diagnostics every second, as the node does (status ``NULL_NAME``)."""

    def __init__(self, context: Context) -> None:
        super().__init__(NULL_NAME, context=context)
        self.counts = [0, 0]
        self.create_subscription(JointState, "joint_states", self._on_joint_state, JOINT_QOS)
        self.create_subscription(Imu, "imu/data", self._on_imu, IMU_SUB_QOS)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics()

    def _on_joint_state(self, _msg: JointState) -> None:
        self.counts[WHEELS] += 1

    def _on_imu(self, _msg: Imu) -> None:
        self.counts[IMU] += 1

    def _diagnostics(self) -> None:
        status = DiagnosticStatus(name=NULL_NAME, values=[KeyValue(key="joint_states_received", value=str(self.counts[WHEELS])),
                                                          KeyValue(key="imu_received", value=str(self.counts[IMU]))])
        self.diag_pub.publish(DiagnosticArray(status=[status]))


def make_executor(kind: str, context: Context) -> Executor:
    """``single``: rclpy's SingleThreadedExecutor (the node's); ``events``: rclpy.experimental's EventsExecutor."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_null_subscriber(executor_kind: str) -> int:
    """The null subscriber's process: spin until SIGTERM or SIGINT (exit code 0)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = NullSubscriber(context)
    executor = make_executor(executor_kind, context)
    executor.add_node(node)
    while not stop.is_set() and context.ok():
        executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return 0


# -- the feeder (this process) -----------------------------------------------------------------


class Feeder:
    """This process's node: publishes the inputs, keeps the latest /diagnostics values of each
    subscriber (by status name prefix) and counts the estimator's outputs on :data:`OUTPUT_TOPICS`."""

    def __init__(self, context: Context, subscribers: Sequence[str]) -> None:
        self.node = Node("bench_stream_feeder", context=context)
        self.joint_pub = self.node.create_publisher(JointState, "joint_states", JOINT_QOS)
        self.imu_pub = self.node.create_publisher(Imu, "imu/data", qos_profile_sensor_data)
        self.published = [0, 0]  # joint_states, imu/data
        self.subscribers = tuple(subscribers)
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.outputs = 0
        diag_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, diag_qos)
        out_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic in OUTPUT_TOPICS:
            self.node.create_subscription(Odometry, topic, self._on_output, out_qos)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            for name in self.subscribers:
                if status.name.startswith(name):
                    self.diagnostics[name] = {kv.key: kv.value for kv in status.values}

    def _on_output(self, _msg: Odometry) -> None:
        self.outputs += 1

    def received(self, name: str) -> tuple[int, int]:
        """``(joint_states_received, imu_received)`` of subscriber ``name``'s latest /diagnostics."""
        d = self.diagnostics.get(name, {})
        return int(d.get("joint_states_received", 0)), int(d.get("imu_received", 0))

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))

    def wait_ready(self, processes: Mapping[str, subprocess.Popen], logs: Mapping[str, Path]) -> None:
        """Until every subscriber's subscriptions match and its first /diagnostics arrived."""
        n = len(processes)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not (self.joint_pub.get_subscription_count() >= n and self.imu_pub.get_subscription_count() >= n
                   and all(name in self.diagnostics for name in processes)):
            for name, p in processes.items():
                if p.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"{name} did not come up (exit code {p.poll()}):\n{logs[name].read_text()[-3000:]}")
            self.executor.spin_once(timeout_sec=0.05)
        self.spin_for(SETTLE_S)

    def publish_paced(self, messages: Sequence[tuple[int, Any]], stamps: Sequence[float], speedup: float) -> float:
        """Publish ``messages`` in order, each once its stamp [s] is due at ``speedup`` times real
        time (from the first), spinning in between; returns the wall time [s] it took."""
        pubs = (self.joint_pub, self.imu_pub)
        start, s0, i, n = time.monotonic(), stamps[0], 0, len(messages)
        while i < n:
            due = s0 + (time.monotonic() - start) * speedup
            while i < n and stamps[i] <= due:
                topic, msg = messages[i]
                pubs[topic].publish(msg)
                self.published[topic] += 1
                i += 1
            self.executor.spin_once(timeout_sec=PUBLISH_TICK_S)
        return time.monotonic() - start

    def wait_taken(self) -> None:
        """Until every subscriber counts every message published, or its counts stayed unchanged
        for :data:`QUIET_S` (best-effort samples it lost never arrive)."""
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        last = {name: self.received(name) for name in self.subscribers}
        since = dict.fromkeys(self.subscribers, time.monotonic())
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            done = True
            for name in self.subscribers:
                now = self.received(name)
                if now != last[name]:
                    last[name], since[name] = now, time.monotonic()
                done = done and (list(now) == self.published or time.monotonic() - since[name] > QUIET_S)
            if done:
                return
        raise RuntimeError(f"the input was not taken within {DRAIN_TIMEOUT_S:g} s: {last} of {self.published}")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@dataclass(frozen=True)
class ProcessCpu:
    """One subscriber process over the measured input: messages it counted, CPU [s] over the
    input's wall time and over the idle phase."""

    received: tuple[int, int]
    cpu_s: float
    idle_cpu_s: float


@dataclass(frozen=True)
class NodeCpu:
    """One measurement of :func:`node_cpu`. Times in seconds; counts of the measured input only,
    except ``rejected_warmup`` and ``measurements_used`` (the node's total)."""

    params: dict[str, Any]
    speedup: float
    input_s: float  # message time of the measured input
    published: tuple[int, int]  # joint_states, imu/data
    node: ProcessCpu
    null: ProcessCpu | None
    library_cpu_s: float  # MeasurementStream in this process on the same measured messages (thread CPU)
    outputs: int  # messages received on OUTPUT_TOPICS
    rejected: int  # by the node, during the measured input
    rejected_warmup: int  # by the node, before it
    measurements_used: int
    warnings: tuple[str, ...]  # the node's first WARN log lines (of any phase)
    first_step_cpu_s: float  # the node's CPU around the message that closes the warm-up (the filters' first real step)
    send_wall_s: float  # wall time of publishing the measured input
    wall_s: float  # from the CPU readings before the measured input to those after it was taken
    idle_wall_s: float

    def net(self, p: ProcessCpu) -> float:
        """CPU [s] the measured input cost ``p``: gross minus its idle rate over the same wall time."""
        return p.cpu_s - p.idle_cpu_s / self.idle_wall_s * self.wall_s

    def per_hour(self, cpu_s: float) -> float:
        """``cpu_s`` [s] scaled to one hour of input (message time)."""
        return cpu_s * 3600.0 / self.input_s


def build_inputs(minutes: float) -> tuple[list[tuple[int, Any]], list[float]]:
    """The warm-up and ``minutes`` (whole periods) of messages, in publishing order, and their stamps [s]."""
    inputs = sample_inputs(WARMUP_PERIODS + int(round(minutes)))
    order = stamp_order(inputs.streams)
    messages = sensor_messages(inputs, order)
    gc.collect()
    gc.freeze()  # hundreds of thousands of live messages: out of the collector's scans
    return messages, [s for s, _, _ in order]


def closing_index(messages: Sequence[tuple[int, Any]], stamps: Sequence[float], end: float) -> int:
    """Index of the message that closes the period ending at ``end`` [s]: the first after which
    both topics have a message stamped beyond it (with no reorder window, R6 of ``periods``)."""
    firsts = [next(i for i, (s, (topic, _)) in enumerate(zip(stamps, messages)) if s > end and topic == t) for t in (WHEELS, IMU)]
    return max(firsts)


def library_cpu(messages: Sequence[tuple[int, Any]], n_warm: int, params: Mapping[str, Any]) -> float:
    """CPU [s] of this thread for ``MeasurementStream.add_*`` on ``messages[n_warm:]``, after the
    warm-up messages (untimed), the stream built from the node's ``-p`` values ``params`` as the
    node reads them (a parameter the library does not know, e.g. an output rate, is ignored)."""
    values = {name: ros_scalar(v) if isinstance(v, str) else v for name, v in params.items()}
    stream = MeasurementStream.from_parameters(validate(values)[0], load_rover())
    add = (stream.add_joint_state, stream.add_imu)
    for topic, msg in messages[:n_warm]:
        add[topic](msg)
    start = time.thread_time()
    for topic, msg in messages[n_warm:]:
        add[topic](msg)
    return time.thread_time() - start


def node_cpu(params: Mapping[str, Any], minutes: float, speedup: float, inputs: Any = None, *, null_subscriber: bool = True,
             null_executor: str = "single", logs_dir: Path | None = None) -> NodeCpu:
    """The ``slip_estimator`` process's CPU for ``minutes`` of 50 Hz + 200 Hz input published at
    ``speedup`` x real time, started with the ``-p`` values ``params`` (module docstring; e.g.
    ``{**BASE_PARAMS, "publish_rate_hz": 20.0}``), beside the null subscriber (``null_subscriber``;
    ``null_executor``: ``single`` or ``events``) and the library. ``inputs``: the
    :func:`build_inputs` of an earlier call with the same ``minutes`` (built once for several
    runs). ``logs_dir``: where the processes' output is kept (default: a temporary directory)."""
    messages, stamps = inputs if inputs is not None else build_inputs(minutes)
    n_warm = closing_index(messages, stamps, WARMUP_PERIODS * PERIOD_S) + 1  # with the message that closes the last period
    input_s = stamps[-1] - stamps[n_warm - 1]
    commands = {NODE_NAME: ["-m", NODE_MODULE, *ros_args(params)]}
    if null_subscriber:
        commands[NULL_NAME] = [str(Path(__file__).resolve()), "--null-subscriber", "--null-executor", null_executor]
    context = Context()
    rclpy.init(context=context)
    feeder = Feeder(context, list(commands))
    with tempfile.TemporaryDirectory() as tmp:
        out = logs_dir if logs_dir is not None else Path(tmp)
        logs = {name: out / f"{name}.log" for name in commands}
        processes: dict[str, subprocess.Popen] = {}
        try:
            for name, args in commands.items():
                processes[name] = start_process(args, logs[name])
            feeder.wait_ready(processes, logs)
            feeder.publish_paced(messages[:n_warm - 1], stamps[:n_warm - 1], WARMUP_SPEEDUP)
            feeder.wait_taken()
            first0 = cpu_seconds(processes[NODE_NAME].pid)
            feeder.publish_paced(messages[n_warm - 1:n_warm], stamps[n_warm - 1:n_warm], WARMUP_SPEEDUP)  # the first real step
            feeder.wait_taken()
            first_step = cpu_seconds(processes[NODE_NAME].pid) - first0
            idle_wall = input_s / speedup  # the measured input's planned wall time
            c0, t0 = {n: cpu_seconds(p.pid) for n, p in processes.items()}, time.monotonic()
            feeder.spin_for(idle_wall)
            c1, t1 = {n: cpu_seconds(p.pid) for n, p in processes.items()}, time.monotonic()
            before = {n: feeder.received(n) for n in processes}
            rejected0 = int(feeder.diagnostics[NODE_NAME].get("rejected_total", 0))
            outputs0, published0 = feeder.outputs, list(feeder.published)
            send_wall = feeder.publish_paced(messages[n_warm:], stamps[n_warm:], speedup)
            feeder.wait_taken()
            c2, t2 = {n: cpu_seconds(p.pid) for n, p in processes.items()}, time.monotonic()
            after, d = {n: feeder.received(n) for n in processes}, feeder.diagnostics[NODE_NAME]
            for name, p in processes.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited (code {p.returncode}):\n{logs[name].read_text()[-3000:]}")
        finally:
            for p in processes.values():
                stop_process(p)
            feeder.close()
            rclpy.try_shutdown(context=context)
        warnings = tuple(line for line in logs[NODE_NAME].read_text().splitlines() if "WARN" in line)[:MAX_WARNINGS]

    def cpu(name: str) -> ProcessCpu:
        received = tuple(a - b for a, b in zip(after[name], before[name], strict=True))
        return ProcessCpu(received, c2[name] - c1[name], c1[name] - c0[name])

    published = tuple(p - p0 for p, p0 in zip(feeder.published, published0, strict=True))
    rejected = int(d.get("rejected_total", -1)) - rejected0
    return NodeCpu(dict(params), speedup, input_s, published, cpu(NODE_NAME), cpu(NULL_NAME) if null_subscriber else None,
                   library_cpu(messages, n_warm, params), feeder.outputs - outputs0, rejected, rejected0,
                   int(d.get("measurements_used", -1)), warnings, first_step, send_wall, t2 - t1, t1 - t0)


def _taken(r: NodeCpu, p: ProcessCpu) -> str:
    if p.received == r.published:
        return "every message taken"
    return "LOST " + ", ".join(f"{a - b} {topic}" for a, b, topic in zip(r.published, p.received, ("joint_states", "imu/data")))


def _cpu_line(r: NodeCpu, p: ProcessCpu) -> str:
    net = r.net(p)
    return (f"CPU {p.cpu_s:.2f} s over {r.wall_s:.1f} s wall, idle {p.idle_cpu_s:.2f} s over {r.idle_wall_s:.1f} s; "
            f"per hour of input gross {r.per_hour(p.cpu_s):.1f} s, net {r.per_hour(net):.1f} s "
            f"({r.input_s / net:.1f}x faster than real time)")


def report(r: NodeCpu) -> None:
    """Print one :func:`node_cpu` result."""
    n = sum(r.published)
    print(f"slip_estimator {' '.join(ros_args(r.params)[1:])}: {r.input_s / 60.0:.1f} min of input, {r.published[WHEELS]} "
          f"joint_states + {r.published[IMU]} imu/data published at {r.speedup:g}x real time in {r.send_wall_s:.1f} s")
    print(f"  node: received {r.node.received[WHEELS]} + {r.node.received[IMU]} ({_taken(r, r.node)}); {r.outputs} outputs on "
          f"{', '.join(OUTPUT_TOPICS)}; rejected {r.rejected} (warm-up {r.rejected_warmup}), measurements_used {r.measurements_used}")
    print(f"  node: {_cpu_line(r, r.node)}  (goal >= 20x)")
    node_net = r.net(r.node)
    print(f"  node at real time: {r.per_hour(node_net) + 3600.0 * r.node.idle_cpu_s / r.idle_wall_s:.1f} s per hour (net + idle); "
          f"{1e6 * node_net / n:.0f} us net per message; the first real step (warm-up) {r.first_step_cpu_s:.2f} s")
    if r.null is not None:
        null_net = r.net(r.null)
        print(f"  null subscriber: received {r.null.received[WHEELS]} + {r.null.received[IMU]} ({_taken(r, r.null)}); "
              f"{_cpu_line(r, r.null)}; {1e6 * null_net / n:.0f} us net per message")
    print(f"  library (MeasurementStream, this thread): {r.library_cpu_s:.2f} s, per hour {r.per_hour(r.library_cpu_s):.1f} s "
          f"({r.input_s / r.library_cpu_s:.0f}x), {1e6 * r.library_cpu_s / n:.0f} us per message")
    for line in r.warnings:
        print(f"  node log: {line[:300]}")
    ratios = f"  node net / library {node_net / r.library_cpu_s:.1f}x"
    if r.null is not None:
        ratios += f"; node net / null subscriber net {node_net / r.net(r.null):.2f}x"
    print(ratios)


def propagated_output_cost(publish_rate_hz: float, minutes: float, speedup: float, params: Mapping[str, Any] = BASE_PARAMS) -> float:
    """HOOK, issue 19's third measurement: the propagated output's cost per message [s of CPU].

    The node run twice on the same input, ``-p publish_rate_hz:=publish_rate_hz`` and
    ``-p publish_rate_hz:=0`` (the period outputs only); the extra net CPU divided by the extra
    messages received on :data:`OUTPUT_TOPICS` (adapt that tuple if the propagated odometry goes
    elsewhere). Run it at real time (``speedup`` 1, the default): a rate timer on the node's clock
    (wall time, no /clock is published) then publishes as often per second of input as on the
    rover. Raises SystemExit while the node has no ``publish_rate_hz`` parameter."""
    if "publish_rate_hz" not in {spec.name for spec in SCHEMA}:
        raise SystemExit("publish_rate_hz is not a slip_estimator parameter on this branch: the propagated output's cost "
                         "is measured once it is (rover_slip_loc/estimation/parameters.py SCHEMA)")
    inputs = build_inputs(minutes)
    off = node_cpu({**params, "publish_rate_hz": 0.0}, minutes, speedup, inputs, null_subscriber=False)
    on = node_cpu({**params, "publish_rate_hz": float(publish_rate_hz)}, minutes, speedup, inputs, null_subscriber=False)
    for r in (off, on):
        report(r)
    extra = on.outputs - off.outputs
    cost = (on.net(on.node) - off.net(off.node)) / extra if extra > 0 else float("nan")
    print(f"propagated output at {publish_rate_hz:g} Hz: {extra} more output messages, "
          f"{on.net(on.node) - off.net(off.node):+.2f} s net CPU: {cost * 1e6:.0f} us per message")
    return cost


def parse_param(text: str) -> tuple[str, str]:
    """``NAME:=VALUE`` as ``(NAME, VALUE)`` (the value as written; the node reads it as ROS does)."""
    name, sep, value = text.partition(":=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME:=VALUE")
    return name, value


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=2.0, help="minutes of measured input (whole periods; default 2)")
    parser.add_argument("--speedup", type=float, default=1.0, help="publishing pace, times real time (default 1)")
    parser.add_argument("-p", dest="params", type=parse_param, action="append", default=[],
                        help="another node parameter, NAME:=VALUE (repeatable)")
    parser.add_argument("--logs", type=Path, help="keep the processes' output in this directory")
    parser.add_argument("--null-executor", choices=("single", "events"), default="single",
                        help="the null subscriber's executor (default single, the node's)")
    parser.add_argument("--propagated-output", type=float, metavar="RATE_HZ",
                        help="the hook: publish_rate_hz:=RATE_HZ against :=0 (needs the parameter)")
    parser.add_argument("--null-subscriber", action="store_true", help=argparse.SUPPRESS)  # the baseline's own process
    args = parser.parse_args()
    if args.null_subscriber:
        return run_null_subscriber(args.null_executor)
    params = {**BASE_PARAMS, **dict(args.params)}
    print(f"ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}, ROS_AUTOMATIC_DISCOVERY_RANGE LOCALHOST; "
          f"{JOINT_RATE_HZ:g} Hz joint_states + {IMU_RATE_HZ:g} Hz imu/data")
    if args.propagated_output is not None:
        propagated_output_cost(args.propagated_output, args.minutes, args.speedup, params)
        return 0
    if args.logs is not None:
        args.logs.mkdir(parents=True, exist_ok=True)
    report(node_cpu(params, args.minutes, args.speedup, null_executor=args.null_executor, logs_dir=args.logs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
