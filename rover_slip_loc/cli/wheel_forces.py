"""`wheel_forces`: the wheel–soil contact solution (paper Eqs. 1–9) against slip and sideslip.

For one soil and one wheel load, every combination of the given slips and sideslips (their
cartesian product, slips outermost) is solved with :class:`ContactModel` and printed as an
aligned table, or with ``--json`` as a JSON list of objects with the keys ``slip``,
``sideslip_deg``, ``theta0_rad``, ``theta1_rad``, ``sinkage_m``, ``fx_n``, ``fy_n``, ``mz_nm``,
``torque_nm`` (the drive torque about the axle, positive driving forwards).

    wheel_forces --soil drift --load 191.7 --slip 0 0.05 0.1 0.2 0.5 --sideslip-deg 0 5 --json

Also runnable as ``python -m rover_slip_loc.cli.wheel_forces``. Bad arguments exit with status 2
and a one-line message naming what is allowed.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections.abc import Sequence

import numpy as np

from rover_slip_loc.physics.config import load_rover, load_soils
from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.terramechanics import SHEAR_DISPLACEMENTS, ContactModel, ContactOptions

DEFAULT_SLIPS = (0.0, 0.05, 0.1, 0.2, 0.5, 0.9)
DEFAULT_SIDESLIPS_DEG = (0.0, 5.0)
JSON_KEYS = ("slip", "sideslip_deg", "theta0_rad", "theta1_rad", "sinkage_m", "fx_n", "fy_n", "mz_nm", "torque_nm")

# Table columns: (header with unit, JSON key, format of a value).
COLUMNS = (
    ("slip [-]", "slip", "{:.4f}"),
    ("sideslip [deg]", "sideslip_deg", "{:.2f}"),
    ("theta0 [rad]", "theta0_rad", "{:.5f}"),
    ("theta1 [rad]", "theta1_rad", "{:.5f}"),
    ("sinkage [m]", "sinkage_m", "{:.6f}"),
    ("Fx [N]", "fx_n", "{:.3f}"),
    ("Fy [N]", "fy_n", "{:.3f}"),
    ("Mz [N m]", "mz_nm", "{:.4f}"),
    ("T [N m]", "torque_nm", "{:.4f}"),
)


def one_line(message: str) -> str:
    """``message`` with every run of whitespace (newlines included) collapsed to one space."""
    return " ".join(str(message).split())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wheel_forces",
        description="Wheel-soil contact solution (paper Eqs. 1-9) against slip and sideslip, for one soil and load.",
    )
    parser.add_argument("--soil", default="drift", help="soil name in the soils file (default: drift)")
    parser.add_argument("--soils-file", metavar="PATH", default=None, help="soils YAML file (default: the package's config/soils.yaml)")
    parser.add_argument("--load", type=float, default=None, metavar="N",
                        help="vertical wheel load W [N], >= 0 (default: the rover's static load m g / n_w)")
    parser.add_argument("--slip", type=float, nargs="+", default=list(DEFAULT_SLIPS), metavar="S",
                        help=f"longitudinal slips in [-1, 1] (default: {' '.join(map(str, DEFAULT_SLIPS))})")
    parser.add_argument("--sideslip-deg", type=float, nargs="+", default=list(DEFAULT_SIDESLIPS_DEG), metavar="DEG",
                        help=f"sideslip angles in (-90, 90) deg (default: {' '.join(map(str, DEFAULT_SIDESLIPS_DEG))})")
    parser.add_argument("--rigid", action="store_true", help="rigid wheel: no tyre flattening (ContactOptions.rigid)")
    parser.add_argument("--shear-displacement", choices=SHEAR_DISPLACEMENTS, default="paper",
                        help="shear displacement of Eq. 4: the paper's R s (theta0 - theta), or the full Janosi form (default: paper)")
    parser.add_argument("--json", action="store_true", help="print a JSON list of objects instead of a table")
    return parser


def validate(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """parser.error (exit status 2) on the first out-of-range argument; NaN is out of every range."""
    if args.load is not None and not (0.0 <= args.load < math.inf):
        parser.error(f"argument --load: {args.load:g} N is not allowed; the load must be a finite number >= 0 N")
    for slip in args.slip:
        if not -1.0 <= slip <= 1.0:
            parser.error(f"argument --slip: {slip:g} is outside the allowed range [-1, 1]")
    for sideslip in args.sideslip_deg:
        if not -90.0 < sideslip < 90.0:
            parser.error(f"argument --sideslip-deg: {sideslip:g} deg is outside the allowed range (-90, 90) deg")


def solve_table(model: ContactModel, load: float, slips: Sequence[float], sideslips_deg: Sequence[float]) -> list[dict[str, float]]:
    """One row per (slip, sideslip) of their cartesian product, slips outermost, keys JSON_KEYS
    (SI units: rad, m, N, N m; the sideslip as given, in degrees)."""
    pairs = list(itertools.product(slips, sideslips_deg))
    slip = np.array([s for s, _ in pairs], dtype=float)
    sideslip_deg = np.array([a for _, a in pairs], dtype=float)
    solution = model.solve(np.full(len(pairs), load), slip, np.radians(sideslip_deg))
    columns = (slip, sideslip_deg, solution.theta0, solution.theta1, solution.sinkage, solution.fx, solution.fy, solution.mz, solution.torque)
    # "+ 0.0" turns the -0.0 of a vanishing Fy or Mz into 0.0.
    return [{key: float(column[i]) + 0.0 for key, column in zip(JSON_KEYS, columns)} for i in range(len(pairs))]


def format_table(rows: list[dict[str, float]]) -> str:
    """Right-aligned columns, each as wide as its header or its widest value."""
    cells = [[fmt.format(row[key]) for _, key, fmt in COLUMNS] for row in rows]
    widths = [max([len(header)] + [len(line[i]) for line in cells]) for i, (header, _, _) in enumerate(COLUMNS)]
    lines = ["  ".join(header.rjust(width) for (header, _, _), width in zip(COLUMNS, widths))]
    lines += ["  ".join(cell.rjust(width) for cell, width in zip(line, widths)) for line in cells]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    validate(parser, args)
    try:
        soils = load_soils(args.soils_file)
        rover = load_rover()
    except ConfigError as exc:
        parser.error(one_line(f"argument --soils-file: {exc}" if args.soils_file else str(exc)))
    if args.soil not in soils:
        parser.error(f"argument --soil: unknown soil {args.soil!r}; allowed: {', '.join(sorted(soils))}")
    soil = soils[args.soil]
    load = rover.static_wheel_load() if args.load is None else args.load
    options = ContactOptions(rigid=args.rigid, shear_displacement=args.shear_displacement)
    model = ContactModel(soil, rover.wheel_radius, rover.wheel_width, rover.tyre_pressure, rover.gravity, options)
    rows = solve_table(model, load, args.slip, args.sideslip_deg)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        wheel = "rigid wheel" if args.rigid else f"compliant wheel (p_gr {rover.tyre_pressure:g} Pa)"
        print(f"Wheel forces on {soil.name} soil, load {load:.2f} N, {wheel}, shear displacement {args.shear_displacement}")
        print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
