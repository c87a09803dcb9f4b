"""Reference state initialisation and the per-env bookkeeping of resets.

The robot of a reset env starts in its reference frame 0: root pose, root velocities, joint positions and
velocities. Clips store the pelvis *origin* velocity; Newton's free joint takes the pelvis *COM* velocity:
``v_com = v_origin + ω × (R · com_b)``.
"""

from __future__ import annotations

import warp as wp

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
        joint_q_out[env, k] = p[k]
        joint_qd_out[env, k] = v_com[k]
        joint_qd_out[env, 3 + k] = w[k]
    joint_q_out[env, 2] = p[2] + height_offset
    joint_q_out[env, 3] = q[0]
    joint_q_out[env, 4] = q[1]
    joint_q_out[env, 5] = q[2]
    joint_q_out[env, 6] = q[3]
    for j in range(actuated_index.shape[0]):
        joint_q_out[env, 7 + j] = ref_joint_pos_in[env, 0, actuated_index[j]]
        joint_qd_out[env, 6 + j] = ref_joint_vel_in[env, 0, actuated_index[j]]


def reference_joint_state(
    body_com: wp.array, actuated_index: wp.array, height_offset: float, env_mask: wp.array, reference,
    joint_q: wp.array, joint_qd: wp.array,
) -> None:
    """Joint state of reference frame 0 for the envs of ``env_mask`` (others untouched).

    Args:
        body_com: Centre of mass of each body in its link frame [m], shape [E, 30] (per world, possibly randomised).
        actuated_index: Index of each actuated joint among the reference's 29, shape [23].
        height_offset: [m] added to the root height.
        env_mask: Envs to write, shape [E].
        reference: :class:`unitracker.kernels.reference.ReferenceBuffers`.
        joint_q: Out: shape [E, 30] (root position, quaternion xyzw, 23 hinges).
        joint_qd: Out: shape [E, 29] (root COM linear and angular velocity in world frame, 23 hinge rates).
    """
    wp.launch(
        _reference_joint_state, dim=env_mask.shape[0],
        inputs=[body_com, actuated_index, height_offset, env_mask, reference.ref_body_pos_w,
                reference.ref_body_quat_w, reference.ref_body_lin_vel_w, reference.ref_body_ang_vel_w,
                reference.ref_joint_pos, reference.ref_joint_vel],
        outputs=[joint_q, joint_qd], device=joint_q.device,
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


def clear_env_buffers(env_mask: wp.array, last_action: wp.array, action_line: wp.array, episode_step: wp.array,
                      pending_randomization: wp.array) -> None:
    """Forget the previous episode of the envs of ``env_mask``: actions, delay line, step count.

    The observation history is refilled by :func:`unitracker.kernels.observations.push_history`; the envs are
    marked for re-randomisation at the next :meth:`unitracker.env.TrackingEnv.apply_randomization`.
    """
    wp.launch(_clear_env_buffers, dim=last_action.shape, inputs=[env_mask],
              outputs=[last_action, action_line, episode_step, pending_randomization], device=last_action.device)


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


def advance_episode(episode_step: wp.array, step_count: wp.array) -> None:
    """Count one control step: per env (``episode_step``, [E]) and globally (``step_count``, [1])."""
    wp.launch(_advance_episode, dim=episode_step.shape[0], outputs=[episode_step, step_count],
              device=episode_step.device)
