"""Figures of the traversability study, in the spirit of the paper's Figs. 3–9 (matplotlib, Agg).

Every figure is readable on its own: a title saying what it shows, axis labels with units,
legends. Times are plotted in hours, speeds in m/h, angles in degrees (the paper's units).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rover_slip_loc.physics.config import MH, WHEEL_NAMES, Rover  # noqa: E402
from rover_sim.studies.traversability import DriveRun, TrafficabilityLimit, ackermann_reference, loop_differences  # noqa: E402

DPI = 110
SOIL_COLOURS = {"cloddy": "tab:brown", "mixed": "tab:olive", "drift": "tab:orange", "hard": "tab:gray"}


def _colour(run_or_soil: DriveRun | str, index: int) -> str:
    soil = run_or_soil if isinstance(run_or_soil, str) else run_or_soil.scenario.soil
    return SOIL_COLOURS.get(soil, f"C{index % 10}")


def _hours(run: DriveRun) -> np.ndarray:
    return run.trajectory.t / 3600.0


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _steer_text(run: DriveRun) -> str:
    s = run.scenario
    wheels = "front wheels" if s.steering_mode == "front" else "front and rear wheels (opposite)"
    if s.steered_axles == "all":
        wheels = "all six wheels (Ackermann about the " + ("rear-axle" if s.steering_mode == "front" else "mid") + " centre)"
    return f"{wheels} at {math.degrees(s.steer):g}°, {s.vehicle_model} model"


def _speed_text(run: DriveRun) -> str:
    speed = run.scenario.speed
    if speed.mode == "pd":
        return f"PD speed control, Vd = {speed.target_speed / MH:g} m/h"
    return f"open loop, commanded speed {speed.commanded_speed / MH:g} m/h"


def loop_paths(run: DriveRun, rover: Rover, path: Path) -> Path:
    """Paper Fig. 3: the dynamic model's path against the kinematic bicycle model's."""
    s = run.scenario
    traj = run.trajectory
    fig, ax = plt.subplots(figsize=(7, 6.5))
    ax.plot(run.kinematic[:, 0], run.kinematic[:, 1], "k--", lw=1.5, label="kinematic bicycle model")
    no_slip = ackermann_reference(s, rover, traj.t)
    ax.plot(no_slip[:, 0], no_slip[:, 1], ":", color="tab:blue", lw=1.2, label="centre of mass without slip (geometry only)")
    ax.plot(traj.x, traj.y, "-", color=_colour(run, 0), lw=2, label=f"dynamic model ({s.soil} soil)")
    ax.plot([s.x0], [s.y0], "go", label="start")
    ax.plot([traj.x[-1]], [traj.y[-1]], "s", color=_colour(run, 0), label=f"dynamic end, t = {traj.t[-1] / 3600:.2f} h")
    ax.plot([run.kinematic[-1, 0]], [run.kinematic[-1, 1]], "ks", mfc="none", label="kinematic end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X (east) [m]")
    ax.set_ylabel("Y (north) [m]")
    ax.set_title(f"Loop on flat {s.soil} soil, {_steer_text(run)}, {_speed_text(run)}:\ndynamic against kinematic path ({traj.t[-1] / 3600:.2f} h)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return _save(fig, path)


def loop_difference_plot(run: DriveRun, path: Path) -> Path:
    """Paper Fig. 4: dX, dY, dpsi (dynamic minus kinematic) over time."""
    dx, dy, dpsi = loop_differences(run)
    hours = _hours(run)
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, values, label in zip(axes, (dx, dy, np.degrees(dpsi)), ("dX [m]", "dY [m]", "dψ [deg]")):
        ax.plot(hours, values, color=_colour(run, 0), lw=1.8)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.annotate(f"end: {values[-1]:+.3f}", xy=(hours[-1], values[-1]), xytext=(-90, 10), textcoords="offset points", fontsize=8)
    axes[-1].set_xlabel("time [h]")
    s = run.scenario
    axes[0].set_title(f"Dynamic minus kinematic pose on flat {s.soil} soil, {_steer_text(run)}\n"
                      f"({_speed_text(run)}; X east, Y north, ψ heading)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def paths_3d(runs: Sequence[DriveRun], path: Path, title: str) -> Path:
    """Paper Figs. 5–6: the paths on the inclined plane in 3D, height Z = Y sin(i)."""
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    for k, run in enumerate(runs):
        traj = run.trajectory
        z = traj.y * math.sin(traj.slope)
        ax.plot(traj.x, traj.y, z, color=_colour(run, k), lw=1.6, label=f"{run.scenario.soil} soil")
        ax.scatter([traj.x[-1]], [traj.y[-1]], [z[-1]], color=_colour(run, k), marker="s", s=25)
    first = runs[0].scenario
    ax.scatter([first.x0], [first.y0], [first.y0 * math.sin(first.slope)], color="green", s=40, label="start (heading uphill)")
    ax.set_xlabel("X (east, across the slope) [m]")
    ax.set_ylabel("Y (north, up the slope) [m]")
    ax.set_zlabel("height Z = Y sin i [m] (scale exaggerated)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return _save(fig, path)


def paths_2d(runs: Sequence[DriveRun], path: Path, title: str) -> Path:
    """The paths in the plane (for flat ground, where a 3D view adds nothing)."""
    fig, ax = plt.subplots(figsize=(7, 6.5))
    for k, run in enumerate(runs):
        traj = run.trajectory
        ax.plot(traj.x, traj.y, color=_colour(run, k), lw=1.6, label=f"{run.scenario.soil} soil")
        if run.kinematic is not None:
            ax.plot(run.kinematic[:, 0], run.kinematic[:, 1], "k--", lw=1, label="kinematic bicycle model")
    ax.plot([runs[0].scenario.x0], [runs[0].scenario.y0], "go", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X (east) [m]")
    ax.set_ylabel("Y (north) [m]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def speeds(runs: Sequence[DriveRun], rover: Rover, path: Path, title: str) -> Path:
    """Paper Fig. 7: ground speed, commanded speed Vbar = Omega R and v_max over time, per run."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.4 * len(runs) + 1.0), sharex=True, squeeze=False)
    v_max_mh = rover.v_max / MH
    for k, (ax, run) in enumerate(zip(axes[:, 0], runs)):
        traj = run.trajectory
        hours = _hours(run)
        ax.plot(hours, traj.speed / MH, color=_colour(run, k), lw=1.6, label="ground speed V = |(u, v)|")
        ax.step(hours, traj.commanded_speed / MH, where="post", color="tab:blue", lw=1.2, ls="--", label="commanded speed V̄ = ΩR")
        ax.axhline(v_max_mh, color="tab:red", lw=1.2, ls=":", label=f"v_max = {v_max_mh:g} m/h")
        if run.scenario.speed.mode == "pd":
            ax.axhline(run.scenario.speed.target_speed / MH, color="0.5", lw=0.8, label="target Vd")
        ax.set_ylim(0.0, 1.1 * v_max_mh)
        ax.set_ylabel("speed [m/h]")
        ax.set_title(f"{run.scenario.soil} soil", fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right", ncol=2)
    axes[-1, 0].set_xlabel("time [h]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def slips(runs: Sequence[DriveRun], path: Path, title: str) -> Path:
    """Paper Figs. 8–9: longitudinal slip (Eq. 5) of each wheel over time, per run."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.4 * len(runs) + 1.0), sharex=True, squeeze=False)
    low = min(float(np.min(r.trajectory.slip)) for r in runs)
    high = max(float(np.max(r.trajectory.slip)) for r in runs)
    pad = 0.05 * max(high - low, 1e-3)
    for ax, run in zip(axes[:, 0], runs):
        traj = run.trajectory
        hours = _hours(run)
        for w, name in enumerate(WHEEL_NAMES):
            ax.plot(hours, traj.slip[:, w], lw=1.0, color=f"C{w}", label=f"wheel {name}")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylim(low - pad, high + pad)
        ax.set_ylabel("slip s [-]")
        ax.set_title(f"{run.scenario.soil} soil (max {np.max(traj.slip):.3f}, min {np.min(traj.slip):.3f})", fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=6, loc="upper right")
    axes[-1, 0].set_xlabel("time [h]  (1 = front, 3 = rear axle; L = left, R = right; s > 0 driving, s < 0 braking)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def trafficability(limits: Sequence[TrafficabilityLimit], path: Path, target_speed: float) -> Path:
    """Scenario 3: steady straight-uphill slip against slope per soil, the threshold and limits."""
    fig, ax = plt.subplots(figsize=(8, 5.5))
    threshold = limits[0].threshold
    for k, limit in enumerate(limits):
        slope = np.degrees([s.slope for s in limit.sweep])
        slip = np.array([s.slip if s.balanced else np.nan for s in limit.sweep])
        colour = _colour(limit.soil, k)
        ax.plot(slope, slip, "o-", ms=3, color=colour, label=f"{limit.soil}: limit {math.degrees(limit.limit):.2f}°")
        ax.axvline(math.degrees(limit.limit), color=colour, ls="--", lw=1)
    ax.axhline(threshold, color="tab:red", ls=":", lw=1.5, label=f"slip threshold {threshold:g}")
    ax.set_ylim(0.0, 1.05)
    ax.set_xlabel("slope i [deg] (straight uphill)")
    ax.set_ylabel("steady slip s [-]")
    ax.set_title(f"Trafficability: steady uphill slip under the speed loop (Vd = {target_speed / MH:g} m/h,\n"
                 "held at v_max when V < Vd); no point = no balance (the rover slides back)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return _save(fig, path)
