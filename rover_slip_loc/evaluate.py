"""``evaluate``: localization accuracy of a recorded bag against its ground truth.

Offline, without middleware: reads the rosbag2 directory with :mod:`rover_slip_loc.bag`
(rosbags), never imports rclpy or :mod:`rover_slip_loc.nodes`.

* Every ``nav_msgs/msg/Odometry`` topic of the bag except ``/ground_truth/odom`` (normally the
  ``slip_estimator`` node's ``odometry/slip_corrected`` and ``odometry/wheel_imu``) is matched
  to ``/ground_truth/odom`` by header stamp; position and heading errors, RMSE and the final
  error as a percentage of the distance driven go to ``metrics.json``, with the figures
  ``trajectories.png`` and ``errors.png`` and a TUM trajectory per topic (for ``evo``).
* ``--rerun`` (or :func:`rerun`) runs :class:`DeadReckoning` and
  :class:`SlipCorrectedOdometry` straight from the bag's ``joint_states`` and ``imu/data``,
  feeding them exactly as the node does (:class:`OfflineSlipEstimator` over the node's own
  :class:`~rover_slip_loc.measurement_stream.MeasurementStream`: the same input checks,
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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rover_slip_loc.bag import read_messages, topic_infos
from rover_slip_loc.config import Rover, Soil, load_rover, load_soil, load_yaml
from rover_slip_loc.errors import ConfigError, RoverSlipLocError
from rover_slip_loc.estimators import Estimate
from rover_slip_loc import measurement_stream as stream
from rover_slip_loc.measurement_stream import ESTIMATOR_DEFAULTS, MeasurementStream, soil_from_parameters
from rover_slip_loc.resources import config_path
from rover_slip_loc.ros_conversions import stamp_key, yaw_from_quaternion

# -- topics (bag names are absolute; the node's are relative to its namespace) ----------------

GROUND_TRUTH_TOPIC = "/ground_truth/odom"
JOINT_TOPIC = "/" + stream.JOINT_TOPIC  # as recorded: absolute names
IMU_TOPIC = "/" + stream.IMU_TOPIC
SLIP_ODOM_TOPIC = stream.SLIP_ODOM_TOPIC
DR_ODOM_TOPIC = stream.DR_ODOM_TOPIC
NODE_OUTPUT_TOPICS = (SLIP_ODOM_TOPIC, DR_ODOM_TOPIC)
"""Keys of :func:`rerun`'s result: the node's output topic names."""
RERUN_PREFIX = "rerun/"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"


EXIT_OK = 0
EXIT_USAGE = 2


class EvaluationError(RoverSlipLocError):
    """The bag or an argument cannot be evaluated (the CLI prints it and exits 2)."""


# -- node parameters -------------------------------------------------------------------------


def node_parameters(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The ``slip_estimator`` parameters: :data:`ESTIMATOR_DEFAULTS` updated by the node's params
    file (``path``, default ``config/slip_estimator.yaml`` if it exists).

    The file is a ROS 2 params file: ``slip_estimator`` (or ``/slip_estimator``, ``/**``) ->
    ``ros__parameters`` -> values."""
    params = dict(ESTIMATOR_DEFAULTS)
    if path is None:
        try:
            candidate = config_path("slip_estimator.yaml")
        except ConfigError:
            return params
        if not candidate.is_file():
            return params
        path = candidate
    path = Path(path)
    data = load_yaml(path)
    for key in ("slip_estimator", "/slip_estimator", "/**"):
        section = data.get(key)
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            params.update(section["ros__parameters"])
            return params
    raise ConfigError(f"{path}: no slip_estimator.ros__parameters mapping")


# -- stamps (a message's (sec, nanosec) key: ros_conversions.stamp_key) ----------------------------------------------------------------------------------


def seconds_from_key(key: tuple[int, int]) -> float:
    """A ``(sec, nanosec)`` stamp as seconds, computed as the node does."""
    return float(key[0]) + 1e-9 * float(key[1])


