"""The paper's reward table as one kernel: per-term values and their weighted sum.

Every quantity is compared in world frame against reference frame 0 (the reference *now*, after the step), with
link-origin velocities. Tracking terms are ``exp(-mse / σ²)``; see :class:`unitracker.env.config.RewardConfig` for
weights and widths. Each term's weighted value is written to its column of ``reward_terms`` (so logs show what
the policy is paid for) and the row sum is the reward.
"""

from __future__ import annotations

import warp as wp

from unitracker.kernels.math import quat_angle_between
from unitracker.kernels.terminations import FAILURE_BITS, INVALID_BITS

__all__ = ["REWARD_TERM_NAMES", "reward_weights", "update_rewards"]

REWARD_TERM_NAMES: tuple[str, ...] = (
    "keypoint", "feet", "body_rot", "joint_pos", "joint_vel", "body_lin_vel", "body_ang_vel",
    "action_rate", "torque", "slippage", "termination",
)
"""Columns of ``reward_terms``, in order."""
CURRICULUM_TERMS = ("action_rate", "torque", "slippage")
"""Terms whose weight is multiplied by the curriculum scale."""


def reward_weights(config) -> list[float]:
    """Weights in :data:`REWARD_TERM_NAMES` order from a :class:`unitracker.env.config.RewardConfig`."""
    return [getattr(config, f"{name}_weight") for name in REWARD_TERM_NAMES]


def reward_sigmas(config) -> list[float]:
    """Kernel widths of the seven tracking terms, in order."""
    return [getattr(config, f"{name}_sigma") for name in REWARD_TERM_NAMES[:7]]


@wp.func
def _tracking(mse: float, sigma: float):
    return wp.exp(-mse / (sigma * sigma))


@wp.kernel
def _rewards(
    # Model:
    weight: wp.array[float],
    sigma: wp.array[float],
    curriculum: wp.array[float],
    keypoint_index: wp.array[wp.int32],
    feet_index: wp.array[wp.int32],
    actuated_index: wp.array[wp.int32],
    contact_threshold: float,
    joint_target_ke: wp.array2d[float],
    joint_target_kd: wp.array2d[float],
    joint_effort_limit: wp.array2d[float],
    # Robot in:
    body_pos_in: wp.array2d[wp.vec3],
    body_quat_in: wp.array2d[wp.quat],
    body_lin_vel_in: wp.array2d[wp.vec3],
    body_ang_vel_in: wp.array2d[wp.vec3],
    joint_q_in: wp.array2d[float],
    joint_qd_in: wp.array2d[float],
    joint_target_q_in: wp.array2d[float],
    feet_force_in: wp.array2d[wp.vec3],
    action_in: wp.array2d[float],
    last_action_in: wp.array2d[float],
    done_reason_in: wp.array[wp.int32],
    # Reference in:
    ref_body_pos_in: wp.array3d[wp.vec3],
    ref_body_quat_in: wp.array3d[wp.quat],
    ref_body_lin_vel_in: wp.array3d[wp.vec3],
    ref_body_ang_vel_in: wp.array3d[wp.vec3],
    ref_joint_pos_in: wp.array3d[float],
    ref_joint_vel_in: wp.array3d[float],
    # Out:
    reward_terms_out: wp.array2d[float],
    reward_out: wp.array[float],
):
    env = wp.tid()
    term_count = reward_terms_out.shape[1]
    if (done_reason_in[env] & INVALID_BITS) != 0:
        for t in range(term_count):
            reward_terms_out[env, t] = 0.0
        reward_out[env] = 0.0
        return

    keypoint = float(0.0)
    for k in range(keypoint_index.shape[0]):
        b = keypoint_index[k]
        keypoint += wp.length_sq(ref_body_pos_in[env, 0, b] - body_pos_in[env, b])
    keypoint = keypoint / float(keypoint_index.shape[0])

    feet = float(0.0)
    slip = float(0.0)
    for k in range(feet_index.shape[0]):
        b = feet_index[k]
        feet += wp.length_sq(ref_body_pos_in[env, 0, b] - body_pos_in[env, b])
        if feet_force_in[env, k][2] > contact_threshold:
            v = body_lin_vel_in[env, b]
            slip += wp.sqrt(v[0] * v[0] + v[1] * v[1])
    feet = feet / float(feet_index.shape[0])

    rot = float(0.0)
    lin = float(0.0)
    ang = float(0.0)
    body_count = body_pos_in.shape[1]
    for b in range(body_count):
        angle = quat_angle_between(body_quat_in[env, b], ref_body_quat_in[env, 0, b])
        rot += angle * angle
        lin += wp.length_sq(ref_body_lin_vel_in[env, 0, b] - body_lin_vel_in[env, b])
        ang += wp.length_sq(ref_body_ang_vel_in[env, 0, b] - body_ang_vel_in[env, b])
    rot = rot / float(body_count)
    lin = lin / float(body_count)
    ang = ang / float(body_count)

    jpos = float(0.0)
    jvel = float(0.0)
    rate = float(0.0)
    torque = float(0.0)
    joint_count = actuated_index.shape[0]
    for j in range(joint_count):
        ref_j = actuated_index[j]
        q = joint_q_in[env, 7 + j]
        qd = joint_qd_in[env, 6 + j]
        dq = ref_joint_pos_in[env, 0, ref_j] - q
        dqd = ref_joint_vel_in[env, 0, ref_j] - qd
        jpos += dq * dq
        jvel += dqd * dqd
        da = action_in[env, j] - last_action_in[env, j]
        rate += da * da
        w = env % joint_target_ke.shape[0]
        limit = joint_effort_limit[w, 6 + j]
        tau = wp.clamp(joint_target_ke[w, 6 + j] * (joint_target_q_in[env, 7 + j] - q)
                       - joint_target_kd[w, 6 + j] * qd, -limit, limit)
        torque += tau * tau
    jpos = jpos / float(joint_count)
    jvel = jvel / float(joint_count)

    failed = float(0.0)
    if (done_reason_in[env] & FAILURE_BITS) != 0:
        failed = 1.0
    c = curriculum[0]
    values = wp.vector(
        _tracking(keypoint, sigma[0]), _tracking(feet, sigma[1]), _tracking(rot, sigma[2]),
        _tracking(jpos, sigma[3]), _tracking(jvel, sigma[4]), _tracking(lin, sigma[5]), _tracking(ang, sigma[6]),
        c * rate, c * torque, c * slip, failed, length=11, dtype=float,
    )
    total = float(0.0)
    for t in range(term_count):
        r = weight[t] * values[t]
        reward_terms_out[env, t] = r
        total += r
    reward_out[env] = total


