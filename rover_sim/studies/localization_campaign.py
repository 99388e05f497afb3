"""`localization_campaign` (issue 20, item 2): the localization study over many generated routes.

For the route seeds ``A .. A+R-1`` (:func:`rover_sim.world.routes.draw_route`: a target 200–600 m
away in any direction, a left turn, a speed, a soil of paper Table 2 and its error, a hazard
field cleared around the route) each route's truth is simulated once and the three estimators of
:mod:`rover_sim.studies.localization_study` run over the noise seeds ``B .. B+S-1``, exactly as
``localization_study --scenario`` runs that route's file (the slip-corrected estimator assumes the
route's soil with the route's drawn soil error, unless ``--soil-error`` sets one for all, and
tolerates ``--soil-tolerance``, or with ``--soil-tolerance route`` on each route the magnitude of
its soil error; the set-point rate is the route guidance's).

``DIR/campaign.json`` holds

* ``campaign``: what was run (route and noise seeds, sensors, soil error and tolerance, the
  scheduler, the wall time);
* ``summary``: the keys of the study's results.json ``summary``
  (:func:`~rover_sim.studies.localization_study.pooled_summary`) over every run of every route:
  medians and p95 of the final error in metres and in % of each run's distance, the mean NEES at
  25/50/75/100 % of the distance against the 95 % band of that many runs, and the improvement
  ratios as medians of the % of distance;
* ``route_shares``: over the routes, the share whose median gain over dead reckoning is at least
  10x and over steering odometry at least 4x, whose slip-corrected NEES is in its band, and whose
  truth reached its target, and the smallest per-route gains;
* ``routes``: per route its seed, scenario file, drawn parameters, traverse, mismodel and its own
  ``summary`` (the study's, over its S seeds).

``DIR/routes/route_<seed>.yaml`` is each route's scenario (``localization_study --scenario`` runs it
alone) and ``DIR/routes/route_<seed>.json`` its full results.json. Figures:
:mod:`rover_sim.studies.campaign_figures`.

Routes run as tasks of one ``concurrent.futures.Executor``: a process pool here (``--scheduler
local``) or a Dask distributed cluster (``--scheduler ADDRESS``, ``Client.get_executor()``); the
results do not depend on which. A task is ``--routes-per-task`` consecutive routes (default: the
routes split evenly over the workers), whose runs are stepped as one batch of each estimator
(:func:`run_routes`); the results do not depend on the split either (to rounding).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.estimators import ModelUncertainty
from rover_slip_loc.physics.config import load_rover
from rover_sim.studies.localization_study import (METHODS, Mismodel, StudyRun, guidance_set_point_rate, pooled_summary,
                                                  run_study_runs, summarise)
from rover_sim.studies.progress import ProgressBar
from rover_sim.world.routes import RouteSpec, draw_route, route_config, route_yaml
from rover_sim.world.sensors import DEFAULT_SENSOR_SET, SensorNoise, load_sensor_set
from rover_sim.world.traverse import run_traverse

PROG = "localization_campaign"
LOCAL = "local"
SCHEDULER_TIMEOUT_S = 30.0  # how long to try to reach a --scheduler before giving up [s]
GAIN_OVER_DEAD_RECKONING = 10.0  # issue 20: every route's median gain over gyro dead reckoning at least this
GAIN_OVER_STEERING = 4.0  # ... and over steering odometry at least this
ROUTE = "route"  # --soil-tolerance route: each route's tolerance is its soil error
MAX_BATCH_RUNS = 500  # the default task's runs at most: a worker stepping 500 runs of 4-17 h held 1.2 GB (the 1,000-run campaign)
MIN_SOIL_TOLERANCE = 1e-3  # --soil-tolerance route: never below this (a route's soil_error is drawn to 3 decimals and may be 0)


@dataclass(frozen=True)
class CampaignSettings:
    """What every route of a campaign shares: the sensors (their noise), the soil error (None:
    each route's drawn one), the tolerance the slip-corrected estimator assumes (None: on each
    route its soil error's magnitude, at least :data:`MIN_SOIL_TOLERANCE`: a rover whose engineers
    know how far off their soil model is) and the rim-speed IMM's change probability (None: no
    rim-speed state)."""

    noise: SensorNoise
    soil_error: float | None = None
    soil_tolerance: float | None = ModelUncertainty.soil_error_tolerance
    set_point_change_probability: float | None = ModelUncertainty.set_point_change_probability
    batched: bool = True  # a route's seeds stepped as one batch of each estimator (False: one at a time; the same numbers)


def run_routes(route_seeds: list[int], seeds: list[int], settings: CampaignSettings) -> list[dict]:
    """Routes of the campaign (one task of parallel work): each route's spec and its truth once,
    then every seed of ``seeds`` on every route through the three estimators, all of them one
    batch of each (``settings.batched``; the routes' periods start together, and a run leaves
    the batch when its route ends); returns per route ``{"seed", "parameters",
    "soil_tolerance", "results"}``, ``results`` the study's results.json of the route."""
    rover = load_rover()
    routes = []
    for route_seed in route_seeds:
        spec = draw_route(route_seed)
        truth = run_traverse(rover, route_config(spec))
        mismodel = Mismodel(spec.soil, spec.soil_error if settings.soil_error is None else settings.soil_error)
        tolerance = max(abs(mismodel.soil_error), MIN_SOIL_TOLERANCE) if settings.soil_tolerance is None else settings.soil_tolerance
        uncertainty = ModelUncertainty(soil_error_tolerance=tolerance,
                                       set_point_change_probability=settings.set_point_change_probability,
                                       set_point_rate=guidance_set_point_rate(truth))
        routes.append((spec, truth, mismodel, uncertainty))
    runs = run_study_runs([StudyRun(truth, seed, mismodel, uncertainty) for _, truth, mismodel, uncertainty in routes for seed in seeds],
                          rover, settings.noise, batched=settings.batched)
    return [{"seed": spec.seed, "parameters": asdict(spec), "soil_tolerance": uncertainty.soil_error_tolerance,
             "results": summarise(truth, runs[j * len(seeds):(j + 1) * len(seeds)], sensor_set=settings.noise.name, mismodel=mismodel)}
            for j, (spec, truth, mismodel, uncertainty) in enumerate(routes)]


