"""Teacher, critic and student observations and the proprio history against NumPy oracles, and their invariance.

The oracles follow the module docstring of :mod:`unitracker.kernels.observations` term by term; the invariance
tests turn the whole scene about world z and move it in x and y, which no observation may notice.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import warp as wp

from oracle import (
    ACTUATED_COUNT,
    BODY_COUNT,
    JOINT_COUNT,
    gravity_projected,
    quat_conjugate,
    quat_multiply,
    quat_rotate_inv,
    random_scene,
    rotate_scene_about_z,
    rotation_6d,
)
from structs import tracking_data, tracking_model
from unitracker.layout import (
    CRITIC_FEET_FORCE,
    CRITIC_SIZE,
    FEET_COUNT,
    FUTURE_BODY_POS,
    FUTURE_FRAME_SIZE,
    FUTURE_ROOT_ANG_VEL,
    FUTURE_ROOT_LIN_VEL,
    FUTURE_ROOT_ROT,
    PRIVILEGED_SIZE,
    PROPRIO_FIELDS,
    PROPRIO_LAST_ACTION,
    PROPRIO_SIZE,
    ROOT_COORD_COUNT,
    ROOT_DOF_COUNT,
    TEACHER_BODY,
    TEACHER_GOAL,
    TEACHER_GOAL_JOINT_POS,
    TEACHER_JOINT_POS,
    TEACHER_JOINT_VEL,
    TEACHER_LAST_ACTION,
    TEACHER_SIZE,
    ObsLayout,
)
from unitracker.kernels.math import rng_state
from unitracker.kernels.observations import (
    _NOISE_PURPOSE,
    critic_observations,
    push_history,
    student_observations,
    teacher_observations,
    zero_invalid_rows,
)
from unitracker.kernels.reference import ReferenceBuffers, ReferenceConfig
from unitracker.kernels.state import RobotState

TOLERANCE = 1e-5
ENV_COUNT = 6
FUTURE_COUNT = 3
HISTORY_LENGTH = 4
SEED = 11
NOISE_SCALE = (0.02, 0.3, 0.4, 0.1, 0.0)  # per proprio group: joint pos, joint vel, root ang vel, gravity, action
PROPRIO_GROUPS = tuple(zip(PROPRIO_FIELDS, PROPRIO_FIELDS[1:] + (PROPRIO_SIZE,)))  # (start, stop) per group
SENTINEL = 7.0
LAYOUT = ObsLayout(HISTORY_LENGTH, FUTURE_COUNT)


def _f32(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float32)


class _Scene:
    """Warp buffers (RobotState, ReferenceBuffers, joints) holding one NumPy scene."""

    def __init__(self, scene: dict, device, rng: np.random.Generator):
        self.np = scene
        e = scene["body_pos"].shape[0]
        self.device = device
        self.robot = RobotState(e, BODY_COUNT, device)
        for name in ("body_pos", "body_quat", "body_lin_vel", "body_ang_vel"):
            getattr(self.robot, f"{name}_w").assign(_f32(scene[name]))
        self.reference = ReferenceBuffers(e, config=ReferenceConfig(future_count=FUTURE_COUNT), device=device)
        for name in ("body_pos", "body_quat", "body_lin_vel", "body_ang_vel"):
            getattr(self.reference, f"ref_{name}_w").assign(_f32(scene[f"ref_{name}"]))
        self.reference.ref_joint_pos.assign(_f32(scene["ref_joint_pos"]))
        self.reference.ref_joint_vel.assign(_f32(scene["ref_joint_vel"]))
        self.default_pos = rng.uniform(-0.5, 0.5, ACTUATED_COUNT)
        self.actuated_index = np.sort(rng.choice(JOINT_COUNT, ACTUATED_COUNT, replace=False))
        self.privileged = rng.normal(size=(e, PRIVILEGED_SIZE))
        self.time_left = np.resize([-0.5, 0.0, 0.3, 0.999, 1.0, 2.5], e)
        self.reference.ref_time_left.assign(_f32(self.time_left))
        self.model = tracking_model(e, device, default_pos=self.default_pos, actuated_index=self.actuated_index,
                                    noise_seed=SEED)
        self.data = tracking_data(e, device, history_length=HISTORY_LENGTH, future_count=FUTURE_COUNT,
                                  joint_q=scene["joint_q"], joint_qd=scene["joint_qd"],
                                  last_action=scene["last_action"], feet_force=scene["feet_force"],
                                  privileged=self.privileged)
        self.joint_q, self.joint_qd = self.data.joint_q, self.data.joint_qd
        self.last_action = self.data.last_action

    def mask(self, values=None) -> wp.array:
        values = np.ones(self.np["body_pos"].shape[0], dtype=bool) if values is None else values
        return wp.array(np.asarray(values, dtype=bool), dtype=wp.bool, device=self.device)

    def teacher(self, mask=None, fill: float = 0.0) -> wp.array:
        obs = wp.full((self.robot.finite.shape[0], LAYOUT.teacher_size), fill, dtype=float, device=self.device)
        teacher_observations(self.model, dataclasses.replace(self.data, teacher=obs), self.robot, self.reference,
                             self.mask(mask))
        return obs

    def critic(self, teacher: wp.array, mask=None, fill: float = 0.0) -> wp.array:
        obs = wp.full((teacher.shape[0], LAYOUT.critic_size), fill, dtype=float, device=self.device)
        critic_observations(dataclasses.replace(self.data, teacher=teacher, critic=obs), self.robot, self.reference,
                            self.mask(mask))
        return obs

    def history(self) -> tuple[wp.array, wp.array]:
        e = self.robot.finite.shape[0]
        return (wp.zeros((e, HISTORY_LENGTH, PROPRIO_SIZE), dtype=float, device=self.device),
                wp.zeros(e, dtype=wp.int32, device=self.device))

    def push(self, history, head, reset, *, noise=(0.0,) * 5, step: int = 0, mask=None) -> None:
        model = dataclasses.replace(self.model, noise_scale=wp.array(_f32(noise), device=self.device))
        data = dataclasses.replace(self.data, history=history, history_head=head,
                                   step_count=wp.array([step], dtype=wp.int32, device=self.device))
        push_history(model, data, self.robot, self.mask(mask), self.mask(reset))

    def student(self, history, head) -> wp.array:
        obs = wp.zeros((history.shape[0], LAYOUT.student_size), dtype=float, device=self.device)
        student_observations(dataclasses.replace(self.data, history=history, history_head=head, student=obs),
                             self.robot, self.reference)
        return obs


# Oracles -----------------------------------------------------------------------------------------------------------


def _teacher_oracle(s: _Scene) -> np.ndarray:
    n = s.np
    p, q, v, w = n["body_pos"], n["body_quat"], n["body_lin_vel"], n["body_ang_vel"]
    p_root, q_root = p[:, :1], q[:, :1]
    root_inv = np.broadcast_to(quat_conjugate(q_root), q.shape)
    bodies = np.concatenate([
        quat_rotate_inv(q_root, p - p_root), rotation_6d(quat_multiply(root_inv, q)),
        quat_rotate_inv(q_root, v), quat_rotate_inv(q_root, w)], axis=-1)
    hinge_q, hinge_qd = n["joint_q"][:, ROOT_COORD_COUNT:], n["joint_qd"][:, ROOT_DOF_COUNT:]
    goal_p, goal_q = n["ref_body_pos"][:, 1], n["ref_body_quat"][:, 1]
    goal = np.concatenate([
        quat_rotate_inv(q_root, goal_p - p),
        rotation_6d(quat_multiply(quat_conjugate(q), goal_q)),
        quat_rotate_inv(q_root, n["ref_body_lin_vel"][:, 1] - v),
        quat_rotate_inv(q_root, n["ref_body_ang_vel"][:, 1] - w),
        quat_rotate_inv(q_root, goal_p - p_root),
        rotation_6d(quat_multiply(root_inv, goal_q))], axis=-1)
    goal_joints = n["ref_joint_pos"][:, 1][:, s.actuated_index] - hinge_q
    e = p.shape[0]
    return np.concatenate([p[:, 0, 2:3], bodies.reshape(e, -1), hinge_q - s.default_pos, hinge_qd,
                           n["last_action"], goal.reshape(e, -1), goal_joints], axis=-1)


def _critic_extras_oracle(s: _Scene) -> np.ndarray:
    feet = quat_rotate_inv(s.np["body_quat"][:, :1], s.np["feet_force"]) / 100.0
    return np.concatenate([feet.reshape(-1, 3 * FEET_COUNT), s.privileged, np.clip(s.time_left, 0.0, 1.0)[:, None]],
                          axis=-1)


def _proprio_oracle(s: _Scene) -> np.ndarray:
    n = s.np
    q_root = n["body_quat"][:, 0]
    return np.concatenate([n["joint_q"][:, ROOT_COORD_COUNT:] - s.default_pos, n["joint_qd"][:, ROOT_DOF_COUNT:],
                           quat_rotate_inv(q_root, n["body_ang_vel"][:, 0]), gravity_projected(q_root),
                           n["last_action"]], axis=-1)


def _future_oracle(s: _Scene) -> np.ndarray:
    """Frames 1..K: root height, root rotation, velocities in the current root frame; bodies in the reference's."""
    n = s.np
    q_root = n["body_quat"][:, None, 0]
    frames = slice(1, FUTURE_COUNT + 1)
    ref_p, ref_q = n["ref_body_pos"][:, frames], n["ref_body_quat"][:, frames]
    ref_root_p, ref_root_q = ref_p[:, :, :1], ref_q[:, :, :1]
    root = np.concatenate([
        ref_p[:, :, 0, 2:3],
        rotation_6d(quat_multiply(np.broadcast_to(quat_conjugate(q_root), ref_q[:, :, 0].shape), ref_q[:, :, 0])),
        quat_rotate_inv(q_root, n["ref_body_lin_vel"][:, frames, 0]),
        quat_rotate_inv(q_root, n["ref_body_ang_vel"][:, frames, 0])], axis=-1)
    bodies = quat_rotate_inv(ref_root_q, ref_p - ref_root_p).reshape(ref_p.shape[0], FUTURE_COUNT, -1)
    return np.concatenate([root, bodies], axis=-1).reshape(ref_p.shape[0], -1)


