"""Tracking metrics of the paper (SR, MPKPE, Vel-Dist, Acc-Dist) as pure functions of NumPy arrays.

A clip is evaluated by playing it from its first frame; the rollout records, for each of the ``T`` frames it lasted
(the reset frame and one per control step after it, one per reference frame at the clip's ``fps``), the robot's
keypoint (body) positions and joint velocities next to the reference's. Definitions, per clip:

* success: the rollout reached the clip's last frame (``T`` equals the clip's frame count) with no failure
  termination. A time-out at the clip's end is a success, a failure termination on the last frame is not;
* MPKPE [mm]: ``1000 · mean_t mean_k ||p_tk - p^_tk||_2`` over the ``T`` frames and ``K`` keypoints, positions in
  the world frame [m] (no root alignment);
* local MPKPE [mm]: the same with each frame's root (keypoint 0, the pelvis of
  :data:`unitracker.robot.KEYPOINT_BODY_NAMES`) subtracted from its keypoints, robot and reference alike: the error
  of the pose, without the drift of the whole body (PHC's root-relative MPJPE, over the keypoints);
* root drift [m]: the horizontal (x, y) distance between the robot's and the reference's root on the last tracked
  frame. A robot that holds the pose but falls behind a walking reference shows a small local MPKPE and a drift
  near the tracking tolerance;
* keypoint offsets [mm]: per keypoint, the mean signed error ``p_tk - p^_tk`` expressed in the reference root's
  heading frame (x forward, y left, z up; yaw only), beside the keypoint's mean distance. A policy that holds a
  posture slightly off the reference (crouched, leaning) shows offsets close to the distances; one that scatters
  around the reference shows offsets near zero;
* Vel-Dist [rad/s]: ``mean_t mean_j |qd_tj - qd^_tj|`` over the ``T`` frames and ``J`` joints, with the robot's
  measured joint velocities and the reference's joint velocities (the mean absolute difference, not an L2 norm);
* Acc-Dist [rad/s²]: the same for joint accelerations, both taken by forward differences of the joint velocities,
  ``qdd_tj = (qd_(t+1)j - qd_tj) · fps`` for ``t = 0 .. T - 2``, so over ``T - 1`` frames (NaN when ``T < 2``).

Aggregates (overall, or over the successful clips) pool the frames of the clips they cover: each metric is the
mean over all their frames (``T - 1`` per clip for Acc-Dist), i.e. the per-clip values weighted by frame count,
as PHC's evaluation concatenates per-frame errors. The success rate is the fraction of all clips that succeed.
Unlike PHC (velocity and acceleration of keypoint positions in mm/frame), Vel-Dist and Acc-Dist here are in
joint space, as the UniTracker paper describes them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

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


def success(*, failed: bool, frames_tracked: int, frame_count: int) -> bool:
    """Whether a clip of ``frame_count`` frames was tracked to its last frame without a failure termination.

    Args:
        failed: The rollout ended by a failure termination (fall, tracking tolerance), not a time-out.
        frames_tracked: Control steps the rollout lasted (reference frames played).
        frame_count: Frames of the clip.
    """
    return (not failed) and frames_tracked >= frame_count


def mpkpe_mm(body_pos_w: np.ndarray, ref_body_pos_w: np.ndarray) -> float:
    """Mean per-keypoint position error [mm]: ``1000 · mean_t mean_k ||p_tk - p^_tk||_2``.

    Args:
        body_pos_w: Robot keypoint positions [m], world frame, shape [T, K, 3].
        ref_body_pos_w: Reference keypoint positions [m], world frame, shape [T, K, 3].
    """
    _check_shapes(body_pos_w, ref_body_pos_w, 3, "body_pos_w")
    return float(1000.0 * np.linalg.norm(np.asarray(body_pos_w, np.float64) - ref_body_pos_w, axis=-1).mean())


def mpkpe_local_mm(body_pos_w: np.ndarray, ref_body_pos_w: np.ndarray) -> float:
    """Root-relative mean per-keypoint position error [mm]: :func:`mpkpe_mm` of ``p_tk - p_t0`` and ``p^_tk - p^_t0``.

    Args:
        body_pos_w: Robot keypoint positions [m], world frame, shape [T, K, 3]; keypoint 0 is the root.
        ref_body_pos_w: Reference keypoint positions [m], world frame, shape [T, K, 3].
    """
    _check_shapes(body_pos_w, ref_body_pos_w, 3, "body_pos_w")
    body = np.asarray(body_pos_w, np.float64)
    reference = np.asarray(ref_body_pos_w, np.float64)
    return mpkpe_mm(body - body[:, :1], reference - reference[:, :1])


def root_drift_m(body_pos_w: np.ndarray, ref_body_pos_w: np.ndarray) -> float:
    """Horizontal distance [m] between the robot's and the reference's root (keypoint 0) on the last frame.

    Args:
        body_pos_w: Robot keypoint positions [m], world frame, shape [T, K, 3].
        ref_body_pos_w: Reference keypoint positions [m], world frame, shape [T, K, 3].
    """
    _check_shapes(body_pos_w, ref_body_pos_w, 3, "body_pos_w")
    offset = np.asarray(body_pos_w[-1, 0, :2], np.float64) - ref_body_pos_w[-1, 0, :2]
    return float(np.linalg.norm(offset))


def heading_yaw(quat_xyzw: np.ndarray) -> np.ndarray:
    """Yaw [rad] of orientations (x, y, z, w), shape [..., 4] -> [...]: the heading, rotation about world z."""
    x, y, z, w = np.moveaxis(np.asarray(quat_xyzw, np.float64), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def keypoint_errors_mm(body_pos_w: np.ndarray, ref_body_pos_w: np.ndarray,
                       ref_yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per keypoint: the mean distance and the mean signed offset to the reference, in the heading frame [mm].

    Args:
        body_pos_w: Robot keypoint positions [m], world frame, shape [T, K, 3].
        ref_body_pos_w: Reference keypoint positions [m], world frame, shape [T, K, 3].
        ref_yaw: The reference root's heading [rad] per frame, shape [T] (:func:`heading_yaw`).

    Returns:
        ``(distance [K], offset [K, 3])``: ``1000 · mean_t ||p_tk - p^_tk||`` and ``1000 · mean_t R_z(-yaw_t)
        (p_tk - p^_tk)`` (x forward, y left, z up).
    """
    _check_shapes(body_pos_w, ref_body_pos_w, 3, "body_pos_w")
    if np.shape(ref_yaw) != np.shape(body_pos_w)[:1]:
        raise ValueError(f"ref_yaw has shape {np.shape(ref_yaw)}; expected ({len(body_pos_w)},)")
    error = np.asarray(body_pos_w, np.float64) - ref_body_pos_w
    cos, sin = np.cos(ref_yaw)[:, None], np.sin(ref_yaw)[:, None]
    local = np.stack([cos * error[..., 0] + sin * error[..., 1], cos * error[..., 1] - sin * error[..., 0],
                      error[..., 2]], axis=-1)
    return 1000.0 * np.linalg.norm(error, axis=-1).mean(0), 1000.0 * local.mean(0)


