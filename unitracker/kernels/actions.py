"""Policy actions -> PD position targets, through an optional per-env delay line.

``target_q[j] = default_pos[j] + scale[j] · clip(a_{t - delay}[j], -clip, clip)`` for the 23 actuated joints. What
the policy observes as its previous action, and what the action-rate term compares, is the clipped action it
commanded, ``clip(a_t)``: a deployed policy knows what it sent, not when the motors took it.

A non-finite action entry would pass the clip as a bound (``clamp(NaN)`` is ``-clip``) and look like a valid command:
:func:`check_actions` first replaces the whole action of such an env by zeros (the default pose) and flags it, and the
env ends its episode as ``DoneReason.NONFINITE_ACTION``, an invalid transition.
"""

from __future__ import annotations

import warp as wp

__all__ = ["apply_actions", "check_actions"]

ROOT_COORD_COUNT = 7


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


def check_actions(action: wp.array, action_finite: wp.array) -> None:
    """Flag each env whose action holds a non-finite entry, and zero that env's whole action.

    Args:
        action: Policy actions of this step, shape [E, 23] (written by torch); non-finite rows are zeroed in place.
        action_finite: Out: whether the env's action was finite, shape [E], bool.
    """
    wp.launch(_check_actions, dim=action.shape[0], inputs=[action], outputs=[action_finite], device=action.device)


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


def apply_actions(
    default_pos: wp.array, action_scale: wp.array, action_clip: float, action: wp.array, action_delay: wp.array,
    episode_step: wp.array, action_line: wp.array, clipped_action: wp.array, joint_target_q: wp.array,
) -> None:
    """Write PD targets from the policy's actions.

    Args:
        default_pos: Default joint positions [rad], shape [23].
        action_scale: Action scale [rad per unit], shape [23].
        action_clip: Bound on each action entry before scaling.
        action: Policy actions of this step, shape [E, 23] (written by torch).
        action_delay: Per-env delay [control steps], shape [E], int32.
        episode_step: Control steps since each env's reset, shape [E], int32.
        action_line: Out: delay line of clipped actions, shape [E, max_delay + 1, 23]; zeroed at reset.
        clipped_action: Out: the clipped action of this step, before the delay, shape [E, 23].
        joint_target_q: Out: PD targets in the coordinate layout, shape [E, 30] (entries 7.. written).
    """
    env_count, joint_count = action.shape
    wp.launch(
        _apply_actions, dim=(env_count, joint_count),
        inputs=[default_pos, action_scale, action_clip, action, action_delay, episode_step],
        outputs=[action_line, clipped_action, joint_target_q], device=action.device,
    )
