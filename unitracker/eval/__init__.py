"""Evaluation: the paper's tracking metrics (success rate, MPKPE, Vel-Dist, Acc-Dist) per clip and aggregated."""

from unitracker.eval.metrics import (
    ClipMetrics,
    TrackingSummary,
    acc_dist,
    evaluate_clip,
    heading_yaw,
    keypoint_errors_mm,
    mpkpe_local_mm,
    mpkpe_mm,
    pooled_keypoint_errors_mm,
    root_drift_m,
    success,
    summarize,
    vel_dist,
)

__all__ = [
    "ClipMetrics",
    "TrackingSummary",
    "acc_dist",
    "evaluate_clip",
    "heading_yaw",
    "keypoint_errors_mm",
    "mpkpe_local_mm",
    "mpkpe_mm",
    "pooled_keypoint_errors_mm",
    "root_drift_m",
    "success",
    "summarize",
    "vel_dist",
]