def vel_dist(joint_vel: np.ndarray, ref_joint_vel: np.ndarray) -> float:
    """Joint-velocity distance [rad/s]: ``mean_t mean_j |qd_tj - qd^_tj|``.

    Args:
        joint_vel: Robot joint velocities [rad/s], shape [T, J].
        ref_joint_vel: Reference joint velocities [rad/s], shape [T, J].
    """
    _check_shapes(joint_vel, ref_joint_vel, 2, "joint_vel")
    return float(np.abs(np.asarray(joint_vel, np.float64) - ref_joint_vel).mean())


def acc_dist(joint_vel: np.ndarray, ref_joint_vel: np.ndarray, fps: float) -> float:
    """Joint-acceleration distance [rad/s²]: ``mean_t mean_j |qdd_tj - qdd^_tj|``, ``qdd_t = (qd_(t+1) - qd_t) · fps``.

    Args:
        joint_vel: Robot joint velocities [rad/s], shape [T, J].
        ref_joint_vel: Reference joint velocities [rad/s], shape [T, J].
        fps: Control (and reference frame) rate [Hz].

    Returns:
        The mean over the ``T - 1`` difference frames; NaN when ``T < 2``.
    """
    _check_shapes(joint_vel, ref_joint_vel, 2, "joint_vel")
    if len(joint_vel) < 2:
        return math.nan
    difference = np.asarray(joint_vel, np.float64) - ref_joint_vel
    return float(np.abs(np.diff(difference, axis=0)).mean() * fps)


