"""``reproduce``: the traversability study of paper §3 (METHOD §6, scenarios 1–3), end to end.

``reproduce --out DIR`` runs the paper's set — the kinematic-against-dynamic loop
(``loop_cloddy``), the 10° and 20° slopes on three soils (``slope_{10,20}_{cloddy,mixed,drift}``)
and the trafficability limits (``trafficability``) — in a pool of two worker processes, and
writes ``DIR/results.json``, ``DIR/details.json`` (everything else worth keeping) and the PNG
figures. ``--hours H`` shortens every drive run (a quick check).

``reproduce --scenario NAME [--soil S] [--slope-deg D] [--steer-deg A] [--hours H]`` runs one
scenario file of ``config/scenarios`` with those keys replaced, and writes ``DIR/NAME.json``
and its figures; without ``--scenario`` the overrides apply to the template ``custom``.
``reproduce --list`` lists the scenarios. Bad names and values: a one-line error naming what is
allowed, exit status 2.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import queue as queue_module
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, NoReturn

from rover_slip_loc.physics.config import MH, load_rover, load_soils
from rover_slip_loc.physics.rover_model import VEHICLE_MODELS
from rover_slip_loc.physics.steering import STEERED_AXLES
from rover_slip_loc.errors import ConfigError
from rover_sim.studies.progress import ProgressBar
from rover_sim.world.scenarios import (
    DRIVE,
    DriveScenario,
    Scenario,
    TrafficabilityScenario,
    all_scenario_names,
    list_scenarios,
    load_scenario,
    scenario_kind,
)
from rover_sim.studies.traversability import (
    DriveRun,
    TrafficabilityLimit,
    ackermann_reference,
    drive_metrics,
    kinematic_radius,
    loop_differences,
    run_drive,
    run_trafficability,
)

PROG = "reproduce"
LOOP = "loop_cloddy"
SLOPE_DEGREES = (10, 20)
SLOPE_SOILS = ("cloddy", "mixed", "drift")
TRAFFICABILITY_STUDY = "trafficability"
CUSTOM = "custom"
DEFAULT_WORKERS = 2

Result = DriveRun | list[TrafficabilityLimit]


def paper_names() -> list[str]:
    """The scenario names of the paper's set, longest runs first (for the process pool)."""
    slopes = [f"slope_{deg}_{soil}" for deg in SLOPE_DEGREES for soil in SLOPE_SOILS]
    return [LOOP, *slopes, TRAFFICABILITY_STUDY]


# --- command line ----------------------------------------------------------------------------


class UsageError(Exception):
    """A bad command line: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, argparse's exit status
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Rover traversability study (paper §3): kinematic vs dynamic loop, slopes, trafficability limits.",
        epilog="Without --scenario: the paper's set (or, with --soil/--slope-deg/--steer-deg, the template 'custom').",
    )
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory (default: out)")
    parser.add_argument("--scenario", metavar="NAME", help="run one scenario of config/scenarios (see --list)")
    parser.add_argument("--soil", help="override the soil (a name of config/soils.yaml)")
    parser.add_argument("--slope-deg", type=float, metavar="DEG", help="override the slope [deg]")
    parser.add_argument("--steer-deg", type=float, metavar="DEG", help="override the bicycle steering angle [deg]")
    parser.add_argument("--hours", type=float, metavar="H", help="override the duration of every drive run [h]")
    parser.add_argument("--vehicle-model", choices=VEHICLE_MODELS,
                        help="override every run's vehicle model: paper (one wheel rate, one slip against the rover's "
                             "speed; the files' default) or per_wheel (per-wheel slip, electronic differential)")
    parser.add_argument("--steered-axles", choices=STEERED_AXLES,
                        help="override every drive run's steered axles: the steering mode's own (front or front_rear, "
                             "middle wheels at 0) or all (six-wheel Ackermann, with --vehicle-model per_wheel only)")
    parser.add_argument("--workers", type=int, default=DEFAULT_WORKERS, metavar="N", help="worker processes for the paper's set (default 2)")
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    return parser


def _model_overrides(args: argparse.Namespace, scenario_kind_: object, name: str, *, strict: bool) -> dict[str, Any]:
    """The YAML keys --vehicle-model and --steered-axles replace (every kind has a vehicle model;
    only drive runs steer). ``strict`` (one named scenario): --steered-axles on a scenario that
    does not steer is an error; in the paper's set it applies to the drive runs only."""
    keys: dict[str, Any] = {} if args.vehicle_model is None else {"vehicle_model": args.vehicle_model}
    if args.steered_axles is not None:
        if scenario_kind_ != DRIVE and strict:
            raise UsageError(f"--steered-axles does not apply to scenario {name!r} (kind {scenario_kind_}); it applies to drive scenarios")
        if scenario_kind_ == DRIVE:
            keys["steering.steered_axles"] = args.steered_axles
    return keys


