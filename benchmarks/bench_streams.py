"""Benchmark of issue 19's period integration: the cost of one sensor-rate input message.

The reference traverse's first ``--periods`` 60 s periods are sampled at sensor rate
(:func:`rover_sim.world.sensors.sample_sensor_streams`: ``joint_states`` at 50 Hz and ``imu/data`` at
200 Hz, each with its own random phase and a 1 ms Gaussian stamp jitter, the ``paper`` sensor
set, seed 1) and fed in stamp order, as the simulator node publishes them, to

* ``PeriodIntegrator.add_wheels`` / ``add_imu`` with the already parsed samples, the arguments
  ``MeasurementStream`` hands it (numpy arrays, floats);
* ``MeasurementStream.add_joint_state`` / ``add_imu`` with real ``sensor_msgs`` ``JointState`` and
  ``Imu`` messages built as the simulator node builds them (parsing, plausibility checks,
  integration, and the two filters' steps at each of the periods closed, all included);
* the parsing alone: the stream's message functions (``inputs.wheel_sample_from_joint_state``,
  ``inputs.imu_inputs_from_imu``) on the same messages (the stream's largest part);
* the baseline: a bare dispatch loop, the same loop calling a method that does nothing with
  the same pre-built arguments. It is the least any Python handler of the message pays, so
  "integrator / bare" is the integration's own work in units of this interpreter's speed on
  this machine at that moment (a loaded core slows both alike); the stream's cost is reported
  as a ratio to the integrator's (what the message layer adds to the integration).

All four run interleaved, period by period (the order rotating), each on fresh instances in
each of ``--repeats`` repetitions: every one sees the same load. Reported per message: the
median over the repetitions (and the range). Beside them, not interleaved: the 60 s contract's
cost per message (the whole reference traverse, one JointState and one Imu per period, through
a ``PeriodIntegrator``: what the integrator did before issue 19, where every message closes a
period) and two small per-message steps of the stream (its plausibility checks, its read of the
integrator's counts).

The messages are built before the timing and then frozen out of the garbage collector
(``gc.freeze``): 300,000 live messages would otherwise make every full collection during the
timed loops scan them, which a node holding a handful of messages never does.

    .venv/bin/python benchmarks/bench_streams.py [--periods 20] [--repeats 3]
"""
from __future__ import annotations

import argparse
import gc
import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's package (the venv's editable install may point at another worktree)

from rover_slip_loc.estimation.inputs import contract_wheel_angles, imu_inputs_from_imu, wheel_sample_from_joint_state  # noqa: E402
from rover_slip_loc.estimation.limits import InputLimits  # noqa: E402
from rover_slip_loc.estimation.measurement_stream import MeasurementStream  # noqa: E402
from rover_slip_loc.estimation.parameters import DEFAULTS  # noqa: E402
from rover_slip_loc.estimation.periods import PeriodIntegrator, PeriodResult  # noqa: E402
from rover_slip_loc.physics.config import Rover, load_rover  # noqa: E402
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement, time_from_seconds  # noqa: E402
from rover_sim.apps.simulator_node import imu_covariances  # noqa: E402
from rover_sim.world.runner import Trajectory  # noqa: E402
from rover_sim.world.sensors import SensorNoise, SensorStreams, load_sensor_set, sample_measurements, sample_sensor_streams  # noqa: E402
from rover_sim.world.traverse import run_traverse  # noqa: E402

JOINT_RATE_HZ = 50.0
IMU_RATE_HZ = 200.0
STAMP_JITTER_S = 1e-3  # [s] sigma of each stamp's Gaussian jitter (docs/pipeline.md's example uses 2 ms)
SENSOR_SET = "paper"
SEED = 1
SENSOR_TIMEOUT_S = 1.0  # [s] a few message intervals (50 of the IMU's, 50 of the wheels'), as the node is run at sensor rate
GOAL_US = 20.0  # [us] per message through the integrator (issue 19)
WHEELS, IMU = 0, 1  # the topic index of a call or message

Call = tuple[int, tuple]  # (topic index, the add_* arguments)
Message = tuple[int, Any]  # (topic index, a JointState or an Imu)


@dataclass(frozen=True)
class Inputs:
    """The sampled traverse: the rover, the sensor set, the truth and its sensor-rate streams."""

    rover: Rover
    noise: SensorNoise
    trajectory: Trajectory
    streams: SensorStreams


