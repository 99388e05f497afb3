"""Benchmark: one 6-wheel force-and-moment evaluation, fast vs adaptive-quadrature reference.

The fast path is ``ContactModel.solve`` (16 Gauss–Legendre nodes per contact segment, compiled
with numba in ``terramechanics_kernel``, safeguarded Newton solve of Eq. 2, no state between
calls); the reference is ``terramechanics_reference.reference_solve`` (``scipy.integrate.quad``
for every integral, ``brentq`` for theta0, one wheel at a time). Both see the same six wheels:
the static load m g / n_w (±20 %), different slips and sideslips. Goal: >= 100x faster at
<= 0.1 % difference.

Four ways of timing the fast path; each is timed in turns with the reference (``rounds`` =
reference repeats; per round one reference call and ``repeats / rounds`` fast calls, all with
``time.perf_counter``), and the medians over the rounds are reported, so that the other load on
a shared machine affects both sides alike:

* ``fresh model``: a new ContactModel per evaluation (construction included);
* ``solve``: one model, the same six wheels every call (the full solve of Eq. 2 every time:
  the model keeps no warm start);
* ``changing inputs``: one model, inputs changing by ~1e-4 between calls (as in a simulation);
* ``kernel only``: the compiled ``solve_wheels`` called directly, without the Python wrapper
  (input handling, ContactSolution), to show the wrapper's share.

A second table repeats ``solve`` for batches of 6, 60 and 600 wheels (random loads, slips and
sideslips around the same operating point). A third one times the first call in a fresh
process: with an empty numba cache (compilation) and again with the cache filled.

Run: ``.venv/bin/python benchmarks/bench_contact.py [--repeats 2000] [--reference-repeats 40]``.
Not a test: timings depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import numba
import numpy as np
import scipy

from rover_slip_loc.physics import terramechanics_kernel
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.terramechanics import ENTRY_ANGLE_MAX_ITER, ENTRY_ANGLE_RTOL, ContactModel, ContactOptions, ContactSolution
from rover_slip_loc.physics.terramechanics_reference import reference_solve

ROVER = load_rover()
LOADS = ROVER.static_wheel_load() * np.array([1.2, 1.2, 1.0, 1.0, 0.8, 0.8])  # N, wheels 1L..3R
SLIPS = np.array([0.05, 0.12, 0.2, 0.35, -0.1, 0.6])
SIDESLIPS = np.radians([2.0, -3.0, 0.5, -8.0, 12.0, -1.0])
WHICH = np.zeros(6, dtype=np.intp)  # every wheel on the one model


def interleaved_medians(functions: dict[str, Callable[[], object]], rounds: int, calls_per_round: dict[str, int]) -> dict[str, tuple[float, float]]:
    """(median, minimum) seconds per call of each function [s] over the rounds. The functions are timed in turns, round
    after round (``calls_per_round[name]`` calls timed together with ``time.perf_counter``, per
    round), so that a change in the machine's load affects all of them alike; 3 warm-up calls each."""
    for function in functions.values():
        for _ in range(3):
            function()
    samples: dict[str, list[float]] = {name: [] for name in functions}
    for _ in range(rounds):
        for name, function in functions.items():
            calls = calls_per_round[name]
            start = time.perf_counter()
            for _ in range(calls):
                function()
            samples[name].append((time.perf_counter() - start) / calls)
    return {name: (statistics.median(values), min(values)) for name, values in samples.items()}


