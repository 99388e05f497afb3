"""Offline evaluation of bags against their ground truth: the node rerun on a bag, error metrics, the report."""
from __future__ import annotations

from rover_slip_loc.evaluation.metrics import Errors, Track, match_errors, track_metrics
from rover_slip_loc.evaluation.report import Scene, default_output_dir, evaluate, main
from rover_slip_loc.evaluation.rerun import (
    DR_ODOM_TOPIC,
    GROUND_TRUTH_TOPIC,
    NODE_OUTPUT_TOPICS,
    SLIP_ODOM_TOPIC,
    OfflineSlipEstimator,
    node_parameters,
    rerun,
)

__all__ = [
    "DR_ODOM_TOPIC",
    "GROUND_TRUTH_TOPIC",
    "NODE_OUTPUT_TOPICS",
    "SLIP_ODOM_TOPIC",
    "Errors",
    "OfflineSlipEstimator",
    "Scene",
    "Track",
    "default_output_dir",
    "evaluate",
    "main",
    "match_errors",
    "node_parameters",
    "rerun",
    "track_metrics",
]
