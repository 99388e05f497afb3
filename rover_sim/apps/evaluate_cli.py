"""The ``evaluate`` console script: :func:`rover_slip_loc.evaluation.report.main` with the map of a
traverse scenario (hazards, planned route, start, target) resolved from ``--scenario``."""
from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np

from rover_slip_loc.evaluation.report import Scene, main as evaluate_main
from rover_slip_loc.physics.config import load_rover
from rover_sim.world.traverse import TraverseConfig, make_hazards, planned_route


def load_scene(scenario: str | None) -> Scene:
    """The :class:`Scene` of a traverse scenario (``None``: the reference traverse)."""
    cfg = TraverseConfig.load(scenario)
    route = planned_route(cfg, load_rover())
    hazards = make_hazards(cfg, route)
    return Scene(
        hazard_centres=np.asarray(hazards.centres), hazard_radii=np.asarray(hazards.radii),
        hazard_label=f"hazards (seed {hazards.seed})", route=route,
        start=(float(cfg.start[0]), float(cfg.start[1])), target=(float(cfg.target[0]), float(cfg.target[1])),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``evaluate BAG [--rerun] [--scenario NAME] ...`` (see ``evaluate --help``)."""
    return evaluate_main(argv, scene_loader=load_scene)


if __name__ == "__main__":
    sys.exit(main())
