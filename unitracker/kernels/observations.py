"""Observation kernels: the teacher's oracle observation, the critic's, and the student's deployable one.

:mod:`unitracker.layout` defines the entries and their order. Frames: ``_w`` is world, ``_r`` the robot's
current root (pelvis) frame ``R_root``. The paper's "local coordinate of the current pose" is read as that root frame.
Rotations are written in the 6-D form (the first two columns of the rotation matrix), which is continuous, unlike
quaternions or Euler angles. Quaternions are (x, y, z, w). Joint positions are offsets from the default pose.
``a_{t−1}`` is the clipped action the policy commanded at the previous control step, before any action delay.

The teacher's proprioception is in the root frame, so the robot's own tilt appears only against the reference (the
goal orientations ``6d(q_rootᵀ q̂_b)``) and through the root height. The student's proprioception carries projected
gravity instead.
"""

from __future__ import annotations

import warp as wp

from unitracker.layout import (
    BODY_ANG_VEL,
    BODY_COUNT,
    BODY_LIN_VEL,
    BODY_POS,
    BODY_ROT,
    BODY_SIZE,
    CRITIC_FEET_FORCE,
    CRITIC_PRIVILEGED,
    CRITIC_SIZE,
    CRITIC_TIME_LEFT,
    FEET_FORCE_SCALE,
    FUTURE_BODY_POS,
    FUTURE_FRAME_SIZE,
    FUTURE_ROOT_ANG_VEL,
    FUTURE_ROOT_HEIGHT,
    FUTURE_ROOT_LIN_VEL,
    FUTURE_ROOT_ROT,
    GOAL_ANG_VEL,
    GOAL_LIN_VEL,
    GOAL_POS,
    GOAL_ROOT_POS,
    GOAL_ROOT_ROT,
    GOAL_ROT,
    GOAL_SIZE,
    JOINT_COUNT,
    PRIVILEGED_SIZE,
    PROPRIO_GRAVITY,
    PROPRIO_JOINT_POS,
    PROPRIO_JOINT_VEL,
    PROPRIO_LAST_ACTION,
    PROPRIO_ROOT_ANG_VEL,
    PROPRIO_SIZE,
    ROOT_COORD_COUNT,
    ROOT_DOF_COUNT,
    TEACHER_BODY,
    TEACHER_GOAL,
    TEACHER_GOAL_JOINT_POS,
    TEACHER_JOINT_POS,
    TEACHER_JOINT_VEL,
    TEACHER_LAST_ACTION,
    TEACHER_ROOT_HEIGHT,
    TEACHER_SIZE,
)
from unitracker.kernels.math import gravity_projected, rng_state
from unitracker.kernels.reference import ReferenceBuffers
from unitracker.kernels.state import RobotState
from unitracker.kernels.types import TrackingData, TrackingModel

__all__ = [
    "critic_observations",
    "push_history",
    "student_observations",
    "teacher_observations",
    "zero_invalid_rows",
]

_NOISE_PURPOSE = 0x0B5E


def _check_width(name: str, array: wp.array, size: int) -> None:
    if array.shape[-1] != size:
        raise ValueError(f"{name} has {array.shape[-1]} entries, the layout needs {size}")


@wp.func
def _put3(out: wp.array2d[float], env: int, offset: int, v: wp.vec3):
    out[env, offset + 0] = v[0]
    out[env, offset + 1] = v[1]
    out[env, offset + 2] = v[2]


@wp.func
def _put6d(out: wp.array2d[float], env: int, offset: int, q: wp.quat):
    _put3(out, env, offset, wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0)))
    _put3(out, env, offset + 3, wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0)))