def route_shares(routes: list[dict]) -> dict:
    """Over the routes' summaries: the share meeting issue 20's per-route gains and NEES bands
    (slip-corrected), the share whose truth reached its target, and the smallest gains."""
    def share(test) -> float:
        return sum(bool(test(r)) for r in routes) / len(routes)

    gains = [r["summary"]["improvement_ratio_median"] for r in routes]
    steering = [r["summary"]["improvement_ratio_vs_steering_median"] for r in routes]
    return {
        f"gain_over_dead_reckoning_ge_{GAIN_OVER_DEAD_RECKONING:g}": share(lambda r: r["summary"]["improvement_ratio_median"] >= GAIN_OVER_DEAD_RECKONING),
        f"gain_over_steering_ge_{GAIN_OVER_STEERING:g}": share(lambda r: r["summary"]["improvement_ratio_vs_steering_median"] >= GAIN_OVER_STEERING),
        "nees_position_in_band": share(lambda r: r["summary"]["slip_corrected"]["nees_position_in_band"]),
        "nees_heading_in_band": share(lambda r: r["summary"]["slip_corrected"]["nees_heading_in_band"]),
        "target_reached": share(lambda r: r["traverse"]["target_reached"]),
        "gain_over_dead_reckoning_min": min(gains),
        "gain_over_steering_min": min(steering),
    }


def run_campaign(route_seeds: list[int], seeds: list[int], settings: CampaignSettings, executor: Executor,
                 progress=None, routes_per_task: int = 1) -> list[dict]:
    """The routes of ``route_seeds``, ``routes_per_task`` consecutive ones per task of
    ``executor`` (:func:`run_routes`: a task's runs are one batch), in route order;
    ``progress(fraction)`` is called as tasks finish."""
    if routes_per_task < 1:
        raise ConfigError(f"routes_per_task = {routes_per_task}: allowed is a count >= 1")
    tasks = [route_seeds[i:i + routes_per_task] for i in range(0, len(route_seeds), routes_per_task)]
    futures = [executor.submit(run_routes, task, seeds, settings) for task in tasks]
    done = 0
    for future in as_completed(futures):
        done += 1
        if progress is not None:
            progress(done / len(futures))
    return [route for future in futures for route in future.result()]