def sample_inputs(periods: int, seed: int = SEED) -> Inputs:
    """The reference traverse's first ``periods`` 60 s periods at 50 Hz + 200 Hz (module docstring)."""
    rover = load_rover()
    trajectory = run_traverse(rover).trajectory
    noise = load_sensor_set(SENSOR_SET)
    end = float(trajectory.t[0]) + periods * float(trajectory.t[1] - trajectory.t[0])
    streams = sample_sensor_streams(trajectory, noise, seed, rover.wheel_radius, rover.gravity, joint_rate_hz=JOINT_RATE_HZ,
                                    imu_rate_hz=IMU_RATE_HZ, stamp_jitter_s=STAMP_JITTER_S, end=end)
    return Inputs(rover, noise, trajectory, streams)


def stamp_order(streams: SensorStreams) -> list[tuple[float, int, int]]:
    """``(stamp [s], topic index, sample index)`` of every sample, by stamp, then joint_states
    first: the simulator node's publishing order."""
    order = [(float(s), WHEELS, i) for i, s in enumerate(streams.wheels.stamp)]
    order += [(float(s), IMU, i) for i, s in enumerate(streams.imu.stamp)]
    order.sort()
    return order


def integrator_calls(streams: SensorStreams, order: Sequence[tuple[float, int, int]]) -> list[Call]:
    """The ``PeriodIntegrator.add_wheels`` / ``add_imu`` arguments of every sample, as
    ``MeasurementStream`` passes them (numpy arrays of the parsed values, floats, None)."""
    w, m = streams.wheels, streams.imu
    calls: list[Call] = []
    for stamp, topic, i in order:
        if topic == WHEELS:
            calls.append((WHEELS, (stamp, w.angle[i].copy(), w.velocity[i].copy(), w.steer[i].copy(),
                                   None if w.torque is None else w.torque[i].copy())))
        else:
            h = float(m.heading[i])
            calls.append((IMU, (stamp, float(m.yaw_rate[i]), m.specific_force[i].copy(), None if math.isnan(h) else h)))
    return calls


def sensor_messages(inputs: Inputs, order: Sequence[tuple[float, int, int]], frame_id: str = "base_link") -> list[Message]:
    """The ``JointState`` and ``Imu`` message of every sample, built as the simulator node's
    sensor-rate publisher builds them (``rover_sim.apps.simulator_node``: same conversions, same
    IMU covariances for the rate)."""
    w, m = inputs.streams.wheels, inputs.streams.imu
    cov = imu_covariances(inputs.noise, inputs.rover.gravity, imu_rate_hz=IMU_RATE_HZ,
                          period_s=float(inputs.trajectory.t[1] - inputs.trajectory.t[0]))
    out: list[Message] = []
    for stamp, topic, i in order:
        t = time_from_seconds(stamp)
        if topic == WHEELS:
            s = w[i]
            js = joint_state_from_measurement(SimpleNamespace(wheel_rates=s.velocities, steer=s.steer, wheel_torques=s.torques),
                                              s.angles, t)
            js.header.frame_id = frame_id
            out.append((WHEELS, js))
        else:
            s = m[i]
            fake = SimpleNamespace(yaw_rate=s.yaw_rate, specific_force=s.specific_force, heading=s.heading)
            out.append((IMU, imu_from_measurement(fake, t, frame_id, **cov)))
    return out


def by_period(items: Sequence[Any], order: Sequence[tuple[float, int, int]], period_s: float) -> list[list[Any]]:
    """``items`` (one per entry of ``order``) cut into the periods ``((k-1) T, k T]`` their stamps lie in."""
    chunks: list[list[Any]] = []
    current = None
    for item, (stamp, _, _) in zip(items, order, strict=True):
        k = math.ceil(stamp / period_s)
        if k != current:
            chunks.append([])
            current = k
        chunks[-1].append(item)
    return chunks


def node_parameters() -> dict[str, Any]:
    """The node's defaults with the sensor-rate timeout (what the node benchmark starts it with)."""
    return {**DEFAULTS, "sensor_timeout_s": SENSOR_TIMEOUT_S}


def new_integrator(params: dict[str, Any]) -> PeriodIntegrator:
    """A PeriodIntegrator set up as ``MeasurementStream.from_parameters(params)`` sets up its own."""
    period = float(params["sample_period_s"])
    return PeriodIntegrator(period, sensor_timeout_s=float(params["sensor_timeout_s"]),
                            reorder_window_s=float(params["reorder_window_s"]),
                            max_gap_s=float(params["max_bridged_gap_periods"]) * period)


class BareSink:
    """The baseline's target: ``add_wheels`` / ``add_imu`` with PeriodIntegrator's signatures that do nothing."""

    _empty = PeriodResult()

    def add_wheels(self, stamp: float, positions: Any, velocities: Any, steer: Any, torques: Any = None) -> PeriodResult:
        return self._empty

    def add_imu(self, stamp: float, yaw_rate: float, specific_force: Any, heading: float | None = None) -> PeriodResult:
        return self._empty