@pytest.fixture
def scene(device) -> _Scene:
    rng = np.random.default_rng(5)
    return _Scene(random_scene(rng, ENV_COUNT, FUTURE_COUNT), device, rng)


# Layout ------------------------------------------------------------------------------------------------------------


def test_layout_sizes_match_the_documented_blocks():
    """Count the documented blocks: 1 + 15·30 + 3·23 + 24·30 + 23 teacher, + 15 critic, 75 proprio, 103 future."""
    assert LAYOUT.teacher_size == TEACHER_SIZE == 1 + 15 * 30 + 3 * 23 + 24 * 30 + 23
    assert LAYOUT.critic_size == CRITIC_SIZE == LAYOUT.teacher_size + 6 + PRIVILEGED_SIZE + 1
    assert CRITIC_SIZE - CRITIC_FEET_FORCE == 6 + PRIVILEGED_SIZE + 1 and PRIVILEGED_SIZE == 8
    assert LAYOUT.proprio_size == PROPRIO_SIZE == 23 + 23 + 3 + 3 + 23
    assert LAYOUT.future_frame_size == FUTURE_FRAME_SIZE == 1 + 6 + 3 + 3 + 3 * 30
    assert LAYOUT.student_size == HISTORY_LENGTH * 75 + FUTURE_COUNT * LAYOUT.future_frame_size
    assert (LAYOUT.body_count, LAYOUT.joint_count) == (BODY_COUNT, ACTUATED_COUNT) == (30, 23)


