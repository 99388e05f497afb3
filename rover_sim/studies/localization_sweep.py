"""`localization_sweep`: the soil bank against the map's misclassification, on every world (issue 13).

For each world of ``--worlds`` (default all of ``config/worlds``) and each misclassified
fraction F of ``--map-errors`` (default 0, 0.1, 0.3, 0.5), :func:`rover_sim.studies.localization_study.run_study`
runs the seeds with the soil bank on an orbital map of that error (F = 0: the true map), and
the study's single-soil estimators beside it; plus one run without a map (``none``). The truth
of a world is simulated once per run (deterministic: the same every time). Writes
``sweep.json`` (per world and condition: the median and p95 final error in % of the distance
of the soil bank and of the single-soil slip correction, the realised misclassified fraction,
the heading-within-2-sigma share) and ``fig_sweep.png`` (error against misclassification).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import ModelUncertainty
from rover_sim.studies.localization_study import MapSetup, Mismodel, run_study, summarise
from rover_sim.world.sensors import DEFAULT_SENSOR_SET, load_sensor_set
from rover_sim.world.worlds import list_worlds, load_world

DEFAULT_MAP_ERRORS = (0.0, 0.1, 0.3, 0.5)
METHODS = ("soil_map", "slip_corrected")  # what the sweep reports of each run


def _condition(results: dict) -> dict:
    """What the sweep keeps of one study's results.json."""
    s, w = results["summary"], results["world"]
    row = {m: {"final_error_pct_of_distance": s[m]["final_error_pct_of_distance"],
               "final_heading_within_2sigma_share": s[m]["final_heading_within_2sigma_share"]} for m in METHODS}
    row["misclassified_fraction_mean"] = w["soil_map"].get("misclassified_fraction_mean")
    return row


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="localization_sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", default=",".join(list_worlds()), help="comma-separated worlds of config/worlds (default: all)")
    parser.add_argument("--map-errors", default=",".join(f"{f:g}" for f in DEFAULT_MAP_ERRORS),
                        help="comma-separated misclassified fractions in [0, 0.9] (default 0,0.1,0.3,0.5; 0: the true map)")
    parser.add_argument("--seeds", type=int, default=20, help="noise seeds per condition (default 20)")
    parser.add_argument("--first-seed", type=int, default=1000, help="seeds first-seed .. first-seed+N-1 (default 1000)")
    parser.add_argument("--sensors", default=DEFAULT_SENSOR_SET, help=f"sensor set (default {DEFAULT_SENSOR_SET})")
    parser.add_argument("--soil-error", type=float, default=0.1, help="relative soil mis-modelling of every soil (default 0.1, METHOD §7)")
    parser.add_argument("--soil-tolerance", type=float, default=ModelUncertainty.soil_error_tolerance,
                        help="the soil error the estimators tolerate, 1-sigma relative per parameter, in (0, 0.9] "
                             f"(default {ModelUncertainty.soil_error_tolerance:g}; e.g. 0.01 with --soil-error 0: soils known)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: the CPU count)")
    parser.add_argument("--out", type=Path, default=Path("out/sweep"), help="output directory (default out/sweep)")
    args = parser.parse_args(argv)
    try:
        args.world_configs = [load_world(name) for name in args.worlds.split(",")]
        args.sensor_set = load_sensor_set(args.sensors)
        args.fractions = [float(f) for f in args.map_errors.split(",")]
    except (ConfigError, ValueError) as exc:
        parser.exit(2, f"localization_sweep: error: {exc} (see localization_sweep --help)\n")
    if any(not 0.0 <= f <= 0.9 for f in args.fractions) or args.seeds < 1 or not 0.0 < args.soil_tolerance <= 0.9:
        parser.exit(2, "localization_sweep: error: --map-errors must lie in [0, 0.9], --soil-tolerance in (0, 0.9] "
                       "and --seeds be at least 1\n")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    sweep: dict = {"seeds": seeds, "sensor_set": args.sensor_set.name, "soil_error": args.soil_error,
                   "soil_tolerance": args.soil_tolerance, "worlds": {}}
    uncertainty = ModelUncertainty(soil_error_tolerance=args.soil_tolerance)
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for world in args.world_configs:
            mismodel = Mismodel(world.assumed_soil, args.soil_error)
            rows = {}
            conditions = [("none", MapSetup(world, "none"))] + [
                (f"{f:g}", MapSetup(world, "truth") if f == 0.0 else MapSetup(world, "orbital", f)) for f in args.fractions]
            for label, setup in conditions:
                truth, runs = run_study(seeds, args.sensor_set, mismodel, executor=pool, world=world, soil_map=setup,
                                        uncertainty=uncertainty)
                rows[label] = _condition(summarise(truth, runs, sensor_set=args.sensor_set.name, mismodel=mismodel))
                bank = rows[label]["soil_map"]["final_error_pct_of_distance"]["median"]
                single = rows[label]["slip_corrected"]["final_error_pct_of_distance"]["median"]
                print(f"{world.name:<14} map {label:<5} soil bank {bank:6.2f} % | single soil ({world.assumed_soil}) {single:6.2f} % of distance "
                      f"(median of {len(seeds)} seeds, {time.perf_counter() - started:.0f} s)", flush=True)
            sweep["worlds"][world.name] = rows
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(json.dumps(sweep, indent=2) + "\n")
    _figure(args.out / "fig_sweep.png", sweep, args.fractions)
    print(f"results: {args.out / 'sweep.json'}")
    return 0


def _figure(path: Path, sweep: dict, fractions: list[float]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, (name, rows) in enumerate(sweep["worlds"].items()):
        colour = f"C{k}"
        bank = [rows[f"{f:g}"]["soil_map"]["final_error_pct_of_distance"]["median"] for f in fractions]
        ax.plot([100 * f for f in fractions], bank, "o-", color=colour, label=f"{name}: soil bank on the map")
        single = rows["none"]["slip_corrected"]["final_error_pct_of_distance"]["median"]
        ax.axhline(single, color=colour, ls="--", lw=1, label=f"{name}: single assumed soil")
        ax.axhline(rows["none"]["soil_map"]["final_error_pct_of_distance"]["median"], color=colour, ls=":", lw=1,
                   label=f"{name}: soil bank, no map")
    ax.set_xlabel("map area misclassified [%]")
    ax.set_ylabel("median final error [% of distance]")
    ax.set_title(f"Localization against the soil map's error ({len(sweep['seeds'])} seeds)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
