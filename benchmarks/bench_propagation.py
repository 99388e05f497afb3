"""The propagated output's cost (issue 19): ``MeasurementStream.propagated()`` plus the Odometry
message it becomes, against the stream's cost per input message, in one process.

    .venv/bin/python benchmarks/bench_propagation.py

Six 60 s periods at 50 Hz joint_states + 200 Hz imu/data (test/estimation/sensor_rate_messages.py,
seed 1 / 2); a propagated output on every joint_states message that closes no period, once
without interim updates and once at the default ``interim_update_rate_hz`` (their cost: once per
second of message time whatever the output rate, reported per hour of input).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test" / "estimation"))

from rover_slip_loc.estimation.measurement_stream import MeasurementStream  # noqa: E402
from rover_slip_loc.estimation.parameters import DEFAULTS  # noqa: E402
from rover_slip_loc.physics.config import load_rover, load_soil  # noqa: E402
from rover_slip_loc.ros.conversions import odometry_from_estimate  # noqa: E402
from sensor_rate_messages import Drive, messages  # noqa: E402


def run(interim_update_rate_hz: float) -> tuple[float, float, int, float, float]:
    """(seconds per input message, seconds per output, outputs, output seconds in all, message time [s])."""
    msgs = messages(Drive.random(6, 60.0, seed=1), seed=2)
    stream = MeasurementStream(load_rover(), load_soil("drift"), (0.0, 0.0, 0.0), interim_update_rate_hz=interim_update_rate_hz)
    t_in = t_out = 0.0
    n_out = 0
    for topic, msg in msgs:
        t = time.perf_counter()
        step = stream.add_joint_state(msg) if topic == "js" else stream.add_imu(msg)
        t_in += time.perf_counter() - t
        if topic == "js" and not step.outputs:
            t = time.perf_counter()
            estimate = stream.propagated()
            if estimate is not None:
                odometry_from_estimate(estimate, None, "odom", "base_link")
                t_out += time.perf_counter() - t
                n_out += 1
    span = msgs[-1][1].header.stamp.sec - msgs[0][1].header.stamp.sec
    return t_in / len(msgs), t_out / n_out, n_out, t_out, float(span)


def main() -> int:
    default = DEFAULTS["interim_update_rate_hz"]
    without = run(0.0)
    per_in, per_out, n_out, total, span = run(default)
    print(f"input: {per_in * 1e6:.1f} us per message; propagated estimate + Odometry without interim updates: "
          f"{without[1] * 1e6:.1f} us each ({without[2]}), x{without[1] / without[0]:.2f} an input message; at 20 Hz "
          f"{20 * 3600 * without[1]:.1f} s of CPU per hour")
    extra = (total - without[3]) / span * 3600.0
    print(f"with interim updates at {default:g} Hz: {per_out * 1e6:.1f} us per output on every joint_states message "
          f"({n_out}); the interim updates' own cost {extra:.1f} s of CPU per hour of input "
          f"({(total - without[3]) / (span * default) * 1e3:.2f} ms each)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
