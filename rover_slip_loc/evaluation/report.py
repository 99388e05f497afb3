"""``evaluate``: localization accuracy of a recorded bag against its ground truth.

Offline, without middleware: reads the rosbag2 directory with :mod:`rover_slip_loc.bags`
(rosbags), never imports rclpy or :mod:`rover_slip_loc.ros`.

* Every ``nav_msgs/msg/Odometry`` topic of the bag except ``/ground_truth/odom`` (normally the
  ``slip_estimator`` node's ``odometry/slip_corrected`` and ``odometry/wheel_imu``) is matched
  to ``/ground_truth/odom`` by header stamp; position and heading errors, RMSE and the final
  error as a percentage of the distance driven go to ``metrics.json``, with the figures
  ``trajectories.png`` and ``errors.png`` and a TUM trajectory per topic (for ``evo``).
* ``--rerun`` (or :func:`rerun`) runs :class:`DeadReckoning` and
  :class:`SlipCorrectedOdometry` straight from the bag's ``joint_states`` and ``imu/data``,
  feeding them exactly as the node does (:class:`OfflineSlipEstimator` over the node's own
  :class:`~rover_slip_loc.estimation.measurement_stream.MeasurementStream`: the same input checks,
  pairing by exact stamp, skipping and resets, in bag order), with the node's parameters read
  from ``config/slip_estimator.yaml``.

See ``docs/evaluate.md``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rover_slip_loc.bags import read_messages, topic_infos
from rover_slip_loc.errors import ConfigError, EvaluationError, RoverSlipLocError

from rover_slip_loc.evaluation.metrics import Errors, Track, cumulative_distance, match_errors, max_abs_diff, track_from_estimates, track_from_odometry, track_metrics, tum_name, write_tum
from rover_slip_loc.evaluation.rerun import DR_ODOM_TOPIC, GROUND_TRUTH_TOPIC, NODE_OUTPUT_TOPICS, ODOMETRY_TYPE, RERUN_PREFIX, SLIP_ODOM_TOPIC, offline_estimator, node_parameters

EXIT_OK = 0
EXIT_USAGE = 2


# -- figures ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Scene:
    """What the map figure draws besides the tracks: hazard circles, the planned route, start and
    target (east, north [m]). Built by whoever knows the world, e.g. ``rover_sim.apps.evaluate_cli``."""

    hazard_centres: np.ndarray  # (N, 2) [m]
    hazard_radii: np.ndarray  # (N,) [m]
    hazard_label: str
    route: np.ndarray  # (M, 2) [m]
    start: tuple[float, float]
    target: tuple[float, float]


SceneLoader = Callable[[str | None], Scene | None]
"""Builds the :class:`Scene` of a named scenario (``None``: the default one); raises ConfigError."""


_COLOURS = {SLIP_ODOM_TOPIC: "tab:blue", DR_ODOM_TOPIC: "tab:red"}


def _colour(name: str, i: int) -> str:
    base = name[len(RERUN_PREFIX):] if name.startswith(RERUN_PREFIX) else name
    return _COLOURS.get(base, f"C{(i + 2) % 10}")



def write_figures(out: Path, truth: Track, tracks: Mapping[str, Track], errors: Mapping[str, Errors], scene: Scene | None) -> list[Path]:
    """``trajectories.png`` (map), ``errors.png`` (errors over time, with each published
    odometry's own 3-sigma bound, dotted) and ``twist.png`` (speed and yaw rate against the
    truth: the paper's Fig. 16) into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = float(truth.seconds[0]) if truth.keys else 0.0
    fig, ax = plt.subplots(figsize=(6, 8))
    if scene is not None:
        for (cx, cy), r in zip(scene.hazard_centres, scene.hazard_radii):
            ax.add_patch(plt.Circle((cx, cy), r, color="0.55", alpha=0.7, lw=0))
        ax.plot([], [], "o", color="0.55", label=scene.hazard_label)
        ax.plot(scene.route[:, 0], scene.route[:, 1], "g--", lw=1, label="planned route")
        ax.plot([scene.start[0]], [scene.start[1]], "ks", ms=6, label="start")
        ax.plot([scene.target[0]], [scene.target[1]], "r*", ms=12, label="target")
    ax.plot(truth.xyyaw[:, 0], truth.xyyaw[:, 1], "k", lw=2, label="ground truth")
    for i, (name, track) in enumerate(tracks.items()):
        style = "--" if name.startswith(RERUN_PREFIX) else "-"
        ax.plot(track.xyyaw[:, 0], track.xyyaw[:, 1], style, color=_colour(name, i), lw=1.2, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("X east [m]")
    ax.set_ylabel("Y north [m]")
    ax.set_title("Ground truth and estimated trajectories")
    ax.legend(loc="lower right", fontsize=7)
    paths = [_save(fig, out / "trajectories.png")]

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for i, (name, err) in enumerate(errors.items()):
        style = "--" if name.startswith(RERUN_PREFIX) else "-"
        hours = (err.seconds - t0) / 3600.0
        ax1.plot(hours, err.position, style, color=_colour(name, i), lw=1.0, label=name)
        ax2.plot(hours, np.degrees(err.heading), style, color=_colour(name, i), lw=1.0, label=name)
        track = tracks.get(name)
        if track is not None and track.sigma is not None and len(track.sigma) == len(track.keys) and not name.startswith(RERUN_PREFIX):
            rows = err.track_index
            ax1.plot(hours, 3.0 * track.sigma[rows, 0], ":", color=_colour(name, i), lw=1.0, label=f"{name}: 3 sigma (published)")
            for sign in (1.0, -1.0):
                ax2.plot(hours, sign * 3.0 * np.degrees(track.sigma[rows, 1]), ":", color=_colour(name, i), lw=1.0)
    ax1.set_ylabel("position error [m]")
    ax1.set_title("Estimation error against ground truth")
    if errors:
        ax1.legend(fontsize=7)
    ax2.set_ylabel("heading error [deg]")
    ax2.set_xlabel("time since the first ground truth [h]")
    paths.append(_save(fig, out / "errors.png"))

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for i, (name, track) in enumerate([("ground truth", truth), *tracks.items()]):
        if track.twist is None or len(track.twist) != len(track.keys) or name.startswith(RERUN_PREFIX):
            continue
        hours = (track.seconds - t0) / 3600.0
        colour, width = ("k", 1.5) if track is truth else (_colour(name, i - 1), 0.9)
        ax1.plot(hours, np.hypot(track.twist[:, 0], track.twist[:, 1]) * 3600.0, color=colour, lw=width, label=name)
        ax2.plot(hours, np.degrees(track.twist[:, 2]) * 3600.0, color=colour, lw=width, label=name)
    ax1.set_ylabel("speed [m/h]")
    ax1.set_title("Speed and yaw rate: estimates against the truth")
    ax1.legend(fontsize=7)
    ax2.set_ylabel("yaw rate [deg/h]")
    ax2.set_xlabel("time since the first ground truth [h]")
    paths.append(_save(fig, out / "twist.png"))
    return paths


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write (110 dpi) and close a figure; returns its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- evaluation ------------------------------------------------------------------------------


def default_output_dir(bag: str | os.PathLike[str]) -> Path:
    """``<bag's parent>/<bag name>_eval``: beside the bag, never inside it (a bag directory
    holds only ``metadata.yaml`` and storage files)."""
    bag = Path(bag).resolve()
    return bag.parent / f"{bag.name}_eval"


def _relative(topic: str) -> str:
    return topic.lstrip("/")


def evaluate(
    bag: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    do_rerun: bool = False,
    scenario: str | None = None,
    scene_loader: SceneLoader | None = None,
    soil: str | None = None,
    soil_error: float | None = None,
    initial_pose: tuple[float, float, float] | None = None,
    params: str | os.PathLike[str] | Mapping[str, Any] | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Evaluate ``bag`` into ``out`` (default :func:`default_output_dir`); returns the metrics
    written to ``metrics.json``. ``scene_loader`` (optional) gives the map's hazards and route
    for ``scenario``. Raises :class:`EvaluationError` / :class:`BagError` /
    :class:`ConfigError` for what cannot be evaluated.

    ``initial_pose`` ``None``: the params' ``initial_*`` values (for the rerun). ``params``: the
    node's params file, or parameters already loaded by :func:`node_parameters`."""
    bag = Path(bag)
    if not bag.exists():
        raise EvaluationError(f"{bag}: no such bag directory")
    infos = topic_infos(bag)  # BagError if not a bag
    if GROUND_TRUTH_TOPIC not in infos:
        raise EvaluationError(f"bag {bag} has no {GROUND_TRUTH_TOPIC} topic; it has: {', '.join(sorted(infos)) or 'none'}")
    scene = None
    if figures and scene_loader is not None:
        try:
            scene = scene_loader(scenario)
        except ConfigError as exc:
            if scenario is not None:
                raise EvaluationError(f"--scenario {scenario}: {exc}") from exc
    odom_topics = [t for t, info in infos.items() if info.msgtype == ODOMETRY_TYPE and t != GROUND_TRUTH_TOPIC]
    order = {"/" + t: i for i, t in enumerate(NODE_OUTPUT_TOPICS)}
    odom_topics.sort(key=lambda t: (order.get(t, len(order)), t))

    messages: dict[str, list[Any]] = {t: [] for t in [GROUND_TRUTH_TOPIC, *odom_topics]}
    for topic, _, msg in read_messages(bag, list(messages)):
        messages[topic].append(msg)
    truth = track_from_odometry("ground_truth/odom", messages[GROUND_TRUTH_TOPIC])
    if not truth.keys:
        raise EvaluationError(f"bag {bag}: {GROUND_TRUTH_TOPIC} holds no message")
    # One truth sample per stamp (the first), in stamp order.
    first: dict[tuple[int, int], int] = {}
    for i, k in enumerate(truth.keys):
        first.setdefault(k, i)
    rows = [first[k] for k in sorted(first)]
    truth = Track(truth.name, [truth.keys[i] for i in rows], truth.xyyaw[rows], truth.tum[rows],
                  twist=None if truth.twist is None else truth.twist[rows])

    tracks: dict[str, Track] = {_relative(t): track_from_odometry(_relative(t), messages[t]) for t in odom_topics}
    metrics: dict[str, Any] = {}
    rerun_info: dict[str, Any] = {}
    if do_rerun:
        p = dict(params) if isinstance(params, Mapping) else node_parameters(params)
        if initial_pose is None:
            initial_pose = (float(p["initial_x_m"]), float(p["initial_y_m"]), math.radians(float(p["initial_heading_deg"])))
        est = offline_estimator(bag, infos, soil, soil_error, initial_pose, p)
        diffs: dict[str, Any] = {}
        matched: dict[str, int] = {}
        for topic, estimates in est.outputs.items():
            track = track_from_estimates(RERUN_PREFIX + topic, estimates)
            tracks[RERUN_PREFIX + topic] = track
            if topic in tracks:
                diffs[topic], matched[topic] = max_abs_diff(track, tracks[topic])
        rerun_info = {
            "rerun_vs_recorded_max_abs_diff": diffs,
            "rerun_vs_recorded_samples": matched,
            "rerun_soil": est.soil.name,
            "rerun_initial_pose": list(est.initial_pose),
            "rerun_rejected": dict(sorted(est.rejected.items())),
            "rerun_resets": est.resets,
        }

    errors = {name: match_errors(track, truth) for name, track in tracks.items()}
    for name in tracks:
        metrics[name] = track_metrics(errors[name], truth)
    seconds = truth.seconds
    metrics["ground_truth"] = {
        "distance_m": float(cumulative_distance(truth)[-1]),
        "duration_h": float((seconds[-1] - seconds[0]) / 3600.0),
        "samples": len(truth.keys),
    }
    metrics["bag"] = str(bag)
    metrics.update(rerun_info)

    out = Path(out) if out is not None else default_output_dir(bag)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "metrics.json"]
    files[0].write_text(json.dumps(metrics, indent=2) + "\n")
    write_tum(out / tum_name("ground_truth/odom"), truth)
    files.append(out / tum_name("ground_truth/odom"))
    for name, track in tracks.items():
        write_tum(out / tum_name(name), track)
        files.append(out / tum_name(name))
    if figures:
        files += write_figures(out, truth, tracks, errors, scene)
    metrics["_files"] = [str(f) for f in files]  # not in metrics.json
    return metrics


def _format(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def summary_table(metrics: Mapping[str, Any]) -> str:
    """The printed table: topic, final error, RMSE, % of distance, samples."""
    names = [k for k, v in metrics.items() if isinstance(v, dict) and "final_error_m" in v]
    width = max([len("topic"), *map(len, names)])
    lines = [f"{'topic':<{width}}  {'final [m]':>10}  {'RMSE [m]':>10}  {'% dist':>7}  {'samples':>7}"]
    for name in names:
        m = metrics[name]
        lines.append(
            f"{name:<{width}}  {_format(m['final_error_m'], '10.3f')}  {_format(m['rmse_m'], '10.3f')}  "
            f"{_format(m['error_pct_of_distance'], '7.2f')}  {m['samples']:>7d}"
        )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evaluate",
        description="Localization accuracy of a bag's odometry topics against ground_truth/odom "
        "(metrics.json, trajectories.png, errors.png, TUM files for evo).",
    )
    parser.add_argument("bag", help="rosbag2 directory (MCAP)")
    parser.add_argument("--out", help="output directory (default: <bag>_eval beside the bag)")
    parser.add_argument("--rerun", action="store_true", help="also run the estimators offline on the bag's joint_states + imu/data")
    parser.add_argument("--scenario", help="traverse scenario whose hazards, route and target are drawn (default config/scenarios/reference_traverse.yaml)")
    parser.add_argument("--params", help="the slip_estimator params file (default config/slip_estimator.yaml)")
    parser.add_argument("--soil", help="rerun: assumed soil name (default: the params' soil)")
    parser.add_argument("--soil-error", type=float, help="rerun: relative soil mis-modelling (default: the params' soil_error; 0 with --soil)")
    parser.add_argument("--initial-x-m", type=float, help="rerun: initial east position [m] (default: params)")
    parser.add_argument("--initial-y-m", type=float, help="rerun: initial north position [m] (default: params)")
    parser.add_argument("--initial-heading-deg", type=float, help="rerun: initial heading from east, CCW [deg] (default: params)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return parser


def main(argv: Sequence[str] | None = None, scene_loader: SceneLoader | None = None) -> int:
    """The ``evaluate`` command; returns the exit status (2: bad arguments or bag).
    ``scene_loader`` resolves ``--scenario`` (without one the map shows the tracks only)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    try:
        initial_pose = None
        given = (args.initial_x_m, args.initial_y_m, args.initial_heading_deg)
        # Loaded once (and checked as the node checks it, rerun or not) where anything needs it.
        needed = args.params is not None or args.rerun or any(v is not None for v in given)
        p = node_parameters(args.params) if needed else None
        if any(v is not None for v in given):
            x = args.initial_x_m if args.initial_x_m is not None else float(p["initial_x_m"])
            y = args.initial_y_m if args.initial_y_m is not None else float(p["initial_y_m"])
            h = args.initial_heading_deg if args.initial_heading_deg is not None else float(p["initial_heading_deg"])
            if not all(math.isfinite(v) for v in (x, y, h)):
                raise EvaluationError("the initial pose must be finite")
            initial_pose = (x, y, math.radians(h))
        if args.scenario is not None and scene_loader is None:
            raise EvaluationError("--scenario needs a scenario loader: run the `evaluate` executable")
        if args.soil_error is not None and not -0.9 <= args.soil_error <= 0.9:
            raise EvaluationError(f"--soil-error {args.soil_error}: must be in [-0.9, 0.9]")
        metrics = evaluate(
            args.bag, args.out, do_rerun=args.rerun, scenario=args.scenario, scene_loader=scene_loader, soil=args.soil,
            soil_error=args.soil_error, initial_pose=initial_pose, params=p,
            figures=not args.no_figures,
        )
    except (RoverSlipLocError, OSError) as exc:
        print(f"evaluate: error: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    files = metrics.pop("_files")
    print(summary_table(metrics))
    gt = metrics["ground_truth"]
    print(f"ground truth: {gt['distance_m']:.1f} m in {gt['duration_h']:.2f} h")
    for topic, diff in metrics.get("rerun_vs_recorded_max_abs_diff", {}).items():
        print(f"rerun vs recorded {topic}: max |diff| {_format(diff, '.3g')}")
    print(f"wrote {len(files)} files to {Path(files[0]).parent}: " + ", ".join(Path(f).name for f in files))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
