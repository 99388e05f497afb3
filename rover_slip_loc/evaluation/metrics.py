"""Tracks (stamped poses) from Odometry messages or estimates, matched to the ground truth by stamp:
position and heading errors, RMSE, final error and its share of the distance driven, TUM export."""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rover_slip_loc.estimation.estimators import Estimate
from rover_slip_loc.estimation.inputs import key_from_seconds, seconds_from_key, stamp_key, yaw_from_quaternion


# -- tracks and metrics ----------------------------------------------------------------------


@dataclass
class Track:
    """A trajectory: stamps as (sec, nanosec) keys, pose (n, 3) x, y, yaw and (n, 7) TUM pose."""

    name: str
    keys: list[tuple[int, int]]
    xyyaw: np.ndarray  # (n, 3)
    tum: np.ndarray  # (n, 7): tx ty tz qx qy qz qw
    twist: np.ndarray | None = None  # (n, 3): u, v [m/s], yaw rate [rad/s], where known
    sigma: np.ndarray | None = None  # (n, 2): sqrt(var x + var y) [m], sigma of yaw [rad], where published

    @property
    def seconds(self) -> np.ndarray:
        return np.array([seconds_from_key(k) for k in self.keys])


def track_from_odometry(name: str, messages: Iterable[Any]) -> Track:
    """A :class:`Track` of rosbags ``nav_msgs/Odometry`` messages (in the given order)."""
    keys, poses, tum, twist, sigma = [], [], [], [], []
    for msg in messages:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        keys.append(stamp_key(msg))
        poses.append((p.x, p.y, yaw_from_quaternion(q)))
        tum.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
        t = msg.twist.twist
        twist.append((t.linear.x, t.linear.y, t.angular.z))
        cov = np.asarray(msg.pose.covariance, dtype=float)  # 6x6 row-major, REP 105 order
        sigma.append((math.sqrt(max(cov[0] + cov[7], 0.0)), math.sqrt(max(cov[35], 0.0))) if cov.size == 36 else (0.0, 0.0))
    return Track(name, keys, np.array(poses, dtype=float).reshape(-1, 3), np.array(tum, dtype=float).reshape(-1, 7),
                 np.array(twist, dtype=float).reshape(-1, 3), np.array(sigma, dtype=float).reshape(-1, 2))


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
    track_index: np.ndarray  # (n,) row of the track itself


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
        track_index=est_i,
    )


def cumulative_distance(truth: Track) -> np.ndarray:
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
    distance = float(cumulative_distance(truth)[errors.truth_index[-1]])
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


