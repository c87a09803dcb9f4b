"""Observation kernels: the teacher's oracle observation, the critic's, and the student's deployable one.

Frames (suffix ``_w`` world, ``_r`` current root frame): "rotated to the local coordinate of the current pose" in
the paper is read as the **root (pelvis) frame** ``R_root`` of the robot now. Rotations are written in the 6-D
form (the first two columns of the rotation matrix), which is continuous, unlike quaternions or Euler angles.
Quaternions are (x, y, z, w). Joint positions are offsets from the default pose. ``a_{t−1}`` is the clipped action
the policy commanded at the previous control step, before any action delay.

In the root frame the robot's own tilt does not appear directly in the teacher's proprioception (the root's block is
constant); the teacher sees it against the reference, through the goal orientations ``6d(q_rootᵀ q̂_b)``, and
through the root height. The student's proprioception carries projected gravity.

Teacher (oracle), per env, in this order (:class:`ObsLayout` holds the offsets):

* ``root_height`` (1): pelvis z [m];
* per body b of 30: ``R_rootᵀ(p_b − p_root)`` (3), ``6d(q_rootᵀ q_b)`` (6), ``R_rootᵀ v_b`` (3), ``R_rootᵀ ω_b`` (3);
* ``q − q_default`` (23), ``q̇`` (23), ``a_{t−1}`` (23);
* goal per body, against reference frame t+1: ``R_rootᵀ(p̂_b − p_b)`` (3), ``6d(q_bᵀ q̂_b)`` (6),
  ``R_rootᵀ(v̂_b − v_b)`` (3), ``R_rootᵀ(ω̂_b − ω_b)`` (3), ``R_rootᵀ(p̂_b − p_root)`` (3), ``6d(q_rootᵀ q̂_b)`` (6);
* goal joints ``q̂ − q`` (23).

Critic: the teacher's observation, then privileged extras: feet contact forces in the root frame / 100 N (6),
the env's randomised parameters (8, see :mod:`unitracker.kernels.randomization`), and the clip time left [s]
clipped to [0, 1] (1).

Student (deployable): ``history_length`` steps, oldest first, of ``[q − q_default (23), q̇ (23),
R_rootᵀ ω_root (3), projected gravity (3), a_{t−1} (23)]`` (with the configured noise), then for each future frame
k = 1..K: ``ĥ_root`` (1), ``6d(q_rootᵀ q̂_root)`` (6), ``R_rootᵀ v̂_root`` (3), ``R_rootᵀ ω̂_root`` (3) — in the
current root frame — and ``R̂_rootᵀ(p̂_b − p̂_root)`` per body (90) — in the *reference* root frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from unitracker.kernels.math import gravity_projected, rng_state

__all__ = [
    "CRITIC_EXTRA_COUNT",
    "PROPRIO_COUNT",
    "ObsLayout",
    "critic_observations",
    "push_history",
    "student_observations",
    "teacher_observations",
    "zero_invalid_rows",
]

TEACHER_BODY_COUNT = 15
TEACHER_GOAL_BODY_COUNT = 24
PROPRIO_COUNT = 75
"""Entries of one student history step (23 + 23 + 3 + 3 + 23)."""
FUTURE_ROOT_COUNT = 13
CRITIC_EXTRA_COUNT = 15
_NOISE_PURPOSE = 0x0B5E


@dataclass(frozen=True)
class ObsLayout:
    """Sizes of the observation vectors (derived from the body and joint counts and the windows)."""

    body_count: int
    joint_count: int
    history_length: int
    future_count: int

    @property
    def teacher_size(self) -> int:
        b, j = self.body_count, self.joint_count
        return 1 + TEACHER_BODY_COUNT * b + 3 * j + TEACHER_GOAL_BODY_COUNT * b + j

    @property
    def critic_size(self) -> int:
        return self.teacher_size + CRITIC_EXTRA_COUNT

    @property
    def proprio_size(self) -> int:
        return 3 * self.joint_count + 6

    @property
    def future_frame_size(self) -> int:
        return FUTURE_ROOT_COUNT + 3 * self.body_count

    @property
    def student_size(self) -> int:
        return self.history_length * self.proprio_size + self.future_count * self.future_frame_size

    def describe(self) -> dict:
        """The layout as plain data (for checkpoints and ONNX metadata)."""
        return {"teacher": self.teacher_size, "critic": self.critic_size, "student": self.student_size,
                "history_length": self.history_length, "future_count": self.future_count,
                "proprio_size": self.proprio_size, "future_frame_size": self.future_frame_size,
                "body_count": self.body_count, "joint_count": self.joint_count}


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
    body_count = body_pos_in.shape[1]
    joint_count = actuated_index.shape[0]
    p_root = body_pos_in[env, 0]
    q_root = body_quat_in[env, 0]
    q_root_inv = wp.quat_inverse(q_root)
    p, q = body_pos_in[env, b], body_quat_in[env, b]
    v, w = body_lin_vel_in[env, b], body_ang_vel_in[env, b]

    o = 1 + b * 15
    _put3(obs_out, env, o, wp.quat_rotate(q_root_inv, p - p_root))
    _put6d(obs_out, env, o + 3, q_root_inv * q)
    _put3(obs_out, env, o + 9, wp.quat_rotate(q_root_inv, v))
    _put3(obs_out, env, o + 12, wp.quat_rotate(q_root_inv, w))

    p_ref = ref_body_pos_in[env, 1, b]
    q_ref = ref_body_quat_in[env, 1, b]
    o = 1 + 15 * body_count + 3 * joint_count + b * 24
    _put3(obs_out, env, o, wp.quat_rotate(q_root_inv, p_ref - p))
    _put6d(obs_out, env, o + 3, wp.quat_inverse(q) * q_ref)
    _put3(obs_out, env, o + 9, wp.quat_rotate(q_root_inv, ref_body_lin_vel_in[env, 1, b] - v))
    _put3(obs_out, env, o + 12, wp.quat_rotate(q_root_inv, ref_body_ang_vel_in[env, 1, b] - w))
    _put3(obs_out, env, o + 15, wp.quat_rotate(q_root_inv, p_ref - p_root))
    _put6d(obs_out, env, o + 18, q_root_inv * q_ref)

    if b == 0:
        obs_out[env, 0] = p_root[2]
        o = 1 + 15 * body_count
        goal = 1 + 15 * body_count + 3 * joint_count + 24 * body_count
        for j in range(joint_count):
            qj = joint_q_in[env, 7 + j]
            obs_out[env, o + j] = qj - default_pos[j]
            obs_out[env, o + joint_count + j] = joint_qd_in[env, 6 + j]
            obs_out[env, o + 2 * joint_count + j] = last_action_in[env, j]
            obs_out[env, goal + j] = ref_joint_pos_in[env, 1, actuated_index[j]] - qj


def teacher_observations(
    default_pos: wp.array, actuated_index: wp.array, env_mask: wp.array, robot, joint_q: wp.array,
    joint_qd: wp.array, last_action: wp.array, reference, obs: wp.array,
) -> None:
    """Write the teacher's oracle observation (module docstring) for the envs of ``env_mask``.

    Args:
        default_pos: Default joint positions [rad], shape [23].
        actuated_index: Index of each actuated joint among the reference's 29, shape [23], int32.
        env_mask: Envs to write, shape [E], bool; others are left unchanged.
        robot: :class:`unitracker.kernels.state.RobotState` (world frame, link origins).
        joint_q: Joint coordinates, shape [E, 30] (root 7, then 23 hinges).
        joint_qd: Joint velocities, shape [E, 29] (root 6, then 23 hinges).
        last_action: Previous action, shape [E, 23].
        reference: :class:`unitracker.kernels.reference.ReferenceBuffers` (frame 1 is the goal).
        obs: Out: shape [E, ObsLayout.teacher_size].
    """
    env_count, body_count = robot.body_pos_w.shape
    wp.launch(
        _teacher, dim=(env_count, body_count),
        inputs=[default_pos, actuated_index, env_mask, robot.body_pos_w, robot.body_quat_w, robot.body_lin_vel_w,
                robot.body_ang_vel_w, joint_q, joint_qd, last_action, reference.ref_body_pos_w,
                reference.ref_body_quat_w, reference.ref_body_lin_vel_w, reference.ref_body_ang_vel_w,
                reference.ref_joint_pos],
        outputs=[obs], device=obs.device,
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
    teacher_size = teacher_obs_in.shape[1]
    if k < teacher_size:
        obs_out[env, k] = teacher_obs_in[env, k]
        return
    e = k - teacher_size
    if e < 6:
        f = wp.quat_rotate_inv(body_quat_in[env, 0], feet_force_in[env, e // 3])
        obs_out[env, k] = f[e % 3] / 100.0
    elif e < 6 + privileged_in.shape[1]:
        obs_out[env, k] = privileged_in[env, e - 6]
    else:
        obs_out[env, k] = wp.clamp(ref_time_left_in[env], 0.0, 1.0)


def critic_observations(
    env_mask: wp.array, teacher_obs: wp.array, robot, feet_force: wp.array, privileged: wp.array,
    ref_time_left: wp.array, obs: wp.array,
) -> None:
    """Write the critic's observation: the teacher's, then the privileged extras (module docstring).

    Args:
        feet_force: Contact force per foot [N], world frame, shape [E, 2] of vec3.
        privileged: Randomised parameters per env, shape [E, 8].
        ref_time_left: Clip time left [s], shape [E].
        obs: Out: shape [E, teacher_size + 15].
    """
    env_count, size = obs.shape
    if size != teacher_obs.shape[1] + 6 + privileged.shape[1] + 1:
        needed = teacher_obs.shape[1] + 7 + privileged.shape[1]
        raise ValueError(f"critic obs has {size} entries, layout needs {needed}")
    wp.launch(_critic, dim=(env_count, size),
              inputs=[env_mask, teacher_obs, robot.body_quat_w, feet_force, privileged, ref_time_left],
              outputs=[obs], device=obs.device)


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
def _noisy_entries_before(noise_scale: wp.array[float], joint_count: int, k: int):
    """How many proprio entries before ``k`` draw noise (entries of groups with a non-zero half-width)."""
    count = int(0)
    start = int(0)
    for group in range(5):
        size = joint_count
        if group == 2 or group == 3:
            size = 3
        if noise_scale[group] > 0.0:
            count += wp.clamp(k - start, 0, size)
        start += size
    return count


@wp.func
def _proprio_noise_scale(noise_scale: wp.array[float], joint_count: int, k: int):
    """Noise half-width of proprio entry ``k`` (its group's)."""
    if k < joint_count:
        return noise_scale[0]
    if k < 2 * joint_count:
        return noise_scale[1]
    if k < 2 * joint_count + 3:
        return noise_scale[2]
    if k < 2 * joint_count + 6:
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
    joint_count = default_pos.shape[0]
    rng = rng_state(seed, env, step_count_in[0], _NOISE_PURPOSE)
    for _draw in range(_noisy_entries_before(noise_scale, joint_count, k)):
        wp.randf(rng)
    s = _proprio_noise_scale(noise_scale, joint_count, k)
    if k < joint_count:
        x = joint_q_in[env, 7 + k] - default_pos[k]
    elif k < 2 * joint_count:
        x = joint_qd_in[env, 6 + k - joint_count]
    elif k < 2 * joint_count + 3:
        x = wp.quat_rotate_inv(body_quat_in[env, 0], body_ang_vel_in[env, 0])[k - 2 * joint_count]
    elif k < 2 * joint_count + 6:
        x = gravity_projected(body_quat_in[env, 0])[k - 2 * joint_count - 3]
    else:
        x = last_action_in[env, k - 2 * joint_count - 6]
    if s > 0.0:
        x = x + s * (2.0 * wp.randf(rng) - 1.0)
    if reset_mask_in[env]:
        # A fresh episode has no past: every history slot holds its first observation.
        for h in range(length):
            history_out[env, h, k] = x
    else:
        history_out[env, history_head_in[env], k] = x


def push_history(
    default_pos: wp.array, noise_scale: wp.array, seed: int, env_mask: wp.array, reset_mask: wp.array,
    step_count: wp.array, robot, joint_q: wp.array, joint_qd: wp.array, last_action: wp.array, history: wp.array,
    history_head: wp.array,
) -> None:
    """Append this step's proprioception to the history ring of the envs of ``env_mask``; envs of ``reset_mask``
    (a fresh episode, which has no past) get it in every slot instead.

    Args:
        noise_scale: Uniform noise half-width per proprio group (joint pos, joint vel, root ang vel, gravity,
            action), shape [5] (zero for no noise).
        step_count: Global step counter, shape [1] (keys the noise RNG).
        history: Out: ring of proprio steps, shape [E, H, 75].
        history_head: Out: slot of the newest step per env, shape [E], int32.
    """
    env_count, length, proprio = history.shape
    if proprio != 3 * default_pos.shape[0] + 6:
        raise ValueError(f"history holds {proprio} entries per step, proprio needs {3 * default_pos.shape[0] + 6}")
    wp.launch(_advance_history_head, dim=env_count, inputs=[length, env_mask, reset_mask], outputs=[history_head],
              device=history.device)
    wp.launch(
        _push_history, dim=(env_count, proprio),
        inputs=[default_pos, noise_scale, seed, env_mask, reset_mask, step_count, history_head, robot.body_quat_w,
                robot.body_ang_vel_w, joint_q, joint_qd, last_action],
        outputs=[history], device=history.device,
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
    body_count = ref_body_pos_in.shape[2]
    o = history_size + k * (FUTURE_ROOT_COUNT + 3 * body_count)
    p_ref_root = ref_body_pos_in[env, frame, 0]
    if i >= FUTURE_ROOT_COUNT:
        b = (i - FUTURE_ROOT_COUNT) // 3
        c = (i - FUTURE_ROOT_COUNT) - 3 * b
        q_ref_root_inv = wp.quat_inverse(ref_body_quat_in[env, frame, 0])
        v = wp.quat_rotate(q_ref_root_inv, ref_body_pos_in[env, frame, b] - p_ref_root)
        obs_out[env, o + i] = v[c]
        return
    if i == 0:
        obs_out[env, o] = p_ref_root[2]
        return
    q_root_inv = wp.quat_inverse(body_quat_in[env, 0])
    if i < 7:
        # The two columns of the 6-D rotation, with constant axes as in _put6d (same arithmetic, same bits).
        q = q_root_inv * ref_body_quat_in[env, frame, 0]
        if i < 4:
            obs_out[env, o + i] = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))[i - 1]
        else:
            obs_out[env, o + i] = wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0))[i - 4]
    elif i < 10:
        v = wp.quat_rotate(q_root_inv, ref_body_lin_vel_in[env, frame, 0])
        obs_out[env, o + i] = v[i - 7]
    else:
        v = wp.quat_rotate(q_root_inv, ref_body_ang_vel_in[env, frame, 0])
        obs_out[env, o + i] = v[i - 10]


def student_observations(history: wp.array, history_head: wp.array, robot, reference, obs: wp.array) -> None:
    """Write the student's deployable observation: the proprio history (oldest first), then K future frames.

    Args:
        history: Proprio ring, shape [E, H, 75]; history_head: newest slot, shape [E].
        robot: :class:`unitracker.kernels.state.RobotState` (only the root orientation is read).
        reference: :class:`unitracker.kernels.reference.ReferenceBuffers`; frames 1..K are the future.
        obs: Out: shape [E, ObsLayout.student_size].
    """
    env_count, length, proprio = history.shape
    future_count = reference.ref_body_pos_w.shape[1] - 1
    frame_size = FUTURE_ROOT_COUNT + 3 * reference.ref_body_pos_w.shape[2]
    if obs.shape[1] != length * proprio + future_count * frame_size:
        raise ValueError(f"student obs has {obs.shape[1]} entries, layout needs "
                         f"{length * proprio + future_count * frame_size}")
    wp.launch(_student_history, dim=(env_count, length * proprio), inputs=[history, history_head], outputs=[obs],
              device=obs.device)
    if future_count > 0:
        wp.launch(
            _student_future, dim=(env_count, future_count, frame_size),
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
