"""Episode ends as a per-env bitmask of done reasons.

Failures (``FALL``, ``TRACKING``) are terminations. ``END_OF_CLIP`` and ``TIME_LIMIT`` are time-outs: truncations,
bootstrapped by the learner. ``NONFINITE_ACTION``, ``NONFINITE`` and ``OVERFLOW`` end the episode too, but mark the
transition invalid: it is masked out of learning, and the env is reset alone.
"""

from __future__ import annotations

import enum

import warp as wp

from unitracker.kernels.math import gravity_projected
from unitracker.kernels.reference import ReferenceBuffers
from unitracker.kernels.state import RobotState
from unitracker.kernels.types import TrackingData, TrackingModel

__all__ = ["FAILURE_BITS", "INVALID_BITS", "DoneReason", "failure_name", "update_terminations"]


class DoneReason(enum.IntFlag):
    """Why an env's episode ended (bits may combine)."""

    NONE = 0
    FALL = 1
    """Root-frame projected gravity beyond the limit in x or y (the paper's orientation condition)."""
    TRACKING = 2
    """Mean keypoint distance to the reference beyond the limit (the paper's tracking tolerance)."""
    END_OF_CLIP = 4
    """The reference reached the clip's last frame: a time-out, not a failure."""
    TIME_LIMIT = 8
    """The episode reached its step limit: a time-out."""
    NONFINITE = 16
    """The joint state is not finite (the solver diverged): invalid transition."""
    OVERFLOW = 32
    """The solver's contact or constraint capacity overflowed during the step: invalid transition."""
    NONFINITE_ACTION = 64
    """The policy's action held a non-finite entry (it was replaced by zeros, the default pose, before it reached the
    PD targets, the delay line and the observed previous action): invalid transition."""


_BY_SEVERITY = (DoneReason.NONFINITE_ACTION, DoneReason.NONFINITE, DoneReason.OVERFLOW, DoneReason.FALL,
                DoneReason.TRACKING)


def failure_name(reason: int) -> str:
    """The failure of a done-reason bitmask as a lower-case name, the most severe first (``"nonfinite_action"``,
    ``"nonfinite"``, ``"overflow"``, ``"fall"``, ``"tracking"``), or ``""`` for a time-out."""
    return next((bit.name.lower() for bit in _BY_SEVERITY if reason & bit), "")


_FALL = wp.constant(int(DoneReason.FALL))
_TRACKING = wp.constant(int(DoneReason.TRACKING))
_END_OF_CLIP = wp.constant(int(DoneReason.END_OF_CLIP))
_TIME_LIMIT = wp.constant(int(DoneReason.TIME_LIMIT))
_NONFINITE = wp.constant(int(DoneReason.NONFINITE))
_OVERFLOW = wp.constant(int(DoneReason.OVERFLOW))
_NONFINITE_ACTION = wp.constant(int(DoneReason.NONFINITE_ACTION))
FAILURE_BITS = wp.constant(int(DoneReason.FALL | DoneReason.TRACKING))
"""Bits that make an episode a failure."""
INVALID_BITS = wp.constant(int(DoneReason.NONFINITE_ACTION | DoneReason.NONFINITE | DoneReason.OVERFLOW))
"""Bits that make a transition invalid."""


@wp.kernel
def _terminations(
    # Model:
    keypoint_index: wp.array[wp.int32],
    gravity_xy_limit: float,
    keypoint_distance_limit: float,
    max_episode_steps: int,
    early_termination: bool,
    # In:
    action_finite_in: wp.array[wp.bool],
    finite_in: wp.array[wp.bool],
    overflow_in: wp.array[wp.int32],
    episode_step_in: wp.array[wp.int32],
    ref_done_in: wp.array[wp.bool],
    body_pos_in: wp.array2d[wp.vec3],
    body_quat_in: wp.array2d[wp.quat],
    ref_body_pos_in: wp.array3d[wp.vec3],
    # Out:
    keypoint_distance_out: wp.array[float],
    done_reason_out: wp.array[wp.int32],
    terminated_out: wp.array[wp.bool],
    truncated_out: wp.array[wp.bool],
    valid_out: wp.array[wp.bool],
    reset_out: wp.array[wp.bool],
):
    env = wp.tid()
    reason = int(0)
    distance = float(0.0)
    for k in range(keypoint_index.shape[0]):
        b = keypoint_index[k]
        distance += wp.length(ref_body_pos_in[env, 0, b] - body_pos_in[env, b])
    distance = distance / float(keypoint_index.shape[0])
    keypoint_distance_out[env] = distance
    if not finite_in[env]:
        reason = reason | _NONFINITE
    else:
        g = gravity_projected(body_quat_in[env, 0])
        if early_termination:
            if wp.abs(g[0]) > gravity_xy_limit or wp.abs(g[1]) > gravity_xy_limit:
                reason = reason | _FALL
            if distance > keypoint_distance_limit:
                reason = reason | _TRACKING
    if overflow_in[env] != 0:
        reason = reason | _OVERFLOW
    if not action_finite_in[env]:
        reason = reason | _NONFINITE_ACTION
    if ref_done_in[env]:
        reason = reason | _END_OF_CLIP
    if episode_step_in[env] >= max_episode_steps:
        reason = reason | _TIME_LIMIT
    done_reason_out[env] = reason
    failed = (reason & FAILURE_BITS) != 0
    invalid = (reason & INVALID_BITS) != 0
    terminated_out[env] = failed and not invalid
    truncated_out[env] = reason != 0 and not (failed and not invalid)
    valid_out[env] = not invalid
    reset_out[env] = reason != 0


def update_terminations(m: TrackingModel, d: TrackingData, robot: RobotState, reference: ReferenceBuffers) -> None:
    """Evaluate the done reasons of every env after its physics step.

    Compares the robot's keypoints with reference frame 0 and reads ``robot.finite``, ``d.action_finite``,
    ``d.overflow``, ``d.episode_step`` (after this step) and ``reference.ref_done``. Writes ``d.keypoint_distance``
    (mean keypoint distance [m], world frame), ``d.done_reason`` (:class:`DoneReason` bits), ``d.terminated``
    (ended by a failure, and valid), ``d.truncated`` (ended otherwise), ``d.valid`` (no invalid bit) and
    ``d.reset_mask`` (any bit: reset now), each [E].
    """
    wp.launch(
        _terminations, dim=d.env_count,
        inputs=[m.keypoint_index, m.gravity_xy_limit, m.keypoint_distance_limit, m.max_episode_steps,
                m.early_termination, d.action_finite, robot.finite, d.overflow, d.episode_step, reference.ref_done,
                robot.body_pos_w, robot.body_quat_w, reference.ref_body_pos_w],
        outputs=[d.keypoint_distance, d.done_reason, d.terminated, d.truncated, d.valid, d.reset_mask],
        device=d.done_reason.device,
    )