# Teacher and critic ------------------------------------------------------------------------------------------------


_TEACHER_BLOCKS = {  # name: (start, stop) in the teacher vector
    "root_height": (0, TEACHER_BODY),
    "bodies": (TEACHER_BODY, TEACHER_JOINT_POS),
    "joint_pos": (TEACHER_JOINT_POS, TEACHER_JOINT_VEL),
    "joint_vel": (TEACHER_JOINT_VEL, TEACHER_LAST_ACTION),
    "last_action": (TEACHER_LAST_ACTION, TEACHER_GOAL),
    "goal_bodies": (TEACHER_GOAL, TEACHER_GOAL_JOINT_POS),
    "goal_joints": (TEACHER_GOAL_JOINT_POS, TEACHER_SIZE),
}


@pytest.mark.parametrize("block", list(_TEACHER_BLOCKS))
def test_teacher_block_matches_oracle(scene, block):
    """Match every block of the teacher layout (root frame, 6-D rotations, goal frame 1, joint map) to the oracle."""
    start, stop = _TEACHER_BLOCKS[block]
    got = scene.teacher().numpy()
    want = _teacher_oracle(scene)
    assert want.shape == got.shape
    np.testing.assert_allclose(got[:, start:stop], want[:, start:stop], atol=TOLERANCE, rtol=0, err_msg=block)