def timed_calls(targets: tuple[Callable[..., Any], Callable[..., Any]], chunk: Sequence[Call]) -> float:
    """Wall time [s] of ``targets[topic](*args)`` for every call of ``chunk``."""
    start = time.perf_counter()
    for topic, args in chunk:
        targets[topic](*args)
    return time.perf_counter() - start


def timed_messages(targets: tuple[Callable[[Any], Any], Callable[[Any], Any]], chunk: Sequence[Message]) -> float:
    """Wall time [s] of ``targets[topic](msg)`` for every message of ``chunk``."""
    start = time.perf_counter()
    for topic, msg in chunk:
        targets[topic](msg)
    return time.perf_counter() - start


@dataclass
class Repetition:
    """One interleaved repetition: wall time [s] of each consumer over all messages, and the
    consumers that keep counts."""

    bare_s: float
    integrator_s: float
    parse_s: float
    stream_s: float
    integrator: PeriodIntegrator
    stream: MeasurementStream


PARSERS = (wheel_sample_from_joint_state, imu_inputs_from_imu)
"""What ``MeasurementStream`` parses each topic's message with (the ``parse only`` consumer)."""


def interleaved(calls: list[list[Call]], messages: list[list[Message]], rover: Rover, params: dict[str, Any]) -> Repetition:
    """One repetition: fresh consumers fed period by period, their order rotating per period.
    Consumers: the bare loop, the integrator (parsed samples), the parsing alone (the stream's
    message functions on the messages), the stream (the messages)."""
    sink, integrator = BareSink(), new_integrator(params)
    stream = MeasurementStream.from_parameters(params, rover)
    runs: list[Callable[[int], float]] = [
        lambda k: timed_calls((sink.add_wheels, sink.add_imu), calls[k]),
        lambda k: timed_calls((integrator.add_wheels, integrator.add_imu), calls[k]),
        lambda k: timed_messages(PARSERS, messages[k]),
        lambda k: timed_messages((stream.add_joint_state, stream.add_imu), messages[k]),
    ]
    totals = [0.0] * len(runs)
    for k in range(len(calls)):
        for j in range(len(runs)):
            which = (j + k) % len(runs)
            totals[which] += runs[which](k)
    return Repetition(*totals, integrator, stream)


def contract_cost_us(inputs: Inputs, params: dict[str, Any], repeats: int = 15) -> tuple[float, int]:
    """Median [us] per message of the 60 s contract (one JointState and one Imu per period, both
    stamped k T, the whole traverse) through a fresh PeriodIntegrator, and the message count.
    The contract's timeout: the node's default (it must exceed the 60 s message interval)."""
    ms = sample_measurements(inputs.trajectory, inputs.noise, SEED, inputs.rover.wheel_radius, inputs.rover.gravity)
    angles = contract_wheel_angles(ms)
    calls: list[Call] = []
    for m, a in zip(ms, angles, strict=True):
        calls.append((WHEELS, (m.stamp, a, m.wheel_rates, m.steer, m.wheel_torques)))
        calls.append((IMU, (m.stamp, m.yaw_rate, m.specific_force, m.heading)))
    contract = {**params, "sensor_timeout_s": DEFAULTS["sensor_timeout_s"]}
    times = []
    for _ in range(repeats):
        pi = new_integrator(contract)
        times.append(timed_calls((pi.add_wheels, pi.add_imu), calls))
    return 1e6 * statistics.median(times) / len(calls), len(calls)


def per_call_us(function: Callable[[Any], Any], items: Sequence[Any]) -> float:
    """Wall time [us] per item of ``function(item)`` over ``items`` (one pass)."""
    start = time.perf_counter()
    for item in items:
        function(item)
    return 1e6 * (time.perf_counter() - start) / max(1, len(items))


def small_steps(messages: Sequence[Message], integrator: PeriodIntegrator) -> dict[str, float]:
    """[us] per call of two small steps a stream message takes besides parsing and integration,
    on the same messages (one pass each, not interleaved): the per-message plausibility checks
    (``InputLimits``) and one read of ``PeriodIntegrator.counts`` (which
    ``MeasurementStream._integrated`` does after every message)."""
    limits = InputLimits.load()
    wheel_samples = [wheel_sample_from_joint_state(m) for topic, m in messages if topic == WHEELS]
    imu_samples = [imu_inputs_from_imu(m) for topic, m in messages if topic == IMU]
    return {
        "check a JointState (InputLimits.steer_fault)": per_call_us(lambda s: limits.steer_fault(s[3]), wheel_samples),
        "check an Imu (InputLimits.imu_fault)": per_call_us(lambda s: limits.imu_fault(s[1], s[3]), imu_samples),
        "PeriodIntegrator.counts (read once per message)": per_call_us(lambda _: integrator.counts, range(len(messages))),
    }


