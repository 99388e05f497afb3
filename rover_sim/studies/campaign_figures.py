"""Figures of a localization campaign (:mod:`rover_sim.studies.localization_campaign`), drawn from
its campaign.json alone, so they can be redrawn from a finished campaign:

* ``fig_campaign_error.png``: each route's median final error in % of its distance, per method,
  against the route's length, its turn angle, its speed and its soil (the soil error in the
  marker's shade);
* ``fig_campaign_nees.png``: the slip-corrected estimator's mean position and heading NEES per
  route at 25/50/75/100 % of the distance against the band of its seeds, and the pooled mean of
  all runs against the band of that many runs.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rover_sim.studies.localization_metrics import nees_band  # noqa: E402
from rover_sim.studies.localization_study import METHODS, NEES_POINTS  # noqa: E402

COLOURS = {"dead_reckoning": "tab:red", "steering_odometry": "tab:orange", "slip_corrected": "tab:blue"}
SOIL_ORDER = ("cloddy", "mixed", "drift")


def _medians(routes: list[dict], method: str) -> np.ndarray:
    return np.array([r["summary"][method]["final_error_pct_of_distance"]["median"] for r in routes])


def error_figure(campaign: dict, path: Path) -> Path:
    routes = campaign["routes"]
    axes_of = {
        "route length [m]": np.array([r["traverse"]["length_m"] for r in routes]),
        "turn angle [deg]": np.array([r["parameters"]["turn_angle_deg"] for r in routes]),
        "target speed [m/h]": np.array([r["parameters"]["target_speed_mh"] for r in routes]),
    }
    soils = [r["parameters"]["soil"] for r in routes]
    known = [s for s in SOIL_ORDER if s in soils] + sorted(set(soils) - set(SOIL_ORDER))
    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(routes))  # fixed seed: the same figure every time
    axes_of["soil (shade: soil error)"] = np.array([known.index(s) for s in soils]) + jitter
    shade = np.array([r["mismodel"]["soil_error"] for r in routes])
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), sharey=True)
    for ax, (label, x) in zip(axes.flat, axes_of.items()):
        for method in METHODS:
            ax.scatter(x, _medians(routes, method), s=18, color=COLOURS[method], alpha=0.35 + 0.65 * shade / max(shade.max(), 1e-12),
                       label=method.replace("_", " "))
        ax.set_xlabel(label)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[1, 1].set_xticks(range(len(known)), known)
    axes[1, 1].set_xlim(-0.5, len(known) - 0.5)
    for ax in axes[:, 0]:
        ax.set_ylabel("median final error [% of distance]")
    axes[0, 0].legend(loc="best", fontsize=8)
    meta = campaign["campaign"]
    fig.suptitle(f"{len(routes)} routes x {len(meta['seeds'])} seeds: each route's median final error")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def nees_figure(campaign: dict, path: Path) -> Path:
    routes = campaign["routes"]
    seeds = len(campaign["campaign"]["seeds"])
    pooled = campaign["summary"]["slip_corrected"]
    points = 100.0 * np.asarray(NEES_POINTS)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, key, dof in ((axes[0], "nees_position", 2), (axes[1], "nees_heading", 1)):
        lo, hi = nees_band(seeds, dof)
        ax.axhspan(lo, hi, color="tab:blue", alpha=0.12, label=f"95 % band of {seeds} seeds")
        values = np.array([list(r["summary"]["slip_corrected"][key].values()) for r in routes])
        jitter = np.random.default_rng(1).uniform(-2.0, 2.0, values.shape)
        ax.scatter(points + jitter, values, s=10, color="tab:blue", alpha=0.5, label="a route's mean over its seeds")
        plo, phi = nees_band(seeds * len(routes), dof)
        ax.errorbar(points + 4.0, list(pooled[key].values()), fmt="D", color="k", label="all runs")
        ax.vlines(points + 4.0, plo, phi, color="k", lw=3, alpha=0.4, label=f"95 % band of {seeds * len(routes)} runs")
        ax.set_xticks(points)
        ax.set_xlabel("share of the route [%]")
        ax.set_ylabel(f"{'position' if dof == 2 else 'heading'} NEES ({dof} dof)")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle("slip-corrected odometry: is its covariance honest on every route?")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_campaign_figures(out: Path, campaign: dict) -> list[Path]:
    """Both figures into ``out``; their paths."""
    out = Path(out)
    return [error_figure(campaign, out / "fig_campaign_error.png"), nees_figure(campaign, out / "fig_campaign_nees.png")]