def test_teacher_goal_reads_frame_one(scene):
    """Change reference frames 0 and 2: the goal part stays; change frame 1: it moves."""
    before = scene.teacher().numpy()
    for frame in (0, 2):
        scene.np["ref_body_pos"][:, frame] += 1.0
        scene.np["ref_joint_pos"][:, frame] += 1.0
    scene.reference.ref_body_pos_w.assign(_f32(scene.np["ref_body_pos"]))
    scene.reference.ref_joint_pos.assign(_f32(scene.np["ref_joint_pos"]))
    np.testing.assert_array_equal(scene.teacher().numpy(), before)
    scene.np["ref_body_pos"][:, 1] += 1.0
    scene.reference.ref_body_pos_w.assign(_f32(scene.np["ref_body_pos"]))
    goal = slice(TEACHER_GOAL, TEACHER_GOAL_JOINT_POS)
    assert not np.allclose(scene.teacher().numpy()[:, goal], before[:, goal])


def test_teacher_writes_only_masked_envs(scene):
    """Leave the rows of envs outside the mask untouched."""
    mask = np.array([True, False, True, False, False, True])
    got = scene.teacher(mask, fill=SENTINEL).numpy()
    np.testing.assert_array_equal(got[~mask], SENTINEL)
    np.testing.assert_allclose(got[mask], _teacher_oracle(scene)[mask], atol=TOLERANCE, rtol=0)


def test_critic_is_teacher_then_privileged_extras(scene):
    """Copy the teacher, then feet forces in the root frame / 100 N, the privileged 8, and time left in [0, 1]."""
    teacher = scene.teacher()
    got = scene.critic(teacher).numpy()
    np.testing.assert_array_equal(got[:, :LAYOUT.teacher_size], teacher.numpy())
    np.testing.assert_allclose(got[:, LAYOUT.teacher_size:], _critic_extras_oracle(scene), atol=TOLERANCE, rtol=0)


def test_critic_writes_only_masked_envs(scene):
    """Leave the critic rows of envs outside the mask untouched."""
    mask = np.array([False, True, True, False, True, False])
    got = scene.critic(scene.teacher(), mask, fill=SENTINEL).numpy()
    np.testing.assert_array_equal(got[~mask], SENTINEL)


def test_critic_rejects_a_wrong_size(scene):
    """Raise ValueError when the critic buffer does not hold teacher + 15 entries."""
    teacher = scene.teacher()
    obs = wp.zeros((ENV_COUNT, LAYOUT.critic_size - 1), dtype=float, device=scene.device)
    with pytest.raises(ValueError):
        critic_observations(dataclasses.replace(scene.data, teacher=teacher, critic=obs), scene.robot, scene.reference,
                            scene.mask())


def test_zero_invalid_rows(scene):
    """Zero the rows of invalid envs and leave valid rows bitwise unchanged."""
    teacher = scene.teacher()
    before = teacher.numpy().copy()  # CPU numpy() is a view of the array
    valid = np.array([True, False, True, True, False, True])
    zero_invalid_rows(scene.mask(valid), teacher)
    after = teacher.numpy()
    np.testing.assert_array_equal(after[~valid], 0.0)
    np.testing.assert_array_equal(after[valid], before[valid])


# History -----------------------------------------------------------------------------------------------------------


def test_reset_push_fills_every_slot(scene):
    """A reset env gets this step's proprio (exact, noise off) in every slot, and the newest slot is 0."""
    history, head = scene.history()
    history.fill_(SENTINEL)
    head.fill_(2)
    scene.push(history, head, np.ones(ENV_COUNT, bool))
    want = _proprio_oracle(scene)
    got = history.numpy()
    for slot in range(HISTORY_LENGTH):
        np.testing.assert_allclose(got[:, slot], want, atol=TOLERANCE, rtol=0, err_msg=f"slot {slot}")
    np.testing.assert_array_equal(head.numpy(), 0)


