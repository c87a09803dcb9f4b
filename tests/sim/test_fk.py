"""Newton's FK of the USD-built, wrist-locked G1 equals MuJoCo's FK of the source MJCF."""

from __future__ import annotations

import numpy as np

from unitracker import robot
from unitracker.motion.fk import G1Kinematics
from unitracker.sim.builder import SimConfig, build_model

FK_TOLERANCE = 1e-4  # [m]
CONFIG_COUNT = 20


def test_fk_matches_mjcf_for_random_configurations(device):
    """Set 20 random root poses and hinge angles in 20 worlds: every body position agrees within 1e-4 m."""
    import newton
    import warp as wp

    rng = np.random.default_rng(0)
    model, layout = build_model(SimConfig(world_count=CONFIG_COUNT), device=device)
    kinematics = G1Kinematics()
    limits = kinematics.joint_limits
    actuated = robot.actuated_indices()
    joint_pos = rng.uniform(limits[:, 0], limits[:, 1], size=(CONFIG_COUNT, len(robot.JOINT_NAMES)))
    joint_pos[:, [i for i in range(len(robot.JOINT_NAMES)) if i not in actuated]] = 0.0  # wrists are locked
    root_pos = rng.uniform(-1.0, 1.0, size=(CONFIG_COUNT, 3))
    root_quat = rng.normal(size=(CONFIG_COUNT, 4))
    root_quat /= np.linalg.norm(root_quat, axis=1, keepdims=True)

    joint_q = np.concatenate([root_pos, root_quat, joint_pos[:, actuated]], axis=1).astype(np.float32)
    state = model.state()
    state.joint_q.assign(joint_q.reshape(-1))
    newton.eval_fk(model, state.joint_q, state.joint_qd, state)
    body_q = state.body_q.numpy().reshape(CONFIG_COUNT, layout.body_count, 7)

    expected, expected_quat = kinematics.body_poses(root_pos, root_quat, joint_pos)
    assert np.max(np.abs(body_q[..., :3] - expected)) < FK_TOLERANCE
    # Orientations agree up to sign.
    dots = np.abs(np.sum(body_q[..., 3:] * expected_quat, axis=-1))
    assert np.min(dots) > 1.0 - 1e-5
    wp.synchronize()