def _overrides(args: argparse.Namespace, scenario_kind_: object, name: str) -> dict[str, Any]:
    """The YAML keys the options replace for a scenario of the given kind."""
    models = _model_overrides(args, scenario_kind_, name, strict=True)
    if scenario_kind_ == DRIVE:
        keys = {"soil": args.soil, "slope_deg": args.slope_deg, "steering.steer_deg": args.steer_deg, "duration_h": args.hours}
        return {**{k: v for k, v in keys.items() if v is not None}, **models}
    for option, value in (("--slope-deg", args.slope_deg), ("--steer-deg", args.steer_deg), ("--hours", args.hours)):
        if value is not None:
            raise UsageError(f"{option} does not apply to scenario {name!r} (kind {scenario_kind_}); it applies to drive scenarios")
    return {**({"soils": [args.soil]} if args.soil is not None else {}), **models}


def resolve_scenarios(args: argparse.Namespace) -> tuple[list[Scenario], bool]:
    """The validated scenarios to run and whether they are the paper's full set."""
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    if args.soil is not None and args.soil not in load_soils():
        raise UsageError(f"--soil: unknown soil {args.soil!r}; known soils: {', '.join(sorted(load_soils()))}")
    known = list_scenarios()
    single = args.scenario
    if single is None and any(v is not None for v in (args.soil, args.slope_deg, args.steer_deg)):
        single = CUSTOM
    if single is not None:
        if single not in known and single in all_scenario_names():
            raise UsageError(f"--scenario: {single!r} is a scenario of kind {scenario_kind(single)!r}, which reproduce "
                             f"does not run; its scenarios: {', '.join(known)}")
        if single not in known:
            raise UsageError(f"--scenario: unknown scenario {single!r}; known scenarios: {', '.join(known)}")
        return [_load(single, _overrides(args, scenario_kind(single), single))], False
    missing = [name for name in paper_names() if name not in known]
    if missing:
        raise UsageError(f"the paper's scenario files are missing: {', '.join(missing)} (known scenarios: {', '.join(known)})")
    hours = {"duration_h": args.hours} if args.hours is not None else {}
    return [_load(name, {**(hours if scenario_kind(name) == DRIVE else {}), **_model_overrides(args, scenario_kind(name), name, strict=False)})
            for name in paper_names()], True


def _load(name: str, overrides: Mapping[str, Any]) -> Scenario:
    try:
        return load_scenario(name, overrides)
    except ConfigError as exc:
        raise UsageError(str(exc)) from exc


# --- running (in a process pool) -------------------------------------------------------------

_progress_queue: Any = None  # set in each worker by _init_worker


def _init_worker(progress_queue: Any) -> None:
    global _progress_queue
    _progress_queue = progress_queue


def _queue_reporter(name: str) -> Callable[[float], None] | None:
    if _progress_queue is None:
        return None
    last = [-1.0]

    def report(fraction: float) -> None:
        if fraction - last[0] >= 0.01 or fraction >= 1.0:
            last[0] = fraction
            _progress_queue.put((name, fraction))

    return report


def run_scenario(scenario: Scenario, progress: Callable[[float], None] | None = None) -> Result:
    """Run one validated scenario (in this process)."""
    if isinstance(scenario, DriveScenario):
        return run_drive(scenario, progress=progress)
    return run_trafficability(scenario, progress=progress)


def _pool_task(scenario: Scenario) -> Result:
    return run_scenario(scenario, _queue_reporter(scenario.name))


def _cost(scenario: Scenario) -> float:
    """Rough relative cost, for the progress bar's weighting (control periods to simulate)."""
    if isinstance(scenario, DriveScenario):
        return scenario.duration / scenario.control_period
    return 60.0 * len(scenario.soils)  # measured: three soils cost about one 3 h drive


