"""How far the published pose moves at a period close (issue 19): the simulator's sensor-rate
streams of the reference traverse (paper sensors, 50 Hz joint_states + 200 Hz imu/data, 2 ms
stamp jitter) through MeasurementStream; the last propagated estimate before each close
(``propagated()`` on joint_states at most every 50 ms of message time, as the node at
``publish_rate_hz: 20``) against the filter's estimate at the close; and the largest step
between any two consecutive published poses (closes, interim updates, propagation: the
rover's own motion in 50 ms, ~0.06 cm at 40 m/h, included).

    .venv/bin/python benchmarks/close_jumps.py [--hours 11] [--seed 1000] [--interim-rate HZ]

``--interim-rate``: the node's ``interim_update_rate_hz`` (default: its default; 0: the
estimate carried from the last close only). Prints the closes, the median and largest jump
[cm], the largest in sigmas of the propagated position covariance, the largest step between
consecutive outputs, and the filter's own correction of the previous pose at the closes (its
pose at k+1 against pose_k + Eq. 11 with its twist of k+1: what a published pose would jump by
at the close without interim updates). About 2 min of wall time per hour of traverse.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from rover_slip_loc.estimation.measurement_stream import MeasurementStream  # noqa: E402
from rover_slip_loc.estimation.parameters import DEFAULTS  # noqa: E402
from rover_slip_loc.physics.config import load_rover, load_soil  # noqa: E402
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement, time_from_seconds  # noqa: E402
from rover_sim.world.sensors import SensorStreamSampler, load_sensor_set  # noqa: E402
from rover_sim.world.traverse import TraverseConfig, run_traverse  # noqa: E402


def _step(before, after) -> tuple[float, float, float]:
    """(distance [m], stamp [s], distance in sigmas of ``before``'s position covariance) of a step
    between two consecutive published poses."""
    d = np.array([after.x - before.x, after.y - before.y])
    return float(np.hypot(*d)), after.stamp, math.sqrt(float(d @ np.linalg.solve(before.covariance[:2, :2], d)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=11.0)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--interim-rate", type=float, default=DEFAULTS["interim_update_rate_hz"])
    args = ap.parse_args(argv)
    rover = load_rover()
    trajectory = run_traverse(rover, TraverseConfig.load(None)).trajectory
    sampler = SensorStreamSampler(trajectory, load_sensor_set(), args.seed, rover.wheel_radius, rover.gravity, joint_rate_hz=50.0,
                                  imu_rate_hz=200.0, stamp_jitter_s=0.002, end=min(args.hours * 3600.0, float(trajectory.t[-1])))
    stream = MeasurementStream(rover, load_soil("drift"), (0.0, 0.0, 0.0), sensor_timeout_s=1.0,
                               interim_update_rate_hz=args.interim_rate)
    last, previous, published, slot = None, None, None, -math.inf
    jumps, corrections, steps = [], [], []
    for until in np.arange(60.0, sampler.end + 60.0, 60.0):
        streams = sampler.take(min(until, sampler.end))
        w, m = streams.wheels, streams.imu
        events = sorted([(float(s), 0, i) for i, s in enumerate(w.stamp)] + [(float(s), 1, i) for i, s in enumerate(m.stamp)])
        for s, kind, i in events:
            if kind == 0:
                x = w[i]
                msg = joint_state_from_measurement(SimpleNamespace(wheel_rates=x.velocities, steer=x.steer, wheel_torques=x.torques),
                                                   x.angles, time_from_seconds(s))
                step = stream.add_joint_state(msg)
            else:
                x = m[i]
                msg = imu_from_measurement(SimpleNamespace(yaw_rate=x.yaw_rate, specific_force=x.specific_force, heading=x.heading),
                                           time_from_seconds(s))
                step = stream.add_imu(msg)
            for close, _ in step.outputs:
                if last is not None and close.stamp - 60.0 < last.stamp < close.stamp:
                    d = np.array([close.x - last.x, close.y - last.y])
                    jumps.append((float(np.hypot(*d)), math.sqrt(float(d @ np.linalg.solve(last.covariance[:2, :2], d))), close.stamp))
                if previous is not None:
                    dt, p0, p1 = close.stamp - previous.stamp, previous.psi, close.psi
                    xm = previous.x + 0.5 * dt * (close.u * (math.cos(p0) + math.cos(p1)) - close.v * (math.sin(p0) + math.sin(p1)))
                    ym = previous.y + 0.5 * dt * (close.u * (math.sin(p0) + math.sin(p1)) + close.v * (math.cos(p0) + math.cos(p1)))
                    corrections.append(math.hypot(close.x - xm, close.y - ym))
                if published is not None:
                    steps.append(_step(published, close))
                previous, last, published, slot = close, None, close, math.floor(close.stamp * 20.0)
            if kind == 0 and not step.outputs and math.floor(s * 20.0) > slot:
                e = stream.propagated()
                if e is not None:
                    if published is not None:
                        steps.append(_step(published, e))
                    last, published, slot = e, e, math.floor(e.stamp * 20.0)
    if not jumps:
        print("no close with a propagated estimate before it")
        return 1
    size = np.array([j[0] for j in jumps])
    worst = max(jumps)
    largest_step = max(steps)
    largest_sigmas = max(st[2] for st in steps)
    print(f"seed {args.seed}, {args.hours:g} h at 50/200 Hz, interim updates at {args.interim_rate:g} Hz: {len(jumps)} closes; "
          f"jump median {np.median(size) * 100:.2f} cm, largest {worst[0] * 100:.2f} cm (at {worst[2]:.0f} s), largest in sigmas "
          f"{max(j[1] for j in jumps):.2f}; {len(steps)} steps between consecutive outputs: largest {largest_step[0] * 100:.2f} cm "
          f"(at {largest_step[1]:.2f} s), largest in sigmas {largest_sigmas:.2f}; the filter's own correction of the previous pose at the closes: median "
          f"{np.median(corrections) * 100:.1f} cm, largest {max(corrections) * 100:.1f} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
