"""The propagated output's cost (issue 19): ``MeasurementStream.propagated()`` plus the Odometry
message it becomes, against the stream's cost per input message, in one process.

    .venv/bin/python benchmarks/bench_propagation.py

Six 60 s periods at 50 Hz joint_states + 200 Hz imu/data (test/estimation/sensor_rate_messages.py,
seed 1 / 2); a propagated output on every joint_states message that closes no period.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test" / "estimation"))

from rover_slip_loc.estimation.measurement_stream import MeasurementStream  # noqa: E402
from rover_slip_loc.physics.config import load_rover, load_soil  # noqa: E402
from rover_slip_loc.ros.conversions import odometry_from_estimate  # noqa: E402
from sensor_rate_messages import Drive, messages  # noqa: E402


def main() -> int:
    msgs = messages(Drive.random(6, 60.0, seed=1), seed=2)
    stream = MeasurementStream(load_rover(), load_soil("drift"), (0.0, 0.0, 0.0))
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
    per_in, per_out = t_in / len(msgs), t_out / n_out
    print(f"input: {per_in * 1e6:.1f} us per message ({len(msgs)}); propagated estimate + Odometry: {per_out * 1e6:.1f} us "
          f"each ({n_out}), x{per_out / per_in:.2f} an input message; at 20 Hz {20 * 3600 * per_out:.1f} s of CPU per hour")
    return 0


if __name__ == "__main__":
    sys.exit(main())