def key_from_seconds(seconds: float) -> tuple[int, int]:
    """Seconds as the ``(sec, nanosec)`` the node stamps its outputs with."""
    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return sec, nanosec


# -- the node's input handling, without middleware --------------------------------------------


class OfflineSlipEstimator:
    """The ``slip_estimator`` node's input handling without ROS: feed it the bag's
    ``joint_states`` and ``imu/data`` messages in bag order (:meth:`receive`); the estimates
    the node would publish collect in :attr:`outputs` (keyed by the node's topics), rejected
    inputs in :attr:`rejected` (the node's reasons, those that occurred)."""

    def __init__(
        self,
        rover: Rover,
        soil: Soil,
        initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        **stream_options: Any,
    ) -> None:
        """``stream_options``: ``loop_reset_threshold_s`` and ``max_pending`` of the
        :class:`~rover_slip_loc.measurement_stream.MeasurementStream` (default: the node's)."""
        self.stream = MeasurementStream(rover, soil, initial_pose, **stream_options)
        self.soil = self.stream.soil
        self.initial_pose = self.stream.initial_pose
        self.outputs: dict[str, list[Estimate]] = {t: [] for t in NODE_OUTPUT_TOPICS}
        self._add = {JOINT_TOPIC: self.stream.add_joint_state, IMU_TOPIC: self.stream.add_imu}

    @property
    def rejected(self) -> dict[str, int]:
        """Reason -> count of the rejections that occurred."""
        return {reason: n for reason, n in self.stream.rejected.items() if n}

    @property
    def resets(self) -> int:
        """How many times the estimators were reset."""
        return self.stream.counts["resets"]

    def receive(self, topic: str, msg: Any) -> None:
        """One ``/joint_states`` or ``/imu/data`` message (other topics are ignored)."""
        add = self._add.get(topic)
        if add is None:
            return
        estimates = add(msg).estimates
        if estimates is not None:
            self.outputs[SLIP_ODOM_TOPIC].append(estimates[0])
            self.outputs[DR_ODOM_TOPIC].append(estimates[1])


def _offline_estimator(
    bag_path: str | os.PathLike[str],
    topics: Iterable[str],
    soil: Soil | str | None,
    soil_error: float | None,
    initial_pose: tuple[float, float, float],
    params: Mapping[str, Any],
) -> OfflineSlipEstimator:
    """Run the bag (whose topics are ``topics``) through an :class:`OfflineSlipEstimator` set
    up from the node's parameters ``params`` (:func:`node_parameters`) and the overrides."""
    p = dict(params)
    if soil is None:
        if soil_error is not None:
            p["soil_error"] = soil_error
        assumed = soil_from_parameters(p)
    else:
        assumed = load_soil(soil) if isinstance(soil, str) else soil
        if soil_error:
            assumed = assumed.scaled(float(soil_error))
    est = OfflineSlipEstimator(
        load_rover(), assumed, initial_pose,
        loop_reset_threshold_s=float(p["loop_reset_threshold_s"]), max_pending=int(p["max_pending"]),
    )
    present = set(topics)
    missing = [t for t in (JOINT_TOPIC, IMU_TOPIC) if t not in present]
    if missing:
        raise EvaluationError(f"bag {bag_path} has no {' and no '.join(missing)} topic: nothing to rerun")
    for topic, _, msg in read_messages(bag_path, [JOINT_TOPIC, IMU_TOPIC]):
        est.receive(topic, msg)
    return est