def update_rewards(
    weight: wp.array, sigma: wp.array, curriculum: wp.array, keypoint_index: wp.array, feet_index: wp.array,
    actuated_index: wp.array, contact_threshold: float, model, robot, joint_q: wp.array, joint_qd: wp.array,
    joint_target_q: wp.array, feet_force: wp.array, action: wp.array, last_action: wp.array,
    done_reason: wp.array, reference, reward_terms: wp.array, reward: wp.array,
) -> None:
    """Compute every reward term of every env.

    Args:
        weight: Term weights in :data:`REWARD_TERM_NAMES` order, shape [11].
        sigma: Widths of the seven tracking terms, shape [7].
        curriculum: Scale on the regularisation and penalty weights, shape [1] (changed at run time without
            recapturing the step).
        keypoint_index, feet_index: Body indices, int32. actuated_index: index of each actuated joint among 29.
        contact_threshold: [N] of vertical foot force that counts as contact.
        model: The Newton model (per-world PD gains and effort limits, possibly randomised).
        robot: :class:`unitracker.kernels.state.RobotState`.
        joint_q, joint_qd, joint_target_q: [E, 30], [E, 29], [E, 30].
        feet_force: Contact force per foot [N], world frame, shape [E, 2] of vec3.
        action: The clipped action the policy commanded this step (before any delay), shape [E, 23];
            last_action: the one before.
        done_reason: :class:`unitracker.kernels.terminations.DoneReason` bits of this step.
        reference: :class:`unitracker.kernels.reference.ReferenceBuffers` (frame 0 is compared).
        reward_terms: Out: weighted term values, shape [E, 11]; invalid envs get zeros.
        reward: Out: their sum, shape [E].
    """
    env_count = reward.shape[0]
    dof_shape = (env_count, -1)
    wp.launch(
        _rewards, dim=env_count,
        inputs=[weight, sigma, curriculum, keypoint_index, feet_index, actuated_index, contact_threshold,
                model.joint_target_ke.reshape(dof_shape), model.joint_target_kd.reshape(dof_shape),
                model.joint_effort_limit.reshape(dof_shape), robot.body_pos_w, robot.body_quat_w,
                robot.body_lin_vel_w, robot.body_ang_vel_w, joint_q, joint_qd, joint_target_q, feet_force, action,
                last_action, done_reason, reference.ref_body_pos_w, reference.ref_body_quat_w,
                reference.ref_body_lin_vel_w, reference.ref_body_ang_vel_w, reference.ref_joint_pos,
                reference.ref_joint_vel],
        outputs=[reward_terms, reward], device=reward.device,
    )