@wp.kernel
def _teacher(
    # Model:
    default_pos: wp.array[float],
    actuated_index: wp.array[wp.int32],
    # Robot in:
    env_mask_in: wp.array[wp.bool],
    body_pos_in: wp.array2d[wp.vec3],
    body_quat_in: wp.array2d[wp.quat],
    body_lin_vel_in: wp.array2d[wp.vec3],
    body_ang_vel_in: wp.array2d[wp.vec3],
    joint_q_in: wp.array2d[float],
    joint_qd_in: wp.array2d[float],
    last_action_in: wp.array2d[float],
    # Reference in:
    ref_body_pos_in: wp.array3d[wp.vec3],
    ref_body_quat_in: wp.array3d[wp.quat],
    ref_body_lin_vel_in: wp.array3d[wp.vec3],
    ref_body_ang_vel_in: wp.array3d[wp.vec3],
    ref_joint_pos_in: wp.array3d[float],
    # Out:
    obs_out: wp.array2d[float],
):
    env, b = wp.tid()
    if not env_mask_in[env]:
        return
    joint_count = actuated_index.shape[0]
    p_root = body_pos_in[env, 0]
    q_root = body_quat_in[env, 0]
    q_root_inv = wp.quat_inverse(q_root)
    p, q = body_pos_in[env, b], body_quat_in[env, b]
    v, w = body_lin_vel_in[env, b], body_ang_vel_in[env, b]

    o = TEACHER_BODY + b * BODY_SIZE
    _put3(obs_out, env, o + BODY_POS, wp.quat_rotate(q_root_inv, p - p_root))
    _put6d(obs_out, env, o + BODY_ROT, q_root_inv * q)
    _put3(obs_out, env, o + BODY_LIN_VEL, wp.quat_rotate(q_root_inv, v))
    _put3(obs_out, env, o + BODY_ANG_VEL, wp.quat_rotate(q_root_inv, w))

    # The goal is reference frame 1: the pose the step being chosen should reach.
    p_ref = ref_body_pos_in[env, 1, b]
    q_ref = ref_body_quat_in[env, 1, b]
    o = TEACHER_GOAL + b * GOAL_SIZE
    _put3(obs_out, env, o + GOAL_POS, wp.quat_rotate(q_root_inv, p_ref - p))
    _put6d(obs_out, env, o + GOAL_ROT, wp.quat_inverse(q) * q_ref)
    _put3(obs_out, env, o + GOAL_LIN_VEL, wp.quat_rotate(q_root_inv, ref_body_lin_vel_in[env, 1, b] - v))
    _put3(obs_out, env, o + GOAL_ANG_VEL, wp.quat_rotate(q_root_inv, ref_body_ang_vel_in[env, 1, b] - w))
    _put3(obs_out, env, o + GOAL_ROOT_POS, wp.quat_rotate(q_root_inv, p_ref - p_root))
    _put6d(obs_out, env, o + GOAL_ROOT_ROT, q_root_inv * q_ref)

    if b == 0:
        obs_out[env, TEACHER_ROOT_HEIGHT] = p_root[2]
        for j in range(joint_count):
            qj = joint_q_in[env, ROOT_COORD_COUNT + j]
            obs_out[env, TEACHER_JOINT_POS + j] = qj - default_pos[j]
            obs_out[env, TEACHER_JOINT_VEL + j] = joint_qd_in[env, ROOT_DOF_COUNT + j]
            obs_out[env, TEACHER_LAST_ACTION + j] = last_action_in[env, j]
            obs_out[env, TEACHER_GOAL_JOINT_POS + j] = ref_joint_pos_in[env, 1, actuated_index[j]] - qj


def teacher_observations(m: TrackingModel, d: TrackingData, robot: RobotState, reference: ReferenceBuffers,
                         env_mask: wp.array) -> None:
    """Write ``d.teacher`` [E, 1263], the oracle observation, for the envs of ``env_mask`` ([E], bool).

    Reads the robot's world-frame link state, ``d.joint_q``, ``d.joint_qd``, ``d.last_action``, and reference frame 1
    (the goal). Other envs' rows are left unchanged.
    """
    _check_width("teacher obs", d.teacher, TEACHER_SIZE)
    _check_width("actuated index", m.actuated_index, JOINT_COUNT)
    env_count, body_count = robot.body_pos_w.shape
    if body_count != BODY_COUNT:
        raise ValueError(f"robot state has {body_count} bodies, the layout needs {BODY_COUNT}")
    wp.launch(
        _teacher, dim=(env_count, body_count),
        inputs=[m.default_pos, m.actuated_index, env_mask, robot.body_pos_w, robot.body_quat_w, robot.body_lin_vel_w,
                robot.body_ang_vel_w, d.joint_q, d.joint_qd, d.last_action, reference.ref_body_pos_w,
                reference.ref_body_quat_w, reference.ref_body_lin_vel_w, reference.ref_body_ang_vel_w,
                reference.ref_joint_pos],
        outputs=[d.teacher], device=d.teacher.device,
    )