def run_scenarios(scenarios: Sequence[Scenario], workers: int, bar: ProgressBar) -> dict[str, Result]:
    """Run independent scenarios, in a process pool when there are several and ``workers > 1``."""
    costs = {s.name: _cost(s) for s in scenarios}
    total = sum(costs.values())
    done_fraction = {s.name: 0.0 for s in scenarios}

    def show() -> None:
        bar.update(sum(costs[n] * f for n, f in done_fraction.items()) / total, f"{sum(f >= 1.0 for f in done_fraction.values())}/{len(scenarios)} runs")

    if workers == 1 or len(scenarios) == 1:
        results = {}
        for s in scenarios:
            def progress(fraction: float, name: str = s.name) -> None:
                done_fraction[name] = fraction
                show()
            results[s.name] = run_scenario(s, progress if bar.enabled else None)
            done_fraction[s.name] = 1.0
            show()
        return results
    context = multiprocessing.get_context()
    progress_queue = context.Queue() if bar.enabled else None
    results: dict[str, Result] = {}
    with ProcessPoolExecutor(max_workers=min(workers, len(scenarios)), mp_context=context,
                             initializer=_init_worker, initargs=(progress_queue,)) as pool:
        futures = {pool.submit(_pool_task, s): s.name for s in scenarios}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            while progress_queue is not None:
                try:
                    name, fraction = progress_queue.get_nowait()
                except queue_module.Empty:
                    break
                done_fraction[name] = max(done_fraction[name], fraction)
            for future in finished:
                results[futures[future]] = future.result()
                done_fraction[futures[future]] = 1.0
            show()
    return {s.name: results[s.name] for s in scenarios}


# --- outputs ---------------------------------------------------------------------------------


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def loop_summary(run: DriveRun) -> dict[str, float]:
    """results.json ``loop``: dynamic minus kinematic at the end of the run."""
    dx, dy, dpsi = loop_differences(run)
    rover = load_rover()
    return {
        "duration_h": float(run.trajectory.t[-1] / 3600.0),
        "kinematic_radius_m": float(kinematic_radius(run.scenario, rover)),
        "dx_m": float(dx[-1]),
        "dy_m": float(dy[-1]),
        "dpsi_deg": float(math.degrees(dpsi[-1])),
    }


def slope_key(scenario: DriveScenario) -> str:
    """``"10"`` for a 10° slope."""
    return format(round(scenario.slope_deg, 6), "g")


def build_results(results: Mapping[str, Result]) -> dict[str, Any]:
    """results.json: exactly the keys of the study (see docs/traversability.md)."""
    loop = results[LOOP]
    study_limits = results[TRAFFICABILITY_STUDY]
    slopes: dict[str, dict[str, dict[str, float]]] = {}
    for deg in SLOPE_DEGREES:
        for soil in SLOPE_SOILS:
            run = results[f"slope_{deg}_{soil}"]
            slopes.setdefault(slope_key(run.scenario), {})[soil] = drive_metrics(run.trajectory).as_dict()
    slope_runs = [results[f"slope_{deg}_{soil}"].scenario for deg in SLOPE_DEGREES for soil in SLOPE_SOILS]
    slope_axles = {s.steered_axles for s in slope_runs}
    models = {loop.scenario.name: loop.scenario.vehicle_model, **{s.name: s.vehicle_model for s in slope_runs},
              TRAFFICABILITY_STUDY: study_limits[0].vehicle_model}
    return {
        "loop": loop_summary(loop),
        "slopes": slopes,
        "trafficability_deg": {limit.soil: float(math.degrees(limit.limit)) for limit in study_limits},
        "trafficability_slip_threshold": float(study_limits[0].threshold),
        # One model for the whole set (per run only if the files were edited to mix them).
        "vehicle_model": next(iter(models.values())) if len(set(models.values())) == 1 else models,
        "steered_axles": {
            "loop": loop.scenario.steered_axles,
            "slopes": slope_axles.pop() if len(slope_axles) == 1 else {s.name: s.steered_axles for s in slope_runs},
        },
    }