def test_push_writes_the_next_slot_of_running_envs(scene):
    """Envs not reset write only slot head + 1 (wrapping); reset envs refill all slots; other slots stay."""
    history, head = scene.history()
    history.fill_(SENTINEL)
    start = np.array([0, 1, 3, 3, 2, 0], dtype=np.int32)
    head.assign(start)
    reset = np.array([False, False, False, True, False, True])
    scene.push(history, head, reset)
    want = _proprio_oracle(scene)
    got = history.numpy()
    new_head = np.where(reset, 0, (start + 1) % HISTORY_LENGTH)
    np.testing.assert_array_equal(head.numpy(), new_head)
    for e in range(ENV_COUNT):
        for slot in range(HISTORY_LENGTH):
            if reset[e] or slot == new_head[e]:
                np.testing.assert_allclose(got[e, slot], want[e], atol=TOLERANCE, rtol=0)
            else:
                np.testing.assert_array_equal(got[e, slot], SENTINEL)


def test_push_leaves_envs_outside_the_mask(scene):
    """Envs outside ``env_mask`` keep their history and head bitwise, reset flag or not."""
    history, head = scene.history()
    history.fill_(SENTINEL)
    head.assign(np.array([1, 3, 3, 0, 1, 2], dtype=np.int32))
    mask = np.array([True, False, True, False, True, False])
    reset = np.array([False, True, True, False, False, False])
    scene.push(history, head, reset, mask=mask)
    np.testing.assert_array_equal(history.numpy()[~mask], SENTINEL)
    np.testing.assert_array_equal(head.numpy()[~mask], [3, 0, 2])
    np.testing.assert_array_equal(head.numpy()[mask], [2, 0, 2])
    np.testing.assert_allclose(history.numpy()[2], np.tile(_proprio_oracle(scene)[2], (HISTORY_LENGTH, 1)),
                               atol=TOLERANCE, rtol=0)


def _noisy_push(scene, step: int) -> np.ndarray:
    history, head = scene.history()
    scene.push(history, head, np.ones(ENV_COUNT, bool), noise=NOISE_SCALE, step=step)
    return history.numpy()


def test_noise_stays_within_half_widths(scene):
    """With noise on, each group's offset from the clean proprio is within its half-width; zero width is exact."""
    noisy = _noisy_push(scene, step=3)[:, 0]
    offset = noisy - _proprio_oracle(scene)
    for (start, stop), width in zip(PROPRIO_GROUPS, NOISE_SCALE):
        group = offset[:, start:stop]
        assert np.all(np.abs(group) <= width + TOLERANCE), (start, width)
        if width == 0.0:
            np.testing.assert_allclose(group, 0.0, atol=TOLERANCE)
        else:
            assert np.abs(group).max() > 0.1 * width, (start, width)  # noise is applied at all


def test_noise_differs_per_entry_and_step_and_repeats_per_key(scene):
    """Draw fresh noise for every entry and every step; the same (seed, env, step) key gives the same values."""
    first = _noisy_push(scene, step=3)
    offset = first[:, 0] - _proprio_oracle(scene)
    joint_pos = slice(*PROPRIO_GROUPS[0])
    assert len(np.unique(np.round(offset[:, joint_pos], 7))) > 23  # not one offset shared by the entries
    for slot in range(1, HISTORY_LENGTH):  # a reset env's slots hold one and the same noisy step
        np.testing.assert_array_equal(first[:, slot], first[:, 0])
    np.testing.assert_array_equal(_noisy_push(scene, step=3), first)
    noisy = slice(0, PROPRIO_LAST_ACTION)  # the action group has no noise
    assert not np.allclose(_noisy_push(scene, step=4)[:, 0, noisy], first[:, 0, noisy])


@wp.kernel
def _noise_stream(seed: int, step: int, purpose: int, draws_out: wp.array2d[float]):
    env = wp.tid()
    rng = rng_state(seed, env, step, purpose)
    for n in range(draws_out.shape[1]):
        draws_out[env, n] = wp.randf(rng)