@wp.kernel
def _critic(
    # In:
    env_mask_in: wp.array[wp.bool],
    teacher_obs_in: wp.array2d[float],
    body_quat_in: wp.array2d[wp.quat],
    feet_force_in: wp.array2d[wp.vec3],
    privileged_in: wp.array2d[float],
    ref_time_left_in: wp.array[float],
    # Out:
    obs_out: wp.array2d[float],
):
    env, k = wp.tid()
    if not env_mask_in[env]:
        return
    if k < CRITIC_FEET_FORCE:
        obs_out[env, k] = teacher_obs_in[env, k]
    elif k < CRITIC_PRIVILEGED:
        e = k - CRITIC_FEET_FORCE
        f = wp.quat_rotate_inv(body_quat_in[env, 0], feet_force_in[env, e // 3])
        obs_out[env, k] = f[e % 3] / FEET_FORCE_SCALE
    elif k < CRITIC_TIME_LEFT:
        obs_out[env, k] = privileged_in[env, k - CRITIC_PRIVILEGED]
    else:
        obs_out[env, k] = wp.clamp(ref_time_left_in[env], 0.0, 1.0)


def critic_observations(d: TrackingData, robot: RobotState, reference: ReferenceBuffers, env_mask: wp.array) -> None:
    """Write ``d.critic`` [E, 1278] for the envs of ``env_mask``: ``d.teacher``, then the privileged extras.

    The extras are ``d.feet_force`` in the root frame, ``d.privileged`` and the reference's clip time left.
    """
    _check_width("critic obs", d.critic, CRITIC_SIZE)
    _check_width("teacher obs", d.teacher, TEACHER_SIZE)
    _check_width("privileged vector", d.privileged, PRIVILEGED_SIZE)
    env_count, size = d.critic.shape
    wp.launch(_critic, dim=(env_count, size),
              inputs=[env_mask, d.teacher, robot.body_quat_w, d.feet_force, d.privileged, reference.ref_time_left],
              outputs=[d.critic], device=d.critic.device)


@wp.kernel
def _advance_history_head(
    # In:
    history_length: int,
    env_mask_in: wp.array[wp.bool],
    reset_mask_in: wp.array[wp.bool],
    # Out:
    history_head_out: wp.array[wp.int32],
):
    env = wp.tid()
    if not env_mask_in[env]:
        return
    head = (history_head_out[env] + 1) % history_length
    if reset_mask_in[env]:
        head = 0
    history_head_out[env] = head


@wp.func
def _noisy_entries_in(noise_scale: float, start: int, stop: int, k: int):
    """How many entries of the group ``start .. stop - 1`` lie before ``k`` and draw noise."""
    if noise_scale > 0.0:
        return wp.clamp(k - start, 0, stop - start)
    return 0


@wp.func
def _noisy_entries_before(noise_scale: wp.array[float], k: int):
    """How many proprio entries before ``k`` draw noise (entries of groups with a non-zero half-width)."""
    return (_noisy_entries_in(noise_scale[0], PROPRIO_JOINT_POS, PROPRIO_JOINT_VEL, k)
            + _noisy_entries_in(noise_scale[1], PROPRIO_JOINT_VEL, PROPRIO_ROOT_ANG_VEL, k)
            + _noisy_entries_in(noise_scale[2], PROPRIO_ROOT_ANG_VEL, PROPRIO_GRAVITY, k)
            + _noisy_entries_in(noise_scale[3], PROPRIO_GRAVITY, PROPRIO_LAST_ACTION, k)
            + _noisy_entries_in(noise_scale[4], PROPRIO_LAST_ACTION, PROPRIO_SIZE, k))


@wp.func
def _proprio_noise_scale(noise_scale: wp.array[float], k: int):
    """Noise half-width of proprio entry ``k`` (its group's)."""
    if k < PROPRIO_JOINT_VEL:
        return noise_scale[0]
    if k < PROPRIO_ROOT_ANG_VEL:
        return noise_scale[1]
    if k < PROPRIO_GRAVITY:
        return noise_scale[2]
    if k < PROPRIO_LAST_ACTION:
        return noise_scale[3]
    return noise_scale[4]


@wp.kernel
def _push_history(
    # Model:
    default_pos: wp.array[float],
    noise_scale: wp.array[float],
    seed: int,
    # In:
    env_mask_in: wp.array[wp.bool],
    reset_mask_in: wp.array[wp.bool],
    step_count_in: wp.array[wp.int32],
    history_head_in: wp.array[wp.int32],
    body_quat_in: wp.array2d[wp.quat],
    body_ang_vel_in: wp.array2d[wp.vec3],
    joint_q_in: wp.array2d[float],
    joint_qd_in: wp.array2d[float],
    last_action_in: wp.array2d[float],
    # Out:
    history_out: wp.array3d[float],
):
    # One thread per proprio entry (neighbouring threads write neighbouring addresses). The env's noise stream
    # is drawn entry after entry, so entry k first skips the draws of the noisy entries before it.
    env, k = wp.tid()
    if not env_mask_in[env]:
        return
    length = history_out.shape[1]
    rng = rng_state(seed, env, step_count_in[0], _NOISE_PURPOSE)
    for _draw in range(_noisy_entries_before(noise_scale, k)):
        wp.randf(rng)
    s = _proprio_noise_scale(noise_scale, k)
    if k < PROPRIO_JOINT_VEL:
        j = k - PROPRIO_JOINT_POS
        x = joint_q_in[env, ROOT_COORD_COUNT + j] - default_pos[j]
    elif k < PROPRIO_ROOT_ANG_VEL:
        x = joint_qd_in[env, ROOT_DOF_COUNT + k - PROPRIO_JOINT_VEL]
    elif k < PROPRIO_GRAVITY:
        x = wp.quat_rotate_inv(body_quat_in[env, 0], body_ang_vel_in[env, 0])[k - PROPRIO_ROOT_ANG_VEL]
    elif k < PROPRIO_LAST_ACTION:
        x = gravity_projected(body_quat_in[env, 0])[k - PROPRIO_GRAVITY]
    else:
        x = last_action_in[env, k - PROPRIO_LAST_ACTION]
    if s > 0.0:
        x = x + s * (2.0 * wp.randf(rng) - 1.0)
    if reset_mask_in[env]:
        # A fresh episode has no past: every history slot holds its first observation.
        for h in range(length):
            history_out[env, h, k] = x
    else:
        history_out[env, history_head_in[env], k] = x


def push_history(m: TrackingModel, d: TrackingData, robot: RobotState, env_mask: wp.array,
                 reset_mask: wp.array) -> None:
    """Append this step's proprioception to ``d.history`` [E, H, 75] for the envs of ``env_mask``.

    Envs of ``reset_mask`` start a fresh episode, which has no past: they get this step in every slot instead.
    The noise of ``m.noise_scale`` is drawn per env from the key ``(m.noise_seed, env, d.step_count)``.
    """
    _check_width("history", d.history, PROPRIO_SIZE)
    _check_width("default pose", m.default_pos, JOINT_COUNT)
    env_count, length, proprio = d.history.shape
    wp.launch(_advance_history_head, dim=env_count, inputs=[length, env_mask, reset_mask], outputs=[d.history_head],
              device=d.history.device)
    wp.launch(
        _push_history, dim=(env_count, proprio),
        inputs=[m.default_pos, m.noise_scale, m.noise_seed, env_mask, reset_mask, d.step_count, d.history_head,
                robot.body_quat_w, robot.body_ang_vel_w, d.joint_q, d.joint_qd, d.last_action],
        outputs=[d.history], device=d.history.device,
    )


@wp.kernel
def _student_history(
    # In:
    history_in: wp.array3d[float],
    history_head_in: wp.array[wp.int32],
    # Out:
    obs_out: wp.array2d[float],
):
    # One thread per output entry, so that neighbouring threads write neighbouring addresses.
    env, i = wp.tid()
    length = history_in.shape[1]
    proprio = history_in.shape[2]
    slot = i // proprio
    # Slot 0 is the oldest step: head - (length - 1).
    src = (history_head_in[env] + 1 + slot) % length
    obs_out[env, i] = history_in[env, src, i - slot * proprio]


@wp.kernel
def _student_future(
    # In:
    history_size: int,
    body_quat_in: wp.array2d[wp.quat],
    ref_body_pos_in: wp.array3d[wp.vec3],
    ref_body_quat_in: wp.array3d[wp.quat],
    ref_body_lin_vel_in: wp.array3d[wp.vec3],
    ref_body_ang_vel_in: wp.array3d[wp.vec3],
    # Out:
    obs_out: wp.array2d[float],
):
    # One thread per output entry of future frame k + 1; each recomputes the vector its entry is a component of.
    env, k, i = wp.tid()
    frame = k + 1
    o = history_size + k * FUTURE_FRAME_SIZE
    p_ref_root = ref_body_pos_in[env, frame, 0]
    if i >= FUTURE_BODY_POS:
        b = (i - FUTURE_BODY_POS) // 3
        c = (i - FUTURE_BODY_POS) - 3 * b
        q_ref_root_inv = wp.quat_inverse(ref_body_quat_in[env, frame, 0])
        v = wp.quat_rotate(q_ref_root_inv, ref_body_pos_in[env, frame, b] - p_ref_root)
        obs_out[env, o + i] = v[c]
        return
    if i == FUTURE_ROOT_HEIGHT:
        obs_out[env, o + i] = p_ref_root[2]
        return
    q_root_inv = wp.quat_inverse(body_quat_in[env, 0])
    if i < FUTURE_ROOT_LIN_VEL:
        # The two columns of the 6-D rotation, with constant axes as in _put6d (same arithmetic, same bits).
        q = q_root_inv * ref_body_quat_in[env, frame, 0]
        c = i - FUTURE_ROOT_ROT
        if c < 3:
            obs_out[env, o + i] = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))[c]
        else:
            obs_out[env, o + i] = wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0))[c - 3]
    elif i < FUTURE_ROOT_ANG_VEL:
        v = wp.quat_rotate(q_root_inv, ref_body_lin_vel_in[env, frame, 0])
        obs_out[env, o + i] = v[i - FUTURE_ROOT_LIN_VEL]
    else:
        v = wp.quat_rotate(q_root_inv, ref_body_ang_vel_in[env, frame, 0])
        obs_out[env, o + i] = v[i - FUTURE_ROOT_ANG_VEL]