def rerun(
    bag_path: str | os.PathLike[str],
    *,
    soil: Soil | str | None = None,
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    soil_error: float | None = None,
    params: str | os.PathLike[str] | None = None,
) -> dict[str, list[Estimate]]:
    """The estimates the ``slip_estimator`` node publishes for the bag's ``joint_states`` and
    ``imu/data``, computed offline in bag order: ``{"odometry/slip_corrected": [...],
    "odometry/wheel_imu": [...]}`` (one :class:`Estimate` per published message).

    Args:
        soil: the assumed soil (a :class:`Soil` or a name of ``config/soils.yaml``); ``None``:
            the node's params (``params`` file, default ``config/slip_estimator.yaml``, else
            the node's defaults), including their ``soil_error``.
        initial_pose: (x [m], y [m], heading [rad]), as the node's ``initial_*`` parameters.
        soil_error: mis-models the soil (:meth:`Soil.scaled`); ``None``: the params' value
            when ``soil`` is ``None``, else 0.
        params: the node's params file (for the soil and ``loop_reset_threshold_s``,
            ``max_pending``).
    """
    p = node_parameters(params)
    est = _offline_estimator(bag_path, topic_infos(bag_path), soil, soil_error, initial_pose, p)
    return {topic: list(estimates) for topic, estimates in est.outputs.items()}


# -- tracks and metrics ----------------------------------------------------------------------


@dataclass
class Track:
    """A trajectory: stamps as (sec, nanosec) keys, pose (n, 3) x, y, yaw and (n, 7) TUM pose."""

    name: str
    keys: list[tuple[int, int]]
    xyyaw: np.ndarray  # (n, 3)
    tum: np.ndarray  # (n, 7): tx ty tz qx qy qz qw

    @property
    def seconds(self) -> np.ndarray:
        return np.array([seconds_from_key(k) for k in self.keys])


def track_from_odometry(name: str, messages: Iterable[Any]) -> Track:
    """A :class:`Track` of rosbags ``nav_msgs/Odometry`` messages (in the given order)."""
    keys, poses, tum = [], [], []
    for msg in messages:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        keys.append(stamp_key(msg))
        poses.append((p.x, p.y, yaw_from_quaternion(q)))
        tum.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    return Track(name, keys, np.array(poses, dtype=float).reshape(-1, 3), np.array(tum, dtype=float).reshape(-1, 7))


def track_from_estimates(name: str, estimates: Sequence[Estimate]) -> Track:
    """A :class:`Track` of estimates (stamped as the node stamps its odometry)."""
    keys = [key_from_seconds(e.stamp) for e in estimates]
    poses = np.array([(e.x, e.y, e.psi) for e in estimates], dtype=float).reshape(-1, 3)
    tum = np.array([(e.x, e.y, 0.0, 0.0, 0.0, math.sin(0.5 * e.psi), math.cos(0.5 * e.psi)) for e in estimates], dtype=float).reshape(-1, 7)
    return Track(name, keys, poses, tum)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(angle), np.cos(angle))


@dataclass
class Errors:
    """Errors of a track at its samples matched to the truth."""

    seconds: np.ndarray  # (n,) stamps [s]
    position: np.ndarray  # (n,) [m]
    heading: np.ndarray  # (n,) estimate - truth, wrapped [rad]
    truth_index: np.ndarray  # (n,) row of the truth track


