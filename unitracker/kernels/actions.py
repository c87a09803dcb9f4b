"""Policy actions to PD position targets, through an optional per-env delay line.

The target of actuated joint ``j`` is ``default_pos[j] + scale[j] · clip(a_{t − delay}[j], −clip, clip)``. What the
policy observes as its previous action, and what the action-rate term compares, is the clipped action it commanded,
``clip(a_t)``: a deployed policy knows what it sent, not when the motors took it.

A non-finite action entry would pass the clip as a bound (``clamp(NaN)`` is ``−clip``) and look like a valid command.
:func:`check_actions` therefore replaces the whole action of such an env by zeros (the default pose) and flags it; the
env ends the episode as ``DoneReason.NONFINITE_ACTION``, an invalid transition.
"""

from __future__ import annotations

import warp as wp

from unitracker.layout import ROOT_COORD_COUNT
from unitracker.kernels.types import TrackingData, TrackingModel

__all__ = ["apply_actions", "check_actions"]


@wp.kernel
def _check_actions(
    # In/out:
    action_inout: wp.array2d[float],
    # Out:
    action_finite_out: wp.array[wp.bool],
):
    env = wp.tid()
    finite = bool(True)
    for j in range(action_inout.shape[1]):
        if not wp.isfinite(action_inout[env, j]):
            finite = False
    if not finite:
        for j in range(action_inout.shape[1]):
            action_inout[env, j] = 0.0
    action_finite_out[env] = finite


def check_actions(d: TrackingData) -> None:
    """Flag each env whose action holds a non-finite entry, and zero that env's whole action.

    Reads and writes ``d.action`` [E, 23]; writes ``d.action_finite`` [E].
    """
    wp.launch(_check_actions, dim=d.action.shape[0], inputs=[d.action], outputs=[d.action_finite],
              device=d.action.device)


@wp.kernel
def _apply_actions(
    # Model:
    default_pos: wp.array[float],
    action_scale: wp.array[float],
    action_clip: float,
    # In:
    action_in: wp.array2d[float],
    action_delay_in: wp.array[wp.int32],
    episode_step_in: wp.array[wp.int32],
    # Out:
    action_line_out: wp.array3d[float],
    clipped_action_out: wp.array2d[float],
    joint_target_q_out: wp.array2d[float],
):
    env, j = wp.tid()
    length = action_line_out.shape[1]
    step = episode_step_in[env]
    clipped = wp.clamp(action_in[env, j], -action_clip, action_clip)
    clipped_action_out[env, j] = clipped
    action_line_out[env, step % length, j] = clipped
    delay = wp.min(action_delay_in[env], length - 1)
    # Before the first `delay` steps of an episode the line still holds the zeros written at reset: the default pose.
    a = action_line_out[env, (step - delay + length) % length, j]
    joint_target_q_out[env, ROOT_COORD_COUNT + j] = default_pos[j] + action_scale[j] * a


def apply_actions(m: TrackingModel, d: TrackingData) -> None:
    """Write the PD targets of this step's actions.

    Reads ``d.action``, ``d.action_delay`` and ``d.episode_step``; writes ``d.clipped_action`` [E, 23], this step's
    slot of ``d.action_line`` and the hinge entries of ``d.joint_target_q`` [E, 30].
    """
    env_count, joint_count = d.action.shape
    wp.launch(
        _apply_actions, dim=(env_count, joint_count),
        inputs=[m.default_pos, m.action_scale, m.action_clip, d.action, d.action_delay, d.episode_step],
        outputs=[d.action_line, d.clipped_action, d.joint_target_q], device=d.action.device,
    )
