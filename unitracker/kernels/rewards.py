"""The paper's reward table as one kernel: per-term values and their weighted sum.

Every quantity is compared in world frame against reference frame 0 (the reference now, after the step), with
link-origin velocities. Tracking terms are ``exp(−mse / σ²)``; :class:`unitracker.env.config.RewardConfig` holds the
weights and widths. Each term's weighted value is written to its column of the reward terms, so that logs show what
the policy is paid for; the row sum is the reward. :mod:`unitracker.layout` names the columns.
"""

from __future__ import annotations

import warp as wp

from unitracker.layout import (
    CURRICULUM_TERM_BITS,
    REWARD_ACTION_RATE,
    REWARD_BODY_ANG_VEL,
    REWARD_BODY_LIN_VEL,
    REWARD_BODY_ROT,
    REWARD_FEET,
    REWARD_JOINT_POS,
    REWARD_JOINT_VEL,
    REWARD_KEYPOINT,
    REWARD_SLIPPAGE,
    REWARD_TERM_COUNT,
    REWARD_TERMINATION,
    REWARD_TORQUE,
    ROOT_COORD_COUNT,
    ROOT_DOF_COUNT,
    TRACKING_TERM_COUNT,
)
from unitracker.kernels.math import quat_angle_between
from unitracker.kernels.reference import ReferenceBuffers
from unitracker.kernels.state import RobotState
from unitracker.kernels.terminations import FAILURE_BITS, INVALID_BITS
from unitracker.kernels.types import TrackingData, TrackingModel

__all__ = ["update_rewards"]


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
    if (done_reason_in[env] & INVALID_BITS) != 0:
        for t in range(REWARD_TERM_COUNT):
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
        q = joint_q_in[env, ROOT_COORD_COUNT + j]
        qd = joint_qd_in[env, ROOT_DOF_COUNT + j]
        dq = ref_joint_pos_in[env, 0, ref_j] - q
        dqd = ref_joint_vel_in[env, 0, ref_j] - qd
        jpos += dq * dq
        jvel += dqd * dqd
        da = action_in[env, j] - last_action_in[env, j]
        rate += da * da
        w = env % joint_target_ke.shape[0]
        dof = ROOT_DOF_COUNT + j
        limit = joint_effort_limit[w, dof]
        tau = wp.clamp(joint_target_ke[w, dof] * (joint_target_q_in[env, ROOT_COORD_COUNT + j] - q)
                       - joint_target_kd[w, dof] * qd, -limit, limit)
        torque += tau * tau
    jpos = jpos / float(joint_count)
    jvel = jvel / float(joint_count)

    failed = float(0.0)
    if (done_reason_in[env] & FAILURE_BITS) != 0:
        failed = 1.0
    values = wp.vector(dtype=float, length=REWARD_TERM_COUNT)
    values[REWARD_KEYPOINT] = keypoint
    values[REWARD_FEET] = feet
    values[REWARD_BODY_ROT] = rot
    values[REWARD_JOINT_POS] = jpos
    values[REWARD_JOINT_VEL] = jvel
    values[REWARD_BODY_LIN_VEL] = lin
    values[REWARD_BODY_ANG_VEL] = ang
    values[REWARD_ACTION_RATE] = rate
    values[REWARD_TORQUE] = torque
    values[REWARD_SLIPPAGE] = slip
    values[REWARD_TERMINATION] = failed
    c = curriculum[0]
    total = float(0.0)
    for t in range(REWARD_TERM_COUNT):
        value = values[t]
        if t < TRACKING_TERM_COUNT:
            value = _tracking(value, sigma[t])  # the tracking terms come first; sigma[t] is term t's width
        if (CURRICULUM_TERM_BITS >> t) & 1:
            value = c * value
        r = weight[t] * value
        reward_terms_out[env, t] = r
        total += r
    reward_out[env] = total


def update_rewards(m: TrackingModel, d: TrackingData, robot: RobotState, reference: ReferenceBuffers) -> None:
    """Write every reward term of every env to ``d.reward_terms`` [E, 11] and their sum to ``d.reward`` [E].

    Compares the robot with reference frame 0. Reads ``d.joint_q``, ``d.joint_qd``, ``d.joint_target_q`` and the
    per-world PD gains and limits (the torque term), ``d.feet_force`` (slippage), ``d.clipped_action`` against
    ``d.last_action`` (action rate) and ``d.done_reason`` (termination). Invalid envs get zeros.
    """
    wp.launch(
        _rewards, dim=d.env_count,
        inputs=[m.reward_weight, m.reward_sigma, m.curriculum, m.keypoint_index, m.feet_index, m.actuated_index,
                m.contact_threshold, m.joint_target_ke, m.joint_target_kd, m.joint_effort_limit, robot.body_pos_w,
                robot.body_quat_w, robot.body_lin_vel_w, robot.body_ang_vel_w, d.joint_q, d.joint_qd,
                d.joint_target_q, d.feet_force, d.clipped_action, d.last_action, d.done_reason,
                reference.ref_body_pos_w, reference.ref_body_quat_w, reference.ref_body_lin_vel_w,
                reference.ref_body_ang_vel_w, reference.ref_joint_pos, reference.ref_joint_vel],
        outputs=[d.reward_terms, d.reward], device=d.reward.device,
    )