def _matched_rows(track: Track, other: Track) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``track`` whose stamp ``other`` has (in order), and the rows of ``other`` they
    match (of a stamp ``other`` repeats: its last row)."""
    where = {k: i for i, k in enumerate(other.keys)}
    rows = [(i, where[k]) for i, k in enumerate(track.keys) if k in where]
    return np.array([r[0] for r in rows], dtype=int), np.array([r[1] for r in rows], dtype=int)


def match_errors(track: Track, truth: Track) -> Errors:
    """Errors at the track's samples whose stamp the truth has (in the track's order)."""
    est_i, tru_i = _matched_rows(track, truth)
    e, t = track.xyyaw[est_i], truth.xyyaw[tru_i]
    return Errors(
        seconds=track.seconds[est_i] if len(est_i) else np.zeros(0),
        position=np.hypot(e[:, 0] - t[:, 0], e[:, 1] - t[:, 1]),
        heading=_wrap(e[:, 2] - t[:, 2]),
        truth_index=tru_i,
    )


def _cumulative_distance(truth: Track) -> np.ndarray:
    steps = np.hypot(np.diff(truth.xyyaw[:, 0]), np.diff(truth.xyyaw[:, 1]))
    return np.concatenate([[0.0], np.cumsum(steps)])


def track_metrics(errors: Errors, truth: Track) -> dict[str, Any]:
    """``final_error_m``, ``rmse_m``, ``final_heading_error_deg`` (estimate - truth, wrapped),
    ``error_pct_of_distance`` (final error / truth distance up to that sample) and ``samples``;
    ``None`` values when no sample matches."""
    n = len(errors.position)
    if n == 0:
        return {"final_error_m": None, "rmse_m": None, "final_heading_error_deg": None, "error_pct_of_distance": None, "samples": 0}
    final = float(errors.position[-1])
    distance = float(_cumulative_distance(truth)[errors.truth_index[-1]])
    return {
        "final_error_m": final,
        "rmse_m": float(np.sqrt(np.mean(errors.position**2))),
        "final_heading_error_deg": float(np.degrees(errors.heading[-1])),
        "error_pct_of_distance": 100.0 * final / distance if distance > 0.0 else None,
        "samples": n,
    }


def max_abs_diff(a: Track, b: Track) -> tuple[float | None, int]:
    """max over the stamps both tracks hold of max(|dx|, |dy|, |dyaw| wrapped), and how many
    stamps matched (a stamp repeated in a track: its last sample)."""
    ia, ib = _matched_rows(a, b)
    if not len(ia):
        return None, 0
    d = a.xyyaw[ia] - b.xyyaw[ib]
    d[:, 2] = _wrap(d[:, 2])
    return float(np.max(np.abs(d))), len(ia)


def tum_name(topic: str) -> str:
    """``odometry/slip_corrected`` -> ``odometry_slip_corrected.tum``."""
    return topic.strip("/").replace("/", "_") + ".tum"


def write_tum(path: Path, track: Track) -> None:
    """TUM trajectory: ``timestamp tx ty tz qx qy qz qw``, timestamp [s] from the header stamp."""
    with path.open("w") as f:
        for (sec, nsec), row in zip(track.keys, track.tum):
            f.write(f"{sec}.{nsec:09d} " + " ".join(repr(float(v)) for v in row) + "\n")


# -- figures ---------------------------------------------------------------------------------

_COLOURS = {SLIP_ODOM_TOPIC: "tab:blue", DR_ODOM_TOPIC: "tab:red"}


def _colour(name: str, i: int) -> str:
    base = name[len(RERUN_PREFIX):] if name.startswith(RERUN_PREFIX) else name
    return _COLOURS.get(base, f"C{(i + 2) % 10}")


def load_scene(scenario: str | os.PathLike[str] | None) -> tuple[Any, Any, np.ndarray] | None:
    """(TraverseConfig, Hazards, planned route) of a traverse scenario, for the map."""
    from rover_sim.traverse import TraverseConfig, make_hazards, planned_route

    cfg = TraverseConfig.load(scenario)
    route = planned_route(cfg, load_rover())
    return cfg, make_hazards(cfg, route), route


def write_figures(out: Path, truth: Track, tracks: Mapping[str, Track], errors: Mapping[str, Errors], scene) -> list[Path]:
    """``trajectories.png`` (map) and ``errors.png`` (errors over time) into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = float(truth.seconds[0]) if truth.keys else 0.0
    fig, ax = plt.subplots(figsize=(6, 8))
    if scene is not None:
        cfg, hazards, route = scene
        for (cx, cy), r in zip(hazards.centres, hazards.radii):
            ax.add_patch(plt.Circle((cx, cy), r, color="0.55", alpha=0.7, lw=0))
        ax.plot([], [], "o", color="0.55", label=f"hazards (seed {hazards.seed})")
        ax.plot(route[:, 0], route[:, 1], "g--", lw=1, label="planned route")
        ax.plot([cfg.start[0]], [cfg.start[1]], "ks", ms=6, label="start")
        ax.plot([cfg.target[0]], [cfg.target[1]], "r*", ms=12, label="target")
    ax.plot(truth.xyyaw[:, 0], truth.xyyaw[:, 1], "k", lw=2, label="ground truth")
    for i, (name, track) in enumerate(tracks.items()):
        style = "--" if name.startswith(RERUN_PREFIX) else "-"
        ax.plot(track.xyyaw[:, 0], track.xyyaw[:, 1], style, color=_colour(name, i), lw=1.2, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("X east [m]")
    ax.set_ylabel("Y north [m]")
    ax.set_title("Ground truth and estimated trajectories")
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    paths = [out / "trajectories.png"]
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for i, (name, err) in enumerate(errors.items()):
        style = "--" if name.startswith(RERUN_PREFIX) else "-"
        hours = (err.seconds - t0) / 3600.0
        ax1.plot(hours, err.position, style, color=_colour(name, i), lw=1.0, label=name)
        ax2.plot(hours, np.degrees(err.heading), style, color=_colour(name, i), lw=1.0, label=name)
    ax1.set_ylabel("position error [m]")
    ax1.set_title("Estimation error against ground truth")
    if errors:
        ax1.legend(fontsize=7)
    ax2.set_ylabel("heading error [deg]")
    ax2.set_xlabel("time since the first ground truth [h]")
    fig.tight_layout()
    paths.append(out / "errors.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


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
    scenario: str | os.PathLike[str] | None = None,
    soil: str | None = None,
    soil_error: float | None = None,
    initial_pose: tuple[float, float, float] | None = None,
    params: str | os.PathLike[str] | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Evaluate ``bag`` into ``out`` (default :func:`default_output_dir`); returns the metrics
    written to ``metrics.json``. Raises :class:`EvaluationError` / :class:`BagError` /
    :class:`ConfigError` for what cannot be evaluated.

    ``initial_pose`` ``None``: the params' ``initial_*`` values (for the rerun)."""
    bag = Path(bag)
    if not bag.exists():
        raise EvaluationError(f"{bag}: no such bag directory")
    infos = topic_infos(bag)  # BagError if not a bag
    if GROUND_TRUTH_TOPIC not in infos:
        raise EvaluationError(f"bag {bag} has no {GROUND_TRUTH_TOPIC} topic; it has: {', '.join(sorted(infos)) or 'none'}")
    scene = None
    if figures:
        try:
            scene = load_scene(scenario)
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
    truth = Track(truth.name, [truth.keys[i] for i in rows], truth.xyyaw[rows], truth.tum[rows])

    tracks: dict[str, Track] = {_relative(t): track_from_odometry(_relative(t), messages[t]) for t in odom_topics}
    metrics: dict[str, Any] = {}
    rerun_info: dict[str, Any] = {}
    if do_rerun:
        p = node_parameters(params)
        if initial_pose is None:
            initial_pose = (float(p["initial_x_m"]), float(p["initial_y_m"]), math.radians(float(p["initial_heading_deg"])))
        est = _offline_estimator(bag, infos, soil, soil_error, initial_pose, p)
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
        "distance_m": float(_cumulative_distance(truth)[-1]),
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


def main(argv: Sequence[str] | None = None) -> int:
    """The ``evaluate`` command; returns the exit status (2: bad arguments or bag)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    try:
        initial_pose = None
        given = (args.initial_x_m, args.initial_y_m, args.initial_heading_deg)
        if any(v is not None for v in given):
            p = node_parameters(args.params)
            x = args.initial_x_m if args.initial_x_m is not None else float(p["initial_x_m"])
            y = args.initial_y_m if args.initial_y_m is not None else float(p["initial_y_m"])
            h = args.initial_heading_deg if args.initial_heading_deg is not None else float(p["initial_heading_deg"])
            if not all(math.isfinite(v) for v in (x, y, h)):
                raise EvaluationError("the initial pose must be finite")
            initial_pose = (x, y, math.radians(h))
        if args.soil_error is not None and not -0.9 <= args.soil_error <= 0.9:
            raise EvaluationError(f"--soil-error {args.soil_error}: must be in [-0.9, 0.9]")
        metrics = evaluate(
            args.bag, args.out, do_rerun=args.rerun, scenario=args.scenario, soil=args.soil,
            soil_error=args.soil_error, initial_pose=initial_pose, params=args.params,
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
