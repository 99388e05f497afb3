"""Figures of the localization study, in the spirit of the paper's Figs. 10–16; on a terrain
world, fig10 is the world (:func:`world_figure`)."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rover_slip_loc.physics.config import MH, load_rover  # noqa: E402
from rover_sim.studies.localization_metrics import heading_error_by_segment, nees_band  # noqa: E402
from rover_sim.world.sensors import SensorNoise, sample_measurements  # noqa: E402
from rover_sim.world.traverse import TraverseConfig, TraverseRun  # noqa: E402
from rover_sim.world.world_traverse import WorldRun  # noqa: E402

LABELS = {"dead_reckoning": "gyro dead reckoning (WO + gyro)", "steering_odometry": "steering odometry (WO + steering)",
          "slip_corrected": "model-based slip correction", "soil_map": "slip correction, soil bank on the soil map"}
SOIL_COLOURS = {"drift": "tab:orange", "mixed": "tab:olive", "cloddy": "tab:brown", "hard": "tab:gray"}
COLOURS = {"dead_reckoning": "tab:red", "steering_odometry": "tab:orange", "slip_corrected": "tab:blue", "soil_map": "tab:green"}


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _hazard_map(ax, truth: TraverseRun) -> None:
    for (cx, cy), r in zip(truth.hazards.centres, truth.hazards.radii):
        ax.add_patch(plt.Circle((cx, cy), r, color="0.55", alpha=0.7, lw=0))
    ax.plot([], [], "o", color="0.55", label=f"hazards (seed {truth.hazards.seed})")
    ax.set_aspect("equal")
    ax.set_xlabel("X east [m]")
    ax.set_ylabel("Y north [m]")


def _traverse_figure(path: Path, truth: TraverseRun) -> Path:
    """Paper Fig. 10: the reference traverse (or a ``--scenario``'s) among its hazards."""
    tr = truth.trajectory
    fig, ax = plt.subplots(figsize=(6, 8))
    _hazard_map(ax, truth)
    (sx, sy, _), (tx, ty) = truth.config.start, truth.config.target
    ax.plot([sx, tx], [sy, ty], "k:", label="shortest path")
    ax.plot(truth.route[:, 0], truth.route[:, 1], "g--", lw=1, label="planned route")
    ax.plot(tr.x, tr.y, "k", lw=1.5, label="rover (truth)")
    ax.plot([tx], [ty], "r*", ms=12, label="target")
    reference = TraverseConfig.load()
    name = "Reference traverse" if replace(truth.config, vehicle_model=reference.vehicle_model) == reference else "Traverse"
    ax.set_title(f"{name}: {tr.distance:.0f} m in {tr.t[-1] / 3600:.1f} h, {truth.config.soil} soil")
    ax.legend(loc="lower right", fontsize=8)
    _save(fig, path)
    return path


def world_figure(path: Path, truth: WorldRun, run=None) -> Path:
    """The world: soil classes as an image, height contours, hazards, the planned route, the
    truth track and (``run``: one seed's) the estimated tracks."""
    world, tr = truth.world, truth.trajectory
    x_min, x_max, y_min, y_max = world.extent
    ny, nx = world.shape
    width = 11.0 if (x_max - x_min) >= (y_max - y_min) else 7.0
    fig, ax = plt.subplots(figsize=(width, width * (y_max - y_min) / (x_max - x_min) + 1.6))
    colours = [SOIL_COLOURS.get(name, f"C{i}") for i, name in enumerate(world.class_names)]
    from matplotlib.colors import ListedColormap  # noqa: PLC0415

    ax.imshow(world.soil_grid, origin="lower", extent=world.extent, cmap=ListedColormap(colours), vmin=-0.5,
              vmax=len(colours) - 0.5, alpha=0.45, interpolation="nearest")
    for name, colour in zip(world.class_names, colours):
        ax.add_patch(plt.Rectangle((0, 0), 0, 0, color=colour, alpha=0.45, label=f"soil: {name}"))
    if world.max_slope > 0.0:
        xs = np.linspace(x_min, x_max, 2 * nx)
        ys = np.linspace(y_min, y_max, 2 * ny)
        gx, gy = np.meshgrid(xs, ys)
        contours = ax.contour(xs, ys, world.height(gx, gy), levels=12, colors="0.25", linewidths=0.6)
        ax.clabel(contours, fontsize=6, fmt="%.0f m")
    for (cx, cy), r in zip(world.hazards.centres, world.hazards.radii):
        ax.add_patch(plt.Circle((cx, cy), r, color="0.3", alpha=0.8, lw=0))
    if len(world.hazards.radii):
        ax.plot([], [], "o", color="0.3", label=f"hazards (seed {world.seed})")
    route = world.route
    ax.plot(route[:, 0], route[:, 1], "g--", lw=1, marker="o", ms=3, label="planned route (waypoints)")
    ax.plot(tr.x, tr.y, "k", lw=1.8, label="rover (truth)")
    if run is not None:
        for method, track in run.tracks.items():
            ax.plot(track[:, 1], track[:, 2], color=COLOURS.get(method), lw=1.1, label=f"{LABELS.get(method, method)} (seed {run.seed})")
    ax.plot(*world.target, "r*", ms=12, label="target")
    ax.set_xlim(x_min, x_max)
    ax.set_ylim(y_min, y_max)
    ax.set_aspect("equal")
    ax.set_xlabel("X east [m]")
    ax.set_ylabel("Y north [m]")
    ax.set_title(f"World {world.name} (seed {world.seed}): {tr.distance:.0f} m in {tr.t[-1] / 3600:.1f} h, slopes up to "
                 f"{np.degrees(world.max_slope):.0f}° (height contours)")
    ax.legend(loc="upper left", fontsize=7, ncol=2, framealpha=0.8)
    _save(fig, path)
    return path


def write_figures(out: Path, truth: TraverseRun | WorldRun, runs, mismodel, noise: SensorNoise) -> list[Path]:
    """Write the PNGs into ``out`` and return their paths."""
    rover = load_rover()
    tr = truth.trajectory
    hours = tr.t / 3600.0
    first = runs[0]
    paths: list[Path] = []
    if isinstance(truth, WorldRun):
        paths.append(world_figure(out / "fig10_world.png", truth, first))
    else:
        paths.append(_traverse_figure(out / "fig10_traverse.png", truth))

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(hours, tr.speed / MH, label="speed V (truth)")
    ax.plot(hours, tr.commanded_speed / MH, label="commanded speed Vbar = Omega R")
    ax.axhline(rover.v_max / MH, color="k", ls="--", lw=1, label="v_max")
    ax.set_xlabel("time [h]")
    ax.set_ylabel("speed [m/h]")
    ax.set_title("Traverse: speed against time")
    ax.legend(fontsize=8)
    paths.append(out / "fig11_speed.png")
    _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(hours, np.degrees(tr.steer[:, 1]))
    ax.set_xlabel("time [h]")
    ax.set_ylabel("steering angle [deg]")
    ax.set_title("Traverse: steering angle of wheel 1R (front right)")
    paths.append(out / "fig12_steering_1R.png")
    _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(6, 8))
    _hazard_map(ax, truth)
    ax.plot(tr.x, tr.y, "k", lw=2, label="truth")
    for method, track in first.tracks.items():
        ax.plot(track[:, 1], track[:, 2], color=COLOURS[method], lw=1.2, label=LABELS[method])
    ax.set_title(f"Truth and estimated trajectories (noise seed {first.seed})")
    ax.legend(loc="lower right", fontsize=8)
    paths.append(out / "fig13_trajectories.png")
    _save(fig, paths[-1])

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for run in runs:
        for method, track in run.tracks.items():
            err = np.hypot(track[:, 1] - tr.x, track[:, 2] - tr.y)
            head = np.degrees(np.arctan2(np.sin(track[:, 3] - tr.psi), np.cos(track[:, 3] - tr.psi)))
            label = LABELS[method] if run is first else None
            ax1.plot(hours, err, color=COLOURS[method], lw=0.8, alpha=0.6, label=label)
            ax2.plot(hours, head, color=COLOURS[method], lw=0.8, alpha=0.6, label=label)
    ax1.set_ylabel("position error [m]")
    ax1.set_title(f"Estimation error over time, {len(runs)} noise seeds")
    ax1.legend(fontsize=8)
    ax2.set_ylabel("heading error [deg]")
    ax2.set_xlabel("time [h]")
    paths.append(out / "fig14_errors.png")
    _save(fig, paths[-1])

    measurements = sample_measurements(tr, noise, first.seed, rover.wheel_radius, rover.gravity)
    force = np.array([m.specific_force for m in measurements])
    tilt = np.degrees(np.arctan2(np.hypot(force[:, 0], force[:, 1]), force[:, 2]))
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(hours, tilt, lw=0.8, label="slope the estimator assumed (accelerometer)")
    if tr.gravity_body is None:
        ax.axhline(math.degrees(tr.slope), color="k", ls="--", label="true slope")
    else:
        g = tr.gravity_body
        ax.plot(hours, np.degrees(np.arctan2(np.hypot(g[:, 0], g[:, 1]), -g[:, 2])), "k", lw=1.2, label="true slope under the rover")
    ax.set_xlabel("time [h]")
    ax.set_ylabel("slope magnitude [deg]")
    ax.set_title(f"Slope seen by the estimator: drift ±{noise.tilt_drift_deg}° + noise {noise.tilt_noise_deg}° (seed {first.seed})")
    ax.legend(fontsize=8)
    paths.append(out / "fig15_assumed_slope.png")
    _save(fig, paths[-1])

    # Fig. 16 of the paper: speed and yaw rate, truth against the raw sensors and the estimators.
    mean_r = np.concatenate([[tr.r[0]], np.diff(tr.psi) / np.diff(tr.t)])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True)
    ax1.plot(hours, first.wheel_speed / MH, color="0.6", lw=0.6, label="WO speed R mean(omega) (raw)")
    for method, track in first.tracks.items():
        ax1.plot(hours, track[:, 4] / MH, color=COLOURS[method], lw=0.9, label=LABELS[method])
    ax1.plot(hours, tr.speed / MH, "k", lw=1.5, label="truth")
    ax1.set_ylabel("speed [m/h]")
    ax1.set_title(f"Speed and yaw-rate estimates against the truth and the raw sensors (seed {first.seed})")
    ax1.legend(fontsize=7, ncol=2)
    to_degph = math.degrees(1.0) * 3600.0
    ax2.plot(hours, first.gyro * to_degph, color="0.6", lw=0.6, label="gyro (raw)")
    for method, rates in first.yaw_rates.items():
        ax2.plot(hours, rates * to_degph, color=COLOURS[method], lw=0.9, label=LABELS[method])
    ax2.plot(hours, mean_r * to_degph, "k", lw=1.5, label="truth (mean over each 60 s)")
    spread = np.percentile(np.abs(mean_r * to_degph), 100) * 3.0 + 20.0
    ax2.set_ylim(-spread, spread)
    ax2.set_ylabel("yaw rate [deg/h]")
    ax2.set_xlabel("time [h]")
    ax2.legend(fontsize=7, ncol=2)
    paths.append(out / "fig16_speed_yaw_rate.png")
    _save(fig, paths[-1])

    # Consistency: mean NEES over the seeds against time, with the 95 % band of N seeds.
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for method in first.tracks:
        pos, head = [], []
        for run in runs:
            track, cov = run.tracks[method], run.covariances[method]
            e = np.stack([track[:, 1] - tr.x, track[:, 2] - tr.y], axis=1)
            pos.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(cov[:, :2, :2]), e))
            dpsi = np.arctan2(np.sin(track[:, 3] - tr.psi), np.cos(track[:, 3] - tr.psi))
            head.append(dpsi**2 / cov[:, 2, 2])
        ax1.semilogy(hours[1:], np.mean(pos, axis=0)[1:], color=COLOURS[method], lw=1.0, label=LABELS[method])
        ax2.semilogy(hours[1:], np.mean(head, axis=0)[1:], color=COLOURS[method], lw=1.0, label=LABELS[method])
    for ax, dof, name in ((ax1, 2, "position NEES (2 dof)"), (ax2, 1, "heading NEES (1 dof)")):
        lo, hi = nees_band(len(runs), dof)
        ax.axhspan(lo, hi, color="g", alpha=0.15, label=f"95 % band of the mean of {len(runs)} seeds")
        ax.axhline(dof, color="g", lw=0.8)
        ax.set_ylabel(f"mean {name}")
    ax1.set_title(f"Covariance consistency over {len(runs)} seeds (the shaded band: consistent)")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("time [h]")
    paths.append(out / "fig17_nees.png")
    _save(fig, paths[-1])
    if isinstance(truth, WorldRun):
        paths.append(heading_by_segment_figure(out / "fig18_heading_by_segment.png", truth, runs))
    return paths


def heading_by_segment_figure(path: Path, truth: WorldRun, runs) -> Path:
    """How fast each method's heading error grows on flat ground, up/down and across slopes
    (:func:`rover_sim.studies.localization_metrics.heading_error_by_segment`), with the time shares."""
    from rover_sim.world.world_traverse import SEGMENT_TYPES, segment_shares

    rates = heading_error_by_segment(truth, runs)
    shares = segment_shares(truth.trajectory, truth.world)
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(rates)
    for k, (method, by_segment) in enumerate(rates.items()):
        values = [by_segment[kind] or 0.0 for kind in SEGMENT_TYPES]
        ax.bar(np.arange(len(SEGMENT_TYPES)) + (k - (len(rates) - 1) / 2) * width, values, width, color=COLOURS[method], label=LABELS[method])
    ax.set_xticks(range(len(SEGMENT_TYPES)), [f"{kind}\n({100 * shares[kind]:.0f} % of the time)" for kind in SEGMENT_TYPES])
    ax.set_yscale("log")
    ax.set_ylabel("RMS heading-error rate [deg/h]")
    ax.set_title(f"{truth.world.name}: heading error growth by segment type ({len(runs)} seeds)")
    ax.legend(fontsize=7)
    _save(fig, path)
    return path
