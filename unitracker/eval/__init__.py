"""Evaluation: the paper's tracking metrics (success rate, MPKPE, Vel-Dist, Acc-Dist) per clip and aggregated."""

from unitracker.eval.metrics import (
    ClipMetrics,
    TrackingSummary,
    acc_dist,
    evaluate_clip,
    mpkpe_local_mm,
    mpkpe_mm,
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
    "mpkpe_local_mm",
    "mpkpe_mm",
    "root_drift_m",
    "success",
    "summarize",
    "vel_dist",
]
