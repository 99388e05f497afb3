"""Benchmark of the traversability study (issue 3): wall time of `reproduce`, the real-time factor
of one 3 h slope run, and that run's accuracy against tighter, independent integrations.

Not a test: it reports honest numbers, whatever they are, against the goals

* ``reproduce --out DIR`` (the whole paper set, paper vehicle model) and
  ``reproduce --vehicle-model per_wheel --out DIR2`` each in at most 60 s on the 2-core machine;
* one 3 h slope run at least 10,000x faster than real time (simulated s per wall s);
* its final position within 0.1 % of the distance travelled of a reference integration.

References (same zero-order-hold wheel rates Omega_k as the run, recorded per 60 s period, PD
law off, so that only the integration differs):

* ``stiff``: the full dynamics of Eqs. 10–11 with u, v, r as states, Radau (``integrate_stiff``)
  at ``--stiff-rtol`` — independent of the quasi-static reduction and of Heun's rule;
* ``fine``: the same quasi-static reduction with ``--substeps`` Heun substeps per period
  (isolates the time-discretisation error of the run's single substep).

Run:  .venv/bin/python benchmarks/bench_reproduce.py [--scenario slope_20_drift] [--markdown FILE]
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rover_slip_loc.physics.config import load_rover
from rover_sim.studies.traversability import final_position_difference, replay_quasi_static, replay_stiff, run_drive
from rover_sim.world.scenarios import DriveScenario, load_scenario

GOAL_REPRODUCE_S = 60.0
GOAL_REAL_TIME_FACTOR = 10_000.0
GOAL_ERROR_PERCENT = 0.1


def time_reproduce(*options: str) -> float:
    """Wall time of a fresh ``reproduce --out DIR`` process (imports, pool, runs, figures) [s]."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "rover_sim.studies.reproduce", *options, "--out", out], check=True,
                       stdout=subprocess.DEVNULL, env={**os.environ, "MPLBACKEND": "Agg"})
        return time.perf_counter() - start


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="slope_20_drift", help="the 3 h slope run to time (default slope_20_drift)")
    parser.add_argument("--repeats", type=int, default=3, help="timed repetitions of the run; the best counts")
    parser.add_argument("--substeps", type=int, default=16, help="Heun substeps of the fine reference")
    parser.add_argument("--stiff-rtol", type=float, default=1e-8, help="rtol of the stiff reference")
    parser.add_argument("--skip-stiff", action="store_true", help="skip the (slow) stiff reference")
    parser.add_argument("--skip-reproduce", action="store_true", help="skip timing the whole `reproduce`")
    parser.add_argument("--vehicle-model", choices=("paper", "per_wheel"), default="paper", help="vehicle model of the timed slope run")
    parser.add_argument("--hours", type=float, default=None, help="shorten the timed slope run (default: the scenario's duration)")
    parser.add_argument("--markdown", type=Path, help="also write the report to this file")
    args = parser.parse_args(argv)

    rover = load_rover()
    scenario = load_scenario(args.scenario, {"vehicle_model": args.vehicle_model, **({} if args.hours is None else {"duration_h": args.hours})})
    if not isinstance(scenario, DriveScenario):
        parser.error(f"--scenario {args.scenario}: must be a drive scenario")
    lines = [
        "# Benchmark: traversability study (`reproduce`)",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_reproduce.py {' '.join(argv if argv is not None else sys.argv[1:])}`".rstrip() + "  ",
        f"Machine: {cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"date {time.strftime('%Y-%m-%d %H:%M')}.",
        "",
        "| quantity | value | goal |",
        "|---|---|---|",
    ]

    def row(name: str, value: str, goal: str = "") -> None:
        lines.append(f"| {name} | {value} | {goal} |")
        print(f"{name}: {value}  {goal}", flush=True)

    if not args.skip_reproduce:
        for options in ((), ("--vehicle-model", "per_wheel")):
            wall = time_reproduce(*options)
            row(f"`reproduce {' '.join((*options, '--out DIR'))}` (all 8 runs, 2 workers, figures) wall time", f"{wall:.1f} s",
                f"<= {GOAL_REPRODUCE_S:g} s: {'met' if wall <= GOAL_REPRODUCE_S else 'NOT met'}")

    walls = []
    run = None
    for _ in range(max(args.repeats, 1)):
        run = run_drive(scenario, rover)
        walls.append(run.wall_time)
    assert run is not None
    best = min(walls)
    factor = scenario.duration / best
    traj = run.trajectory
    distance = traj.distance
    row(f"`{scenario.name}` ({scenario.vehicle_model} model, {scenario.duration_h:g} h, {len(traj.t) - 1} periods of {scenario.control_period:g} s) wall time",
        f"best {best:.3f} s of {', '.join(f'{w:.3f}' for w in walls)}")
    row("real-time factor (simulated s per wall s)", f"{factor:,.0f}x",
        f">= {GOAL_REAL_TIME_FACTOR:,.0f}x: {'met' if factor >= GOAL_REAL_TIME_FACTOR else 'NOT met'}")
    row("distance travelled", f"{distance:.2f} m")

    start = time.perf_counter()
    fine = replay_quasi_static(run, rover, substeps=args.substeps)
    fine_wall = time.perf_counter() - start
    fine_error = final_position_difference(traj.x[-1], traj.y[-1], fine.x[-1], fine.y[-1], distance)
    row(f"final position vs quasi-static, {args.substeps} Heun substeps ({fine_wall:.1f} s)",
        f"{fine_error:.4f} % of distance", f"<= {GOAL_ERROR_PERCENT:g} %: {'met' if fine_error <= GOAL_ERROR_PERCENT else 'NOT met'}")

    if not args.skip_stiff:
        start = time.perf_counter()
        stiff = replay_stiff(run, rover, rtol=args.stiff_rtol)
        stiff_wall = time.perf_counter() - start
        stiff_error = final_position_difference(traj.x[-1], traj.y[-1], stiff[-1, 0], stiff[-1, 1], distance)
        fine_vs_stiff = final_position_difference(fine.x[-1], fine.y[-1], stiff[-1, 0], stiff[-1, 1], distance)
        row(f"final position vs full stiff dynamics, Radau rtol {args.stiff_rtol:g} ({stiff_wall:.1f} s)",
            f"{stiff_error:.4f} % of distance", f"<= {GOAL_ERROR_PERCENT:g} %: {'met' if stiff_error <= GOAL_ERROR_PERCENT else 'NOT met'}")
        row("(fine quasi-static vs stiff: the references' own disagreement)", f"{fine_vs_stiff:.4f} % of distance")

    lines += [
        "",
        "References use the run's own zero-order-hold wheel rates (one Omega per 60 s period, as",
        "recorded), PD law off: *stiff* integrates u, v, r as states (Eqs. 10–11, `integrate_stiff`,",
        "Radau, starting at u0 = v_c, v0 = r0 = 0); *fine* is the quasi-static reduction with more",
        "Heun substeps. See `benchmarks/bench_reproduce.py`.",
    ]
    if args.markdown:
        args.markdown.write_text("\n".join(lines) + "\n")
        print(f"wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