def spread(values: Sequence[float]) -> str:
    return f"{statistics.median(values):.2f} (range {min(values):.2f}-{max(values):.2f})"


def report(reps: Sequence[Repetition], n: int, contract_us: float, steps: dict[str, float]) -> None:
    """Print the repetitions' per-message costs over ``n`` messages, their ratios and the rest."""
    bare = [1e6 * r.bare_s / n for r in reps]
    integ = [1e6 * r.integrator_s / n for r in reps]
    parse = [1e6 * r.parse_s / n for r in reps]
    stream = [1e6 * r.stream_s / n for r in reps]
    last = reps[-1]
    counts, stream_counts = last.integrator.counts, last.stream.counts
    rejected = {k: v for k, v in last.stream.rejected.items() if v}
    print(f"accounting (last repetition): integrator used {counts['used']}, "
          f"pending {sum(last.integrator.pending.values())}, other {sum(v for k, v in counts.items() if k != 'used')}; "
          f"stream measurements_used {stream_counts['measurements_used']}, samples_used {stream_counts['samples_used']}, "
          f"pending {last.stream.pending}, rejected {rejected or 0}")
    print(f"per message, median of {len(reps)} interleaved repetitions [us]:")
    print(f"  bare dispatch loop (baseline)              {spread(bare)}")
    print(f"  PeriodIntegrator.add_wheels/add_imu        {spread(integ)}  (goal <= {GOAL_US:g} us)")
    print(f"  MeasurementStream.add_joint_state/add_imu  {spread(stream)}")
    print(f"  of which parsing alone (inputs.*)          {spread(parse)}")
    ratio_i = [i / b for i, b in zip(integ, bare, strict=True)]
    ratio_s = [s / i for s, i in zip(stream, integ, strict=True)]
    share = [p / s for p, s in zip(parse, stream, strict=True)]
    print(f"  integrator / bare loop: {spread(ratio_i)}x;  stream / integrator: {spread(ratio_s)}x;  "
          f"parsing / stream: {spread(share)}")
    print(f"60 s contract through PeriodIntegrator: {contract_us:.2f} us per message (the whole traverse, every pair closes a "
          f"period; median of 15); a sensor-rate message costs {statistics.median(integ) / contract_us:.2f}x a contract message")
    per_hour = statistics.median(stream) * 1e-6 * (JOINT_RATE_HZ + IMU_RATE_HZ) * 3600.0
    print(f"stream wall time per hour of {JOINT_RATE_HZ:g} + {IMU_RATE_HZ:g} Hz input (library only, this process): {per_hour:.1f} s "
          f"({3600.0 / per_hour:.0f}x faster than real time)")
    print("two small steps of a stream message (same messages, one pass each, not interleaved) [us per call]:")
    for what, us in steps.items():
        print(f"  {what:<52} {us:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=20, help="60 s periods of input (default 20)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repetitions (default 3)")
    args = parser.parse_args()
    params = node_parameters()
    t0 = time.perf_counter()
    inputs = sample_inputs(args.periods)
    order = stamp_order(inputs.streams)
    period = float(params["sample_period_s"])
    calls = by_period(integrator_calls(inputs.streams, order), order, period)
    messages = by_period(sensor_messages(inputs, order), order, period)
    gc.collect()
    gc.freeze()
    n_wheels, n_imu = len(inputs.streams.wheels), len(inputs.streams.imu)
    print(f"input: {args.periods} periods of {period:g} s, {n_wheels} joint_states ({JOINT_RATE_HZ:g} Hz) + {n_imu} imu/data "
          f"({IMU_RATE_HZ:g} Hz) = {len(order)} messages, stamp jitter {STAMP_JITTER_S * 1e3:g} ms, sensor set {SENSOR_SET}, "
          f"seed {SEED} (prepared in {time.perf_counter() - t0:.1f} s)")
    reps = [interleaved(calls, messages, inputs.rover, params) for _ in range(args.repeats)]
    contract_us, _ = contract_cost_us(inputs, params)
    steps = small_steps([m for chunk in messages for m in chunk], reps[-1].integrator)
    report(reps, len(order), contract_us, steps)


if __name__ == "__main__":
    main()
