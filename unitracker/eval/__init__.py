"""Evaluation: the paper's tracking metrics (success rate, MPKPE, Vel-Dist, Acc-Dist) per clip and aggregated."""

from unitracker.eval.metrics import (
    ClipMetrics,
    TrackingSummary,
    acc_dist,
    evaluate_clip,
    mpkpe_mm,
    success,
    summarize,
    vel_dist,
)

__all__ = [
    "ClipMetrics",
    "TrackingSummary",
    "acc_dist",
    "evaluate_clip",
    "mpkpe_mm",
    "success",
    "summarize",
    "vel_dist",
]