def drive_details(run: DriveRun) -> dict[str, Any]:
    """Extra numbers of one drive run (details.json / NAME.json)."""
    traj, s = run.trajectory, run.scenario
    rover = load_rover()
    details: dict[str, Any] = {
        "description": s.description,
        "soil": s.soil,
        "slope_deg": s.slope_deg,
        "vehicle_model": s.vehicle_model,
        "steering_mode": s.steering_mode,
        "steered_axles": s.steered_axles,
        "pair_angles": s.pair_angles,
        "steer_deg": math.degrees(s.steer),
        "speed_control": s.speed.mode,
        "duration_h": s.duration_h,
        "metrics": drive_metrics(traj).as_dict(),
        "distance_m": traj.distance,
        "final_pose": {"x_m": float(traj.x[-1]), "y_m": float(traj.y[-1]), "heading_deg": math.degrees(float(traj.psi[-1]))},
        "max_sideslip_deg": math.degrees(float(abs(traj.sideslip).max())),
        "commanded_speed_held_at_v_max_fraction": float((traj.commanded_speed >= rover.v_max * (1 - 1e-9)).mean()),
        "wall_time_s": run.wall_time,
        "real_time_factor": float(traj.t[-1] / run.wall_time) if run.wall_time > 0 else None,
    }
    if run.kinematic is not None:
        dx, dy, dpsi = loop_differences(run)
        no_slip = ackermann_reference(s, rover, traj.t)
        details["kinematic_comparison"] = {
            "kinematic_radius_m": kinematic_radius(s, rover),
            "dx_m": float(dx[-1]), "dy_m": float(dy[-1]), "dpsi_deg": math.degrees(float(dpsi[-1])),
            "note": "dynamic (centre of mass) minus kinematic bicycle model; the geometry_* part is what the "
                    "same comparison gives without any slip (the CoM is off the turn centre's axle line)",
            "geometry_dx_m": float(no_slip[-1, 0] - run.kinematic[-1, 0]),
            "geometry_dy_m": float(no_slip[-1, 1] - run.kinematic[-1, 1]),
            "geometry_dpsi_deg": math.degrees(float(no_slip[-1, 2] - run.kinematic[-1, 2])),
            "slip_dx_m": float(traj.x[-1] - no_slip[-1, 0]),
            "slip_dy_m": float(traj.y[-1] - no_slip[-1, 1]),
            "slip_dpsi_deg": math.degrees(float(traj.psi[-1] - no_slip[-1, 2])),
        }
    return details


def trafficability_details(limits: Sequence[TrafficabilityLimit], study: TrafficabilityScenario) -> dict[str, Any]:
    return {
        "definition": (
            "steepest slope on which the rover, driving straight uphill, has a steady slip below the threshold; "
            "steady state = quasi-static balance at the speed loop's fixed point V = Vd, or, where that needs a "
            "commanded speed above v_max, at the v_max hold; no balance with uphill motion = untrafficable; "
            "bisection on the slope"
        ),
        "vehicle_model": limits[0].vehicle_model,
        "slip_threshold": study.slip_threshold,
        "target_speed_mh": study.target_speed / MH,
        "tolerance_deg": math.degrees(study.tolerance),
        "soils": {
            limit.soil: {
                "limit_deg": math.degrees(limit.limit),
                "slip_at_limit": _finite_or_none(limit.at_limit.slip),
                "speed_at_limit_mh": _finite_or_none(limit.at_limit.speed / MH),
                "held_at_v_max_at_limit": limit.at_limit.held_at_v_max,
                "note": limit.bracket_note,
                "sweep_slope_deg": [math.degrees(s.slope) for s in limit.sweep],
                "sweep_slip": [_finite_or_none(s.slip) for s in limit.sweep],
            }
            for limit in limits
        },
    }


def _write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")


def _drive_figures(runs: Sequence[DriveRun], out: Path, stem: str, label: str) -> list[Path]:
    from rover_sim.studies import figures

    rover = load_rover()
    first = runs[0]
    paths = []
    if first.scenario.slope > 0.0:
        paths.append(figures.paths_3d(runs, out / f"{stem}_paths_3d.png", f"Paths on the {label}, {figures._steer_text(first)},\n{figures._speed_text(first)}"))
    else:
        paths.append(figures.paths_2d(runs, out / f"{stem}_paths.png", f"Paths on {label}, {figures._steer_text(first)},\n{figures._speed_text(first)}"))
    paths.append(figures.speeds(runs, rover, out / f"{stem}_speeds.png", f"Speed, commanded speed and v_max on the {label} ({figures._speed_text(first)})"))
    paths.append(figures.slips(runs, out / f"{stem}_slip.png", f"Longitudinal slip of each wheel on the {label}, {figures._steer_text(first)}"))
    return paths


def write_paper_outputs(results: Mapping[str, Result], out: Path, extra: Mapping[str, Any]) -> list[Path]:
    """results.json, details.json and the figures of the paper's set."""
    from rover_sim.studies import figures

    rover = load_rover()
    study = load_scenario(TRAFFICABILITY_STUDY)
    _write_json(out / "results.json", build_results(results))
    details = {
        **extra,
        "runs": {name: drive_details(r) for name, r in results.items() if isinstance(r, DriveRun)},
        "trafficability": trafficability_details(results[TRAFFICABILITY_STUDY], study),
    }
    _write_json(out / "details.json", details)
    loop = results[LOOP]
    paths = [out / "results.json", out / "details.json",
             figures.loop_paths(loop, rover, out / "loop_paths.png"),
             figures.loop_difference_plot(loop, out / "loop_differences.png")]
    for deg in SLOPE_DEGREES:
        runs = [results[f"slope_{deg}_{soil}"] for soil in SLOPE_SOILS]
        paths += _drive_figures(runs, out, f"slope_{deg}", f"{deg}° slope")
    paths.append(figures.trafficability(results[TRAFFICABILITY_STUDY], out / "trafficability.png", study.target_speed))
    return paths