@dataclass(frozen=True)
class ClipMetrics:
    """Metrics of one clip's rollout (see the module docstring)."""

    name: str
    """Clip name."""
    frame_count: int
    """Frames of the clip."""
    frames_tracked: int
    """Frames the rollout lasted (``T``): the reset frame, then one per control step."""
    success: bool
    """Tracked to the last frame without a failure termination."""
    mpkpe_mm: float
    """Mean per-keypoint world-frame position error [mm]."""
    vel_dist: float
    """Mean absolute joint-velocity difference [rad/s]."""
    acc_dist: float
    """Mean absolute joint-acceleration difference [rad/s²] (NaN when fewer than 2 frames were tracked)."""
    mpkpe_local_mm: float
    """Root-relative MPKPE [mm]: the pose error without the whole body's drift."""
    root_drift_m: float
    """Horizontal root distance to the reference on the last tracked frame [m]."""
    failure: str
    """The failure termination that ended the rollout (``"fall"``, ``"tracking"``, ``"nonfinite"``,
    ``"nonfinite_action"``, ``"overflow"``), or ``""``: none."""
    keypoint_error_mm: tuple[float, ...] = ()
    """Mean distance of each keypoint [mm] (:func:`keypoint_errors_mm`); empty without the reference heading."""
    keypoint_offset_mm: tuple[tuple[float, float, float], ...] = ()
    """Mean signed offset of each keypoint [mm], reference heading frame (x forward, y left, z up)."""


def evaluate_clip(name: str, *, body_pos_w: np.ndarray, ref_body_pos_w: np.ndarray, joint_vel: np.ndarray,
                  ref_joint_vel: np.ndarray, fps: float, frame_count: int, failure: str,
                  ref_yaw: np.ndarray | None = None) -> ClipMetrics:
    """All metrics of one clip's rollout.

    Args:
        name: Clip name.
        body_pos_w: Robot keypoint positions [m], world frame, shape [T, K, 3].
        ref_body_pos_w: Reference keypoint positions [m], world frame, shape [T, K, 3].
        joint_vel: Robot joint velocities [rad/s], shape [T, J].
        ref_joint_vel: Reference joint velocities [rad/s], shape [T, J].
        fps: Control and reference frame rate [Hz].
        frame_count: Frames of the clip (``T <= frame_count``).
        failure: The failure termination that ended the rollout, ``""`` if none (a time-out or the clip's end).
        ref_yaw: The reference root's heading [rad] per frame, shape [T]; given, the per-keypoint errors are filled.
    """
    frames_tracked = len(body_pos_w)
    if len(joint_vel) != frames_tracked:
        raise ValueError(f"clip {name!r}: {frames_tracked} frames of body positions but {len(joint_vel)} of joint "
                         f"velocities")
    if not 1 <= frames_tracked <= frame_count:
        raise ValueError(f"clip {name!r}: {frames_tracked} frames tracked, expected 1 to {frame_count}")
    per_keypoint = {}
    if ref_yaw is not None:
        distance, offset = keypoint_errors_mm(body_pos_w, ref_body_pos_w, ref_yaw)
        per_keypoint = {"keypoint_error_mm": tuple(distance.tolist()),
                        "keypoint_offset_mm": tuple(tuple(row) for row in offset.tolist())}
    return ClipMetrics(name=name, frame_count=frame_count, frames_tracked=frames_tracked,
                       success=success(failed=bool(failure), frames_tracked=frames_tracked, frame_count=frame_count),
                       mpkpe_mm=mpkpe_mm(body_pos_w, ref_body_pos_w), vel_dist=vel_dist(joint_vel, ref_joint_vel),
                       acc_dist=acc_dist(joint_vel, ref_joint_vel, fps),
                       mpkpe_local_mm=mpkpe_local_mm(body_pos_w, ref_body_pos_w),
                       root_drift_m=root_drift_m(body_pos_w, ref_body_pos_w), failure=failure, **per_keypoint)