def test_noise_takes_the_env_stream_in_entry_order(scene, device):
    """The noisy entries take the draws of the env's (seed, env, step) stream in entry order, zero-width groups
    drawing none: entry k's offset is s·(2u − 1) with u the stream's draw number (noisy entries before k)."""
    draws = wp.zeros((ENV_COUNT, PROPRIO_SIZE), dtype=float, device=device)
    wp.launch(_noise_stream, dim=ENV_COUNT, inputs=[SEED, 3, _NOISE_PURPOSE], outputs=[draws], device=device)
    scale = np.concatenate([np.full(stop - start, width) for (start, stop), width in zip(PROPRIO_GROUPS, NOISE_SCALE)])
    number = np.cumsum(scale > 0.0) - 1
    want = np.where(scale > 0.0, scale * (2.0 * draws.numpy()[:, np.maximum(number, 0)] - 1.0), 0.0)
    offset = _noisy_push(scene, step=3)[:, 0] - _proprio_oracle(scene)
    np.testing.assert_allclose(offset, want, atol=TOLERANCE, rtol=0)


# Student -----------------------------------------------------------------------------------------------------------


def test_student_history_is_oldest_first(scene):
    """After H + 2 pushes with step-coded actions, the history block holds the last H steps, oldest first."""
    history, head = scene.history()
    pushes = HISTORY_LENGTH + 2
    for k in range(pushes):
        scene.np["last_action"][:] = 100.0 * k + np.arange(ACTUATED_COUNT)
        scene.last_action.assign(_f32(scene.np["last_action"]))
        scene.push(history, head, np.full(ENV_COUNT, k == 0))
    obs = scene.student(history, head).numpy()
    block = obs[:, :LAYOUT.student_future].reshape(ENV_COUNT, HISTORY_LENGTH, PROPRIO_SIZE)
    steps = np.arange(pushes - HISTORY_LENGTH, pushes)
    want = 100.0 * steps[:, None] + np.arange(ACTUATED_COUNT)
    action, other = slice(PROPRIO_LAST_ACTION, None), slice(0, PROPRIO_LAST_ACTION)
    np.testing.assert_allclose(block[:, :, action], np.broadcast_to(want, block[:, :, action].shape), atol=TOLERANCE)
    np.testing.assert_allclose(block[:, -1, other], _proprio_oracle(scene)[:, other], atol=TOLERANCE, rtol=0)


def test_student_future_frames_match_oracle(scene):
    """Frames 1..K: height, root 6-D rotation and velocities in the current root frame, bodies in the reference's."""
    history, head = scene.history()
    scene.push(history, head, np.ones(ENV_COUNT, bool))
    obs = scene.student(history, head).numpy()
    assert obs.shape == (ENV_COUNT, LAYOUT.student_size)
    np.testing.assert_allclose(obs[:, LAYOUT.student_future:], _future_oracle(scene), atol=TOLERANCE, rtol=0)


@wp.func
def _put3_row(out: wp.array2d[float], env: int, offset: int, v: wp.vec3):
    for c in range(3):
        out[env, offset + c] = v[c]


@wp.kernel
def _student_rows(
    history_in: wp.array3d[float],
    history_head_in: wp.array[wp.int32],
    body_quat_in: wp.array2d[wp.quat],
    ref_body_pos_in: wp.array3d[wp.vec3],
    ref_body_quat_in: wp.array3d[wp.quat],
    ref_body_lin_vel_in: wp.array3d[wp.vec3],
    ref_body_ang_vel_in: wp.array3d[wp.vec3],
    obs_out: wp.array2d[float],
):
    # The straightforward formulation (one thread per history slot or future frame, writing its whole block): the
    # coalesced kernels must reproduce it bit for bit.
    env, slot = wp.tid()
    length, proprio = history_in.shape[1], history_in.shape[2]
    if slot < length:
        src = (history_head_in[env] + 1 + slot) % length
        for k in range(proprio):
            obs_out[env, slot * proprio + k] = history_in[env, src, k]
        return
    frame = slot - length + 1
    body_count = ref_body_pos_in.shape[2]
    o = length * proprio + (frame - 1) * FUTURE_FRAME_SIZE
    q_root_inv = wp.quat_inverse(body_quat_in[env, 0])
    p_ref_root = ref_body_pos_in[env, frame, 0]
    q_ref_root = ref_body_quat_in[env, frame, 0]
    obs_out[env, o] = p_ref_root[2]
    q = q_root_inv * q_ref_root
    _put3_row(obs_out, env, o + FUTURE_ROOT_ROT, wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0)))
    _put3_row(obs_out, env, o + FUTURE_ROOT_ROT + 3, wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0)))
    _put3_row(obs_out, env, o + FUTURE_ROOT_LIN_VEL, wp.quat_rotate(q_root_inv, ref_body_lin_vel_in[env, frame, 0]))
    _put3_row(obs_out, env, o + FUTURE_ROOT_ANG_VEL, wp.quat_rotate(q_root_inv, ref_body_ang_vel_in[env, frame, 0]))
    q_ref_root_inv = wp.quat_inverse(q_ref_root)
    for b in range(body_count):
        rel = ref_body_pos_in[env, frame, b] - p_ref_root
        _put3_row(obs_out, env, o + FUTURE_BODY_POS + 3 * b, wp.quat_rotate(q_ref_root_inv, rel))


