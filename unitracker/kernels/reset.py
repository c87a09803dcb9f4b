"""Reference state initialisation and the per-env bookkeeping of resets.

The robot of a reset env starts in its reference frame 0: root pose, root velocities, joint positions and
velocities. Clips store the pelvis *origin* velocity; Newton's free joint takes the pelvis *COM* velocity:
``v_com = v_origin + ω × (R · com_b)``.
"""

from __future__ import annotations

import warp as wp

from unitracker.layout import ROOT_ANG_VEL, ROOT_COORD_COUNT, ROOT_DOF_COUNT, ROOT_LIN_VEL, ROOT_POS, ROOT_QUAT
from unitracker.kernels.reference import ReferenceBuffers
from unitracker.kernels.types import TrackingData, TrackingModel

__all__ = ["advance_episode", "clear_env_buffers", "reference_joint_state"]


@wp.kernel
def _reference_joint_state(
    # Model:
    body_com: wp.array2d[wp.vec3],
    actuated_index: wp.array[wp.int32],
    height_offset: float,
    # In:
    env_mask_in: wp.array[wp.bool],
    ref_body_pos_in: wp.array3d[wp.vec3],
    ref_body_quat_in: wp.array3d[wp.quat],
    ref_body_lin_vel_in: wp.array3d[wp.vec3],
    ref_body_ang_vel_in: wp.array3d[wp.vec3],
    ref_joint_pos_in: wp.array3d[float],
    ref_joint_vel_in: wp.array3d[float],
    # Out:
    joint_q_out: wp.array2d[float],
    joint_qd_out: wp.array2d[float],
):
    env = wp.tid()
    if not env_mask_in[env]:
        return
    p = ref_body_pos_in[env, 0, 0]
    q = ref_body_quat_in[env, 0, 0]
    w = ref_body_ang_vel_in[env, 0, 0]
    v_com = ref_body_lin_vel_in[env, 0, 0] + wp.cross(w, wp.quat_rotate(q, body_com[env % body_com.shape[0], 0]))
    for k in range(3):
        joint_q_out[env, ROOT_POS + k] = p[k]
        joint_qd_out[env, ROOT_LIN_VEL + k] = v_com[k]
        joint_qd_out[env, ROOT_ANG_VEL + k] = w[k]
    joint_q_out[env, ROOT_POS + 2] = p[2] + height_offset
    for k in range(4):
        joint_q_out[env, ROOT_QUAT + k] = q[k]
    for j in range(actuated_index.shape[0]):
        joint_q_out[env, ROOT_COORD_COUNT + j] = ref_joint_pos_in[env, 0, actuated_index[j]]
        joint_qd_out[env, ROOT_DOF_COUNT + j] = ref_joint_vel_in[env, 0, actuated_index[j]]


def reference_joint_state(m: TrackingModel, d: TrackingData, reference: ReferenceBuffers, env_mask: wp.array) -> None:
    """Write the joint state of reference frame 0 to ``d.reset_joint_q`` [E, 30] and ``d.reset_joint_qd`` [E, 29].

    Only the envs of ``env_mask`` ([E], bool) are written. The root gets the reference pelvis pose, raised by
    ``m.height_offset``, and its COM velocity in world frame (from the per-world ``m.body_com``); the hinges get the
    reference joints of ``m.actuated_index``.
    """
    wp.launch(
        _reference_joint_state, dim=env_mask.shape[0],
        inputs=[m.body_com, m.actuated_index, m.height_offset, env_mask, reference.ref_body_pos_w,
                reference.ref_body_quat_w, reference.ref_body_lin_vel_w, reference.ref_body_ang_vel_w,
                reference.ref_joint_pos, reference.ref_joint_vel],
        outputs=[d.reset_joint_q, d.reset_joint_qd], device=d.reset_joint_q.device,
    )


@wp.kernel
def _clear_env_buffers(
    # In:
    env_mask_in: wp.array[wp.bool],
    # Out:
    last_action_out: wp.array2d[float],
    action_line_out: wp.array3d[float],
    episode_step_out: wp.array[wp.int32],
    pending_randomization_out: wp.array[wp.bool],
):
    env, j = wp.tid()
    if not env_mask_in[env]:
        return
    last_action_out[env, j] = 0.0
    for slot in range(action_line_out.shape[1]):
        action_line_out[env, slot, j] = 0.0
    if j == 0:
        episode_step_out[env] = 0
        pending_randomization_out[env] = True


def clear_env_buffers(d: TrackingData, env_mask: wp.array) -> None:
    """Forget the previous episode of the envs of ``env_mask``: zero ``d.last_action``, ``d.action_line`` and
    ``d.episode_step``, and set ``d.pending_randomization``.

    :func:`unitracker.kernels.observations.push_history` refills the observation history;
    :meth:`unitracker.env.TrackingEnv.apply_randomization` re-draws the marked envs.
    """
    wp.launch(_clear_env_buffers, dim=d.last_action.shape, inputs=[env_mask],
              outputs=[d.last_action, d.action_line, d.episode_step, d.pending_randomization],
              device=d.last_action.device)


@wp.kernel
def _advance_episode(
    # Out:
    episode_step_out: wp.array[wp.int32],
    step_count_out: wp.array[wp.int32],
):
    env = wp.tid()
    episode_step_out[env] = episode_step_out[env] + 1
    if env == 0:
        step_count_out[0] = step_count_out[0] + 1


def advance_episode(d: TrackingData) -> None:
    """Count one control step: per env in ``d.episode_step`` [E] and globally in ``d.step_count`` [1]."""
    wp.launch(_advance_episode, dim=d.episode_step.shape[0], outputs=[d.episode_step, d.step_count],
              device=d.episode_step.device)
