"""Reset kernels: reference state initialisation (origin -> COM root velocity), buffer clearing, episode counters."""

from __future__ import annotations

import types

import numpy as np
import warp as wp

from oracle import BODY_COUNT, quat_rotate, random_scene
from structs import tracking_data, tracking_model
from unitracker.layout import ROOT_COORD_COUNT, ROOT_DOF_COUNT
from unitracker.kernels.reference import ReferenceBuffers, ReferenceConfig
from unitracker.kernels.reset import advance_episode, clear_env_buffers, reference_joint_state
from unitracker.kernels.state import RobotState, update_robot_state

TOLERANCE = 1e-5
ENV_COUNT = 6
COORD_COUNT = 30
DOF_COUNT = 29
HEIGHT_OFFSET = 0.05
SENTINEL = 7.0
MASK = np.array([True, False, True, True, False, True])


def _f32(x):
    return np.ascontiguousarray(x, dtype=np.float32)


def _reset_state(device, rng: np.random.Generator):
    scene = random_scene(rng, ENV_COUNT, future_count=2)
    reference = ReferenceBuffers(ENV_COUNT, config=ReferenceConfig(future_count=2), device=device)
    for name in ("body_pos", "body_quat", "body_lin_vel", "body_ang_vel"):
        getattr(reference, f"ref_{name}_w").assign(_f32(scene[f"ref_{name}"]))
    reference.ref_joint_pos.assign(_f32(scene["ref_joint_pos"]))
    reference.ref_joint_vel.assign(_f32(scene["ref_joint_vel"]))
    com_b = rng.normal(scale=0.1, size=(ENV_COUNT, BODY_COUNT, 3))
    actuated_index = np.sort(rng.choice(29, 23, replace=False))
    model = tracking_model(ENV_COUNT, device, body_com=com_b, actuated_index=actuated_index,
                           height_offset=HEIGHT_OFFSET)
    data = tracking_data(ENV_COUNT, device, reset_joint_q=np.full((ENV_COUNT, COORD_COUNT), SENTINEL),
                         reset_joint_qd=np.full((ENV_COUNT, DOF_COUNT), SENTINEL))
    reference_joint_state(model, data, reference, wp.array(MASK, dtype=wp.bool, device=device))
    return scene, com_b, actuated_index, data.reset_joint_q.numpy(), data.reset_joint_qd.numpy()


def test_reference_joint_state_matches_oracle(device):
    """Root pose and COM velocity v_origin + ω × (R·com_b) from frame 0, hinges through the actuated map."""
    scene, com_b, index, joint_q, joint_qd = _reset_state(device, np.random.default_rng(0))
    p, q = scene["ref_body_pos"][:, 0, 0], scene["ref_body_quat"][:, 0, 0]
    w = scene["ref_body_ang_vel"][:, 0, 0]
    v_com = scene["ref_body_lin_vel"][:, 0, 0] + np.cross(w, quat_rotate(q, com_b[:, 0]))
    want_q = np.concatenate([p + [0.0, 0.0, HEIGHT_OFFSET], q, scene["ref_joint_pos"][:, 0][:, index]], axis=-1)
    want_qd = np.concatenate([v_com, w, scene["ref_joint_vel"][:, 0][:, index]], axis=-1)
    np.testing.assert_allclose(joint_q[MASK], want_q[MASK], atol=TOLERANCE, rtol=0)
    np.testing.assert_allclose(joint_qd[MASK], want_qd[MASK], atol=TOLERANCE, rtol=0)


def test_reference_joint_state_leaves_other_envs(device):
    """Leave the joint state of envs outside the mask untouched."""
    _, _, _, joint_q, joint_qd = _reset_state(device, np.random.default_rng(1))
    np.testing.assert_array_equal(joint_q[~MASK], SENTINEL)
    np.testing.assert_array_equal(joint_qd[~MASK], SENTINEL)


def test_reset_root_velocity_round_trips_through_robot_state(device):
    """The COM twist written at reset, read back by update_robot_state, is the reference's origin velocity."""
    scene, com_b, _, joint_q, joint_qd = _reset_state(device, np.random.default_rng(2))
    env = np.flatnonzero(MASK)
    body_q = np.zeros((len(env), BODY_COUNT, 7))
    body_q[..., 6] = 1.0
    body_q[:, 0] = joint_q[env, :ROOT_COORD_COUNT]
    body_qd = np.zeros((len(env), BODY_COUNT, 6))
    body_qd[:, 0] = joint_qd[env, :ROOT_DOF_COUNT]
    model = types.SimpleNamespace(device=wp.get_device(device),
                                  body_com=wp.array(_f32(com_b[env].reshape(-1, 3)), dtype=wp.vec3, device=device))
    state = types.SimpleNamespace(
        body_q=wp.array(_f32(body_q.reshape(-1, 7)), dtype=wp.transform, device=device),
        body_qd=wp.array(_f32(body_qd.reshape(-1, 6)), dtype=wp.spatial_vector, device=device),
        joint_q=wp.array(_f32(joint_q[env].ravel()), device=device),
        joint_qd=wp.array(_f32(joint_qd[env].ravel()), device=device))
    out = RobotState(len(env), BODY_COUNT, device)
    update_robot_state(model, state, out)
    np.testing.assert_allclose(out.body_lin_vel_w.numpy()[:, 0], scene["ref_body_lin_vel"][env, 0, 0],
                               atol=TOLERANCE, rtol=0)


def test_clear_env_buffers_only_masked_envs(device):
    """Zero last action, delay line and step count of reset envs and mark them for randomisation; others keep."""
    joint_count, line_length = 23, 3
    data = tracking_data(ENV_COUNT, device, max_delay=line_length - 1,
                         last_action=np.full((ENV_COUNT, joint_count), SENTINEL),
                         action_line=np.full((ENV_COUNT, line_length, joint_count), SENTINEL),
                         episode_step=np.full(ENV_COUNT, 17), pending_randomization=np.zeros(ENV_COUNT, bool))
    clear_env_buffers(data, wp.array(MASK, dtype=wp.bool, device=device))
    last_action, action_line = data.last_action, data.action_line
    episode_step, pending = data.episode_step, data.pending_randomization
    np.testing.assert_array_equal(last_action.numpy()[MASK], 0.0)
    np.testing.assert_array_equal(action_line.numpy()[MASK], 0.0)
    np.testing.assert_array_equal(episode_step.numpy(), np.where(MASK, 0, 17))
    np.testing.assert_array_equal(pending.numpy(), MASK)
    np.testing.assert_array_equal(last_action.numpy()[~MASK], SENTINEL)
    np.testing.assert_array_equal(action_line.numpy()[~MASK], SENTINEL)


def test_advance_episode_counts_each_env_and_the_step_once(device):
    """Add one to every env's episode step and one (not E) to the global step count."""
    start = np.array([0, 5, 499, 3, 0, 12], dtype=np.int32)
    data = tracking_data(ENV_COUNT, device, episode_step=start, step_count=np.array([41]))
    for _ in range(3):
        advance_episode(data)
    np.testing.assert_array_equal(data.episode_step.numpy(), start + 3)
    np.testing.assert_array_equal(data.step_count.numpy(), [44])