def max_relative_difference(fast: ContactSolution, reference: ContactSolution, field: str) -> float:
    """max over wheels of |fast - reference| / |reference| for one field."""
    a, b = getattr(fast, field), getattr(reference, field)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def run(soil_name: str, options: ContactOptions, repeats: int, reference_repeats: int) -> list[str]:
    soil = load_soil(soil_name)

    def new_model() -> ContactModel:
        return ContactModel(soil, ROVER.wheel_radius, ROVER.wheel_width, ROVER.tyre_pressure, ROVER.gravity, options)

    def fresh() -> ContactSolution:
        return new_model().solve(LOADS, SLIPS, SIDESLIPS)

    model = new_model()

    def solve() -> ContactSolution:
        return model.solve(LOADS, SLIPS, SIDESLIPS)

    step = [0]

    def changing() -> ContactSolution:
        step[0] += 1
        wiggle = 1.0 + 1e-4 * math.sin(0.1 * step[0])
        return model.solve(LOADS * wiggle, SLIPS * wiggle, SIDESLIPS * wiggle)

    def kernel() -> np.ndarray:
        return terramechanics_kernel.solve_wheels(LOADS, SLIPS, SIDESLIPS, model._parameter_rows, WHICH, model._rule,
                                                  model._coarse_rule, ENTRY_ANGLE_RTOL, ENTRY_ANGLE_MAX_ITER)

    reference_model = new_model()

    def reference() -> ContactSolution:
        return reference_solve(reference_model, LOADS, SLIPS, SIDESLIPS)

    rounds = reference_repeats
    per_round = max(repeats // rounds, 1)
    methods = {"fresh model": fresh, "solve": solve, "changing inputs": changing, "kernel only": kernel}
    medians = interleaved_medians({**methods, "reference": reference}, rounds,
                                  {**{name: per_round for name in methods}, "reference": 1})
    t_reference, m_reference = medians["reference"]

    fast_solution, reference_solution = fresh(), reference()
    differences = {field: max_relative_difference(fast_solution, reference_solution, field) for field in ("theta0", "fx", "fy", "mz", "torque")}
    label = f"{soil_name}, {'rigid' if options.rigid else 'compliant'}, shear {options.shear_displacement}"
    lines = [f"| {label} | {name} | {1e6 * t:8.1f} | {1e6 * m:8.1f} | {t_reference / t:5.0f}x | {m_reference / m:5.0f}x |"
             for name, (t, m) in ((name, medians[name]) for name in methods)]
    lines.append(f"| {label} | reference | {1e6 * t_reference:8.1f} | {1e6 * m_reference:8.1f} | 1x | 1x |")
    difference_line = (
        f"| {label} | {differences['fx']:.1e} | {differences['fy']:.1e} | {differences['mz']:.1e} | {differences['torque']:.1e} | {differences['theta0']:.1e} |"
    )
    return lines + [difference_line]


def batch_row(size: int, repeats: int, reference_repeats: int) -> str:
    """Solve timing of ``size`` wheels on drift soil against the reference on the same wheels."""
    rng = np.random.default_rng(size)
    loads = ROVER.static_wheel_load() * rng.uniform(0.8, 1.2, size)
    slips = rng.uniform(-0.2, 0.6, size)
    sideslips = np.radians(rng.uniform(-12.0, 12.0, size))
    model = ContactModel(load_soil("drift"), ROVER.wheel_radius, ROVER.wheel_width, ROVER.tyre_pressure, ROVER.gravity)

    def solve() -> ContactSolution:
        return model.solve(loads, slips, sideslips)

    medians = interleaved_medians({"solve": solve, "reference": lambda: reference_solve(model, loads, slips, sideslips)},
                                  reference_repeats, {"solve": max(repeats // reference_repeats, 1), "reference": 1})
    t_solve, t_reference = medians["solve"][0], medians["reference"][0]
    difference = max(max_relative_difference(solve(), reference_solve(model, loads, slips, sideslips), field) for field in ("fx", "fy", "mz", "torque"))
    return (f"| {size} | {1e6 * t_solve:9.1f} | {1e6 * t_solve / size:7.2f} | {1e6 * t_reference / size:7.1f} | "
            f"{t_reference / t_solve:5.0f}x | {difference:.1e} |")


FIRST_CALL = """
import time
start = time.perf_counter()
import numpy as np
from rover_slip_loc.physics.config import load_rover, load_soil
from rover_slip_loc.physics.terramechanics import ContactModel
imported = time.perf_counter()
rover = load_rover()
model = ContactModel(load_soil("drift"), rover.wheel_radius, rover.wheel_width, rover.tyre_pressure, rover.gravity)
loads = np.full(6, rover.static_wheel_load())
ready = time.perf_counter()
model.solve(loads, 0.1, 0.01)
first = time.perf_counter()
later = []
for _ in range(200):
    begin = time.perf_counter()
    model.solve(loads, 0.1, 0.01)
    later.append(time.perf_counter() - begin)
print(imported - start, first - ready, sorted(later)[100])
"""


def first_call_rows() -> list[str]:
    """The first ``solve`` in a fresh process, with an empty numba cache (NUMBA_CACHE_DIR set to
    a new directory: compilation) and then with that cache filled (loading it); ``import`` is that
    of terramechanics (numba included), ``later solves`` the median of the next 200 calls."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for label in ("empty cache (compiles)", "cache filled (loads it)"):
            result = subprocess.run([sys.executable, "-c", FIRST_CALL], check=True, capture_output=True, text=True,
                                    env={**os.environ, "NUMBA_CACHE_DIR": cache})
            imported, first, later = (float(value) for value in result.stdout.split())
            rows.append(f"| {label} | {imported:.2f} | {first:.2f} | {1e6 * later:.1f} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000, help="repeats of each fast timing (default 2000)")
    parser.add_argument("--reference-repeats", type=int, default=40, help="repeats of the reference timing (default 40)")
    args = parser.parse_args(argv)

    cases = [("drift", ContactOptions()), ("drift", ContactOptions(shear_displacement="janosi")),
             ("drift", ContactOptions(rigid=True)), ("cloddy", ContactOptions())]
    timing_rows, difference_rows = [], []
    for soil_name, options in cases:
        *timings, difference = run(soil_name, options, args.repeats, args.reference_repeats)
        timing_rows += timings
        difference_rows.append(difference)

    print(f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}, numba {numba.__version__}")
    print(f"One evaluation = 6 wheels, loads {np.round(LOADS, 1).tolist()} N, slips {SLIPS.tolist()}, "
          f"sideslips {np.round(np.degrees(SIDESLIPS), 1).tolist()} deg; {args.repeats} fast and "
          f"{args.reference_repeats} reference calls per method, interleaved in {args.reference_repeats} rounds; medians.\n")
    print("| case | method | median [us] | min [us] | speed-up (medians) | speed-up (minima) |")
    print("|---|---|---:|---:|---:|---:|")
    print("\n".join(timing_rows))
    print("\nMax relative difference fast vs reference over the 6 wheels:\n")
    print("| case | Fx | Fy | Mz | T | theta0 |")
    print("|---|---:|---:|---:|---:|---:|")
    print("\n".join(difference_rows))
    print("\nBatches (drift, compliant, paper shear; solve; medians; max relative difference over Fx, Fy, Mz, T):\n")
    print("| wheels | fast [us] | fast per wheel [us] | reference per wheel [us] | speed-up | max rel. diff. |")
    print("|---:|---:|---:|---:|---:|---:|")
    for size, fast_repeats, reference_repeats in ((6, args.repeats, args.reference_repeats), (60, max(args.repeats // 10, 10), 10), (600, max(args.repeats // 50, 5), 5)):
        print(batch_row(size, fast_repeats, reference_repeats))
    print("\nFirst call in a fresh process (6 wheels, drift; one process per row):\n")
    print("| numba cache | import [s] | first solve [s] | later solves, median [us] |")
    print("|---|---:|---:|---:|")
    print("\n".join(first_call_rows()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