@dataclass(frozen=True)
class TrackingSummary:
    """Aggregate metrics over a set of clips, and the clips themselves."""

    success_rate: float
    """Fraction of all clips that succeeded, in [0, 1]."""
    mpkpe_mm: float
    """MPKPE [mm] pooled over the frames of the aggregated clips (NaN if none)."""
    vel_dist: float
    """Vel-Dist [rad/s] pooled over the frames of the aggregated clips (NaN if none)."""
    acc_dist: float
    """Acc-Dist [rad/s²] pooled over the difference frames of the aggregated clips (NaN if none)."""
    mpkpe_local_mm: float
    """Root-relative MPKPE [mm] pooled over the frames of the aggregated clips (NaN if none)."""
    clips: tuple[ClipMetrics, ...]
    """Per-clip metrics of every clip (the aggregated ones and the others)."""

    def to_dict(self) -> dict[str, object]:
        """``{"success_rate", "mpkpe_mm", "vel_dist", "acc_dist", "mpkpe_local_mm", "clips"}``, NaN as ``None``,
        clips as dicts."""
        return {
            "success_rate": _finite_or_none(self.success_rate),
            "mpkpe_mm": _finite_or_none(self.mpkpe_mm),
            "vel_dist": _finite_or_none(self.vel_dist),
            "acc_dist": _finite_or_none(self.acc_dist),
            "mpkpe_local_mm": _finite_or_none(self.mpkpe_local_mm),
            "clips": [{key: _finite_or_none(value) for key, value in asdict(clip).items()} for clip in self.clips],
        }

    def to_json(self, *, indent: int | None = None) -> str:
        """:meth:`to_dict` as strict JSON (no NaN literals)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)


def summarize(clips: Sequence[ClipMetrics], *, successful_only: bool = False) -> TrackingSummary:
    """Aggregate per-clip metrics.

    Args:
        clips: Metrics of every evaluated clip.
        successful_only: Pool MPKPE, Vel-Dist and Acc-Dist over the successful clips only (the success rate is
            always over all clips).
    """
    clips = tuple(clips)
    chosen = [clip for clip in clips if clip.success or not successful_only]
    frames = np.array([clip.frames_tracked for clip in chosen], np.float64)
    acc_frames = np.array([max(clip.frames_tracked - 1, 0) for clip in chosen], np.float64)

    def pooled(values: list[float], weights: np.ndarray) -> float:
        if weights.sum() <= 0.0:
            return math.nan
        used = weights > 0.0
        return float(np.dot(np.asarray(values)[used], weights[used]) / weights.sum())

    return TrackingSummary(
        success_rate=float(np.mean([clip.success for clip in clips])) if clips else math.nan,
        mpkpe_mm=pooled([clip.mpkpe_mm for clip in chosen], frames),
        vel_dist=pooled([clip.vel_dist for clip in chosen], frames),
        acc_dist=pooled([clip.acc_dist for clip in chosen], acc_frames),
        mpkpe_local_mm=pooled([clip.mpkpe_local_mm for clip in chosen], frames),
        clips=clips,
    )


def pooled_keypoint_errors_mm(clips: Sequence[ClipMetrics]) -> tuple[np.ndarray, np.ndarray] | None:
    """The per-keypoint distance [K] and offset [K, 3] pooled over the frames of ``clips`` (the per-clip values
    weighted by frames tracked); None when no clip carries them."""
    chosen = [clip for clip in clips if clip.keypoint_error_mm]
    if not chosen:
        return None
    weights = np.array([clip.frames_tracked for clip in chosen], np.float64)
    weights /= weights.sum()
    distance = np.einsum("c,ck->k", weights, np.array([clip.keypoint_error_mm for clip in chosen]))
    offset = np.einsum("c,ckd->kd", weights, np.array([clip.keypoint_offset_mm for clip in chosen]))
    return distance, offset


def _check_shapes(value: np.ndarray, reference: np.ndarray, ndim: int, name: str) -> None:
    if np.shape(value) != np.shape(reference) or np.ndim(value) != ndim:
        raise ValueError(f"{name} has shape {np.shape(value)} and its reference {np.shape(reference)}; expected "
                         f"equal shapes with {ndim} axes")


def _finite_or_none(value: object) -> object:
    return None if isinstance(value, float) and not math.isfinite(value) else value