def even_routes_per_task(routes: int, slots: int, seeds: int) -> int:
    """Routes per task that give each of ``slots`` parallel workers one task (the larger the
    batch, the less each run costs), ``ceil(routes / slots)``, but no more than
    :data:`MAX_BATCH_RUNS` runs of ``seeds`` per route in one task (at least one route)."""
    return max(1, min(-(-routes // max(slots, 1)), MAX_BATCH_RUNS // seeds))


def campaign_json(routes: list[dict], meta: dict) -> dict:
    """The campaign.json structure (module doc) from :func:`run_campaign`'s routes."""
    per_run, distances, entries = [], [], []
    for route in routes:
        results = route["results"]
        per_run += results["runs"]
        distances += [results["traverse"]["length_m"]] * len(results["runs"])
        entries.append({"seed": route["seed"], "scenario": f"routes/route_{route['seed']}.yaml", "parameters": route["parameters"],
                        "traverse": results["traverse"], "mismodel": {**results["mismodel"], "soil_tolerance": route["soil_tolerance"]},
                        "summary": results["summary"]})
    return {"campaign": meta, "summary": pooled_summary(per_run, distances, METHODS), "route_shares": route_shares(entries), "routes": entries}


def open_executor(scheduler: str, workers: int | None) -> tuple[Executor, object | None]:
    """The executor of ``--scheduler``: a process pool of ``workers`` for ``local``, else a Dask
    distributed client's executor on the scheduler at that address (the client returned too, to
    close). Raises ConfigError naming the address if it cannot be reached."""
    if scheduler == LOCAL:
        return ProcessPoolExecutor(max_workers=workers), None
    from distributed import Client  # only a cluster run needs it

    try:
        client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: no Dask scheduler reached there ({exc}); "
                          f"allowed is '{LOCAL}' or the address of a running scheduler, such as tcp://host:8786") from exc
    return client.get_executor(), client


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line naming what is wrong and what is allowed, exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = _OneLineParser(prog=PROG, description="The localization study over R generated routes x S noise seeds "
                                                   "(gyro dead reckoning, steering odometry, slip correction).")
    parser.add_argument("--routes", type=int, default=50, help="number of routes (default 50)")
    parser.add_argument("--seeds", type=int, default=20, help="noise seeds per route (default 20)")
    parser.add_argument("--first-route", type=int, default=1000,
                        help="route seeds are first-route .. first-route+R-1 (default 1000; seeds < 1000 are kept for tuning)")
    parser.add_argument("--first-seed", type=int, default=1000,
                        help="noise seeds are first-seed .. first-seed+S-1 on every route (default 1000; seeds < 1000 are kept for tuning)")
    parser.add_argument("--out", type=Path, default=Path("out/campaign"), help="output directory (default out/campaign)")
    parser.add_argument("--sensors", default=DEFAULT_SENSOR_SET, help=f"sensor set of config/sensor_sets.yaml (default {DEFAULT_SENSOR_SET})")
    parser.add_argument("--soil-error", type=float, default=None,
                        help="relative mis-modelling of every route's soil, in [-0.9, 0.9] (default: each route's drawn soil_error)")
    parser.add_argument("--soil-tolerance", default=str(ModelUncertainty.soil_error_tolerance), metavar="T",
                        help="the soil error the slip-corrected estimator tolerates, in (0, 0.9], or 'route': on each route the magnitude of "
                             f"its soil error (at least {MIN_SOIL_TOLERANCE:g}) (default {ModelUncertainty.soil_error_tolerance:g})")
    parser.add_argument("--scheduler", default=LOCAL, metavar="ADDRESS",
                        help=f"'{LOCAL}' (default): a process pool on this machine; else a Dask distributed scheduler's address "
                             "(e.g. tcp://host:8786), whose workers have this package installed")
    parser.add_argument("--workers", type=int, default=None, help="--scheduler local: processes in the pool (default: the CPU count)")
    parser.add_argument("--routes-per-task", type=int, default=None, metavar="K",
                        help="routes per task of the pool or cluster, their runs stepped as one batch (default: the routes "
                             "split evenly over the workers, one task each, as the larger the batch the less each run costs; "
                             f"but at most {MAX_BATCH_RUNS} runs per task)")
    parser.add_argument("--no-figures", action="store_true", help="write campaign.json and the routes' files only")
    args = parser.parse_args(argv)
    for name in ("routes", "seeds"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} {getattr(args, name)}: must be at least 1")
    for name in ("first_route", "first_seed"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)}: must be >= 0 (>= 1000 for evaluation)")
    if args.soil_error is not None and not -0.9 <= args.soil_error <= 0.9:
        parser.error(f"--soil-error {args.soil_error}: allowed range is [-0.9, 0.9]")
    bad_tolerance = f"--soil-tolerance {args.soil_tolerance}: allowed is a number in (0, 0.9] or '{ROUTE}'"
    try:
        args.tolerance = None if args.soil_tolerance == ROUTE else float(args.soil_tolerance)
    except ValueError:
        parser.error(bad_tolerance)
    if args.tolerance is not None and not 0.0 < args.tolerance <= 0.9:
        parser.error(bad_tolerance)
    if args.routes_per_task is not None and args.routes_per_task < 1:
        parser.error(f"--routes-per-task {args.routes_per_task}: must be at least 1")
    if args.workers is not None and (args.workers < 1 or args.scheduler != LOCAL):
        parser.error(f"--workers {args.workers}: allowed is a count >= 1, with --scheduler {LOCAL} only (a cluster has its own workers)")
    try:
        args.noise = load_sensor_set(args.sensors)
    except ConfigError as exc:
        parser.error(f"--sensors: {exc}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    route_seeds = list(range(args.first_route, args.first_route + args.routes))
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    settings = CampaignSettings(args.noise, args.soil_error, args.tolerance)
    try:
        executor, client = open_executor(args.scheduler, args.workers)
    except ConfigError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    slots = (args.workers or os.cpu_count() or 1) if client is None else sum(client.nthreads().values())
    per_task = args.routes_per_task or even_routes_per_task(len(route_seeds), slots, len(seeds))
    started = time.perf_counter()
    try:
        with ProgressBar(f"{len(route_seeds)} routes x {len(seeds)} seeds") as bar:
            routes = run_campaign(route_seeds, seeds, settings, executor, bar, per_task)
    finally:
        executor.shutdown()
        if client is not None:
            client.close()
    elapsed = time.perf_counter() - started
    meta = {"route_seeds": route_seeds, "seeds": seeds, "runs": len(route_seeds) * len(seeds), "sensor_set": args.noise.name,
            "soil_error": "each route's" if args.soil_error is None else args.soil_error,
            "soil_tolerance": "each route's soil error" if args.tolerance is None else args.tolerance,
            "scheduler": args.scheduler, "routes_per_task": per_task, "elapsed_s": elapsed}
    campaign = campaign_json(routes, meta)
    route_dir = args.out / "routes"
    route_dir.mkdir(parents=True, exist_ok=True)
    for route in routes:
        (route_dir / f"route_{route['seed']}.yaml").write_text(route_yaml(RouteSpec(**route["parameters"])))  # the spec that ran, not drawn again
        (route_dir / f"route_{route['seed']}.json").write_text(json.dumps(route["results"], indent=2) + "\n")
    (args.out / "campaign.json").write_text(json.dumps(campaign, indent=2) + "\n")
    if not args.no_figures:
        from rover_sim.studies.campaign_figures import write_campaign_figures

        write_campaign_figures(args.out, campaign)
    print_campaign(campaign)
    print(f"campaign: {args.out / 'campaign.json'} ({elapsed:.1f} s)")
    return 0


def print_campaign(campaign: dict) -> None:
    """The campaign's table: per method the pooled final errors and NEES, then the route shares."""
    s, meta = campaign["summary"], campaign["campaign"]
    lo, hi = s["nees_band_95"]["position_2dof"]
    hlo, hhi = s["nees_band_95"]["heading_1dof"]
    print(f"{len(meta['route_seeds'])} routes x {len(meta['seeds'])} seeds = {meta['runs']} runs, sensors {meta['sensor_set']}, "
          f"soil error {meta['soil_error']}, tolerance {meta['soil_tolerance']}")
    print(f"{'method':<18} {'median [m]':>10} {'p95 [m]':>8} {'median %':>9} {'p95 %':>6}   NEES pos 25/50/75/100 % [{lo:.2f}, {hi:.2f}]"
          f"   heading [{hlo:.2f}, {hhi:.2f}]")
    for method in METHODS:
        e = s[method]
        pos = " ".join(f"{v:5.2f}" for v in e["nees_position"].values())
        head = " ".join(f"{v:5.2f}" for v in e["nees_heading"].values())
        print(f"{method:<18} {e['final_error_m']['median']:>10.2f} {e['final_error_m']['p95']:>8.2f} "
              f"{e['final_error_pct_of_distance']['median']:>9.2f} {e['final_error_pct_of_distance']['p95']:>6.2f}   {pos}   {head}")
    shares = campaign["route_shares"]
    print(f"improvement (median of % of distance): {s['improvement_ratio_median']:.2f}x over dead reckoning, "
          f"{s['improvement_ratio_vs_steering_median']:.2f}x over steering odometry; per route: "
          + ", ".join(f"{k} {v:.2f}" for k, v in shares.items()))


if __name__ == "__main__":
    sys.exit(main())