def student_observations(d: TrackingData, robot: RobotState, reference: ReferenceBuffers) -> None:
    """Write ``d.student`` [E, H · 75 + K · 103]: ``d.history`` oldest first, then the reference frames 1..K.

    Only the robot's root orientation is read.
    """
    env_count, length, proprio = d.history.shape
    future_count = reference.ref_body_pos_w.shape[1] - 1
    size = length * proprio + future_count * FUTURE_FRAME_SIZE
    if d.student.shape[1] != size:
        raise ValueError(f"student obs has {d.student.shape[1]} entries, layout needs {size}")
    obs = d.student
    wp.launch(_student_history, dim=(env_count, length * proprio), inputs=[d.history, d.history_head], outputs=[obs],
              device=obs.device)
    if future_count > 0:
        wp.launch(
            _student_future, dim=(env_count, future_count, FUTURE_FRAME_SIZE),
            inputs=[length * proprio, robot.body_quat_w, reference.ref_body_pos_w, reference.ref_body_quat_w,
                    reference.ref_body_lin_vel_w, reference.ref_body_ang_vel_w],
            outputs=[obs], device=obs.device,
        )


@wp.kernel
def _zero_invalid_rows(
    # In:
    valid_in: wp.array[wp.bool],
    # Out:
    rows_out: wp.array2d[float],
):
    env, k = wp.tid()
    if not valid_in[env]:
        rows_out[env, k] = 0.0


def zero_invalid_rows(valid: wp.array, rows: wp.array) -> None:
    """Zero every row of ``rows`` [E, D] whose env is not valid (non-finite state), so no NaN reaches learning."""
    wp.launch(_zero_invalid_rows, dim=rows.shape, inputs=[valid], outputs=[rows], device=rows.device)