def write_single_outputs(scenario: Scenario, result: Result, out: Path, extra: Mapping[str, Any]) -> list[Path]:
    """NAME.json and the figures of one scenario."""
    from rover_sim.studies import figures

    path = out / f"{scenario.name}.json"
    if isinstance(result, DriveRun):
        _write_json(path, {**extra, "scenario": scenario.name, **drive_details(result)})
        label = f"{scenario.slope_deg:g}° slope" if scenario.slope > 0 else "flat ground"
        paths = [path, *_drive_figures([result], out, scenario.name, label)]
        if result.kinematic is not None:
            rover = load_rover()
            paths.append(figures.loop_paths(result, rover, out / f"{scenario.name}_loop_paths.png"))
            paths.append(figures.loop_difference_plot(result, out / f"{scenario.name}_loop_differences.png"))
        return paths
    limits = result
    _write_json(path, {**extra, "scenario": scenario.name,
                       "trafficability_deg": {lim.soil: math.degrees(lim.limit) for lim in limits},
                       **trafficability_details(limits, scenario)})
    return [path, figures.trafficability(limits, out / f"{scenario.name}.png", scenario.target_speed)]


def _print_summary(results: Mapping[str, Result], paper: bool, stream: Any) -> None:
    if paper:
        data = build_results(results)
        loop = data["loop"]
        print(f"loop ({loop['duration_h']:g} h, kinematic radius {loop['kinematic_radius_m']:.2f} m): "
              f"dX {loop['dx_m']:+.3f} m, dY {loop['dy_m']:+.3f} m, dpsi {loop['dpsi_deg']:+.3f} deg", file=stream)
        for deg, by_soil in data["slopes"].items():
            for soil, m in by_soil.items():
                print(f"slope {deg} deg, {soil:6s}: slip {m['min_slip']:+.3f}..{m['max_slip']:+.3f}, heading change "
                      f"{m['heading_change_deg']:7.1f} deg, max Vbar {m['max_commanded_speed_mh']:6.2f} m/h, "
                      f"mean V {m['mean_speed_mh']:6.2f} m/h", file=stream)
        limits = ", ".join(f"{soil} {deg:.2f} deg" for soil, deg in data["trafficability_deg"].items())
        print(f"trafficability (slip < {data['trafficability_slip_threshold']:g}): {limits}", file=stream)
        return
    for name, result in results.items():
        if isinstance(result, DriveRun):
            m = drive_metrics(result.trajectory)
            print(f"{name}: slip {m.min_slip:+.3f}..{m.max_slip:+.3f}, heading change {m.heading_change_deg:.1f} deg, "
                  f"max Vbar {m.max_commanded_speed_mh:.2f} m/h, mean V {m.mean_speed_mh:.2f} m/h", file=stream)
            if result.kinematic is not None:
                loop = loop_summary(result)
                print(f"  dynamic minus kinematic: dX {loop['dx_m']:+.3f} m, dY {loop['dy_m']:+.3f} m, dpsi {loop['dpsi_deg']:+.3f} deg", file=stream)
        else:
            print(f"{name}: " + ", ".join(f"{lim.soil} {math.degrees(lim.limit):.2f} deg" for lim in result), file=stream)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list:
        for name in list_scenarios():
            scenario = load_scenario(name)
            print(f"{name:18s} {scenario.kind:15s} {scenario.description}")
        return 0
    try:
        scenarios, paper = resolve_scenarios(args)
    except (UsageError, ConfigError) as exc:
        parser.error(str(exc))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        parser.error(f"--out {args.out}: cannot create the directory ({exc.strerror})")
    start = time.perf_counter()
    with ProgressBar(PROG) as bar:
        results = run_scenarios(scenarios, args.workers, bar)
    run_wall = time.perf_counter() - start
    extra = {"command": [PROG, *(sys.argv[1:] if argv is None else argv)], "runs_wall_time_s": run_wall}
    if paper:
        paths = write_paper_outputs(results, args.out, extra)
    else:
        paths = write_single_outputs(scenarios[0], results[scenarios[0].name], args.out, extra)
    _print_summary(results, paper, sys.stdout)
    print(f"wrote {len(paths)} files to {args.out} in {time.perf_counter() - start:.1f} s", file=sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