def test_student_equals_the_row_per_thread_formulation_bitwise(scene, device):
    """Random history ring and heads: every entry equals the one-thread-per-block version's, bit for bit."""
    rng = np.random.default_rng(12)
    history = wp.array(_f32(rng.normal(size=(ENV_COUNT, HISTORY_LENGTH, PROPRIO_SIZE))), device=device)
    head = wp.array(rng.integers(0, HISTORY_LENGTH, ENV_COUNT).astype(np.int32), device=device)
    obs = scene.student(history, head).numpy()
    rows = wp.full((ENV_COUNT, LAYOUT.student_size), np.nan, dtype=float, device=device)
    r = scene.reference
    wp.launch(_student_rows, dim=(ENV_COUNT, HISTORY_LENGTH + FUTURE_COUNT),
              inputs=[history, head, scene.robot.body_quat_w, r.ref_body_pos_w, r.ref_body_quat_w,
                      r.ref_body_lin_vel_w, r.ref_body_ang_vel_w], outputs=[rows], device=device)
    np.testing.assert_array_equal(obs.view(np.uint32), rows.numpy().view(np.uint32))


def test_student_rejects_a_wrong_size(scene):
    history, head = scene.history()
    obs = wp.zeros((ENV_COUNT, LAYOUT.student_size - 1), dtype=float, device=scene.device)
    with pytest.raises(ValueError, match="student obs"):
        student_observations(dataclasses.replace(scene.data, history=history, history_head=head, student=obs),
                             scene.robot, scene.reference)


# Invariance --------------------------------------------------------------------------------------------------------


@pytest.fixture
def turned(scene, device) -> _Scene:
    rng = np.random.default_rng(6)
    other = _Scene(rotate_scene_about_z(scene.np, rng.uniform(-np.pi, np.pi), tuple(rng.uniform(-3.0, 3.0, 2))),
                   device, np.random.default_rng(0))
    for name in ("default_pos", "actuated_index", "model", "privileged", "time_left"):
        setattr(other, name, getattr(scene, name))
    other.data.privileged.assign(_f32(scene.privileged))
    other.reference.ref_time_left.assign(_f32(scene.time_left))
    return other


def test_teacher_is_invariant_to_turning_and_moving_the_scene(scene, turned):
    """Turn every body and reference frame about world z and shift them in x, y: the teacher obs stays."""
    assert not np.allclose(turned.np["body_pos"], scene.np["body_pos"])
    np.testing.assert_allclose(turned.teacher().numpy(), scene.teacher().numpy(), atol=TOLERANCE, rtol=0)


def test_critic_is_invariant_to_turning_and_moving_the_scene(scene, turned):
    """The critic's teacher part and its root-frame feet forces stay when the scene (forces included) turns."""
    a, b = scene.critic(scene.teacher()).numpy(), turned.critic(turned.teacher()).numpy()
    np.testing.assert_allclose(b, a, atol=TOLERANCE, rtol=0)


def test_student_is_invariant_to_turning_and_moving_the_scene(scene, turned):
    """The student obs (history from the turned robot, future frames from the turned reference) stays."""
    observations = []
    for s in (scene, turned):
        history, head = s.history()
        s.push(history, head, np.ones(ENV_COUNT, bool))
        observations.append(s.student(history, head).numpy())
    np.testing.assert_allclose(observations[1], observations[0], atol=TOLERANCE, rtol=0)
