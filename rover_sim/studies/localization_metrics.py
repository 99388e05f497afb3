"""Measures of the localization study that its summary (:mod:`rover_sim.studies.localization_study`)
and its figures (:mod:`rover_sim.studies.localization_figures`) share: the NEES band of a mean
over seeds and the heading error's growth by segment type."""
from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from rover_sim.world.world_traverse import SEGMENT_TYPES, WorldRun, segment_types


def nees_band(seeds: int, dof: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided band of the mean of ``seeds`` chi-square(``dof``) variables (the sum is
    chi-square with ``seeds * dof`` dof): N = 20 gives [1.22, 2.97] (2 dof), [0.48, 1.71] (1 dof)."""
    tail = 0.5 * (1.0 - confidence)
    n = seeds * dof
    return float(chi2.ppf(tail, n) / seeds), float(chi2.ppf(1.0 - tail, n) / seeds)


def heading_error_by_segment(truth: WorldRun, runs: list) -> dict[str, dict[str, float | None]]:
    """Per method and segment type (flat, up_down, across: :func:`segment_types`), how fast the
    heading error grows there: the RMS over the seeds' periods of that type of the change of the
    heading error over a period, divided by the period [deg/h] (None: no such period). ``runs``:
    the study's :class:`~rover_sim.studies.localization_study.SeedRun` (their ``tracks``)."""
    tr = truth.trajectory
    kinds = segment_types(tr, truth.world)[:-1]  # a row's type holds over the period it starts
    dt_h = np.diff(tr.t) / 3600.0
    out: dict[str, dict[str, float | None]] = {}
    for method in runs[0].tracks:
        rates = np.array([np.diff(np.unwrap(r.tracks[method][:, 3] - tr.psi)) for r in runs])  # (seeds, n-1) [rad]
        rates = np.degrees(rates) / dt_h
        out[method] = {kind: (float(np.sqrt(np.mean(rates[:, kinds == kind] ** 2))) if np.any(kinds == kind) else None)
                       for kind in SEGMENT_TYPES}
    return out
