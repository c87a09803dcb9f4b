"""The torch FK of the G1 against MuJoCo's, and the rotation helpers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from unitracker.motion.fk import G1Kinematics
from unitracker.retarget.kinematics import (
    TorchG1Kinematics,
    matrix_from_rot6d,
    quat_xyzw_from_matrix,
    rot6d_from_matrix,
)

FK_TOLERANCE = 1e-5
"""[m]: torch FK equals MuJoCo's ``mj_kinematics`` to this, in float64 and in float32."""


@pytest.fixture(scope="module")
def random_configurations():
    rng = np.random.default_rng(0)
    limits = G1Kinematics().joint_limits
    count = 64
    joint_pos = rng.uniform(limits[:, 0], limits[:, 1], size=(count, 29))
    root_pos = rng.normal(size=(count, 3))
    root_quat = Rotation.random(count, random_state=1).as_quat()
    return root_pos, root_quat, joint_pos


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_torch_fk_equals_mujoco_fk(random_configurations, dtype):
    root_pos, root_quat, joint_pos = random_configurations
    want_pos, want_quat = G1Kinematics().body_poses(root_pos, root_quat, joint_pos)
    kin = TorchG1Kinematics(dtype=dtype)
    as_tensor = lambda a: torch.as_tensor(a, dtype=dtype)  # noqa: E731
    pos, rot = kin.forward(as_tensor(root_pos), as_tensor(Rotation.from_quat(root_quat).as_matrix()),
                           as_tensor(joint_pos))
    assert pos.shape == (64, 30, 3) and rot.shape == (64, 30, 3, 3)
    assert np.abs(pos.numpy() - want_pos).max() < FK_TOLERANCE
    quat = quat_xyzw_from_matrix(rot.double().numpy().reshape(-1, 3, 3)).reshape(64, 30, 4)
    assert np.abs(np.abs(np.sum(quat * want_quat, axis=-1)) - 1.0).max() < 1e-6  # same rotations, any sign


def test_points_are_offsets_in_link_frames(random_configurations, kinematics64):
    root_pos, root_quat, joint_pos = (torch.as_tensor(a) for a in random_configurations)
    root_rot = torch.as_tensor(Rotation.from_quat(root_quat.numpy()).as_matrix())
    pos, rot = kinematics64.forward(root_pos, root_rot, joint_pos)
    body = [6, 6, 15, 22]
    offset = torch.tensor([[0.1, 0.0, -0.02], [0.0, 0.0, 0.0], [0.0, 0.0, 0.35], [0.05, -0.01, 0.02]],
                          dtype=torch.float64)
    points, body_pos = kinematics64.points(root_pos, root_rot, joint_pos, body, offset)
    want = pos[:, body] + torch.einsum("npij,pj->npi", rot[:, body], offset)
    assert torch.allclose(points, want, atol=1e-12)
    assert torch.allclose(body_pos, pos, atol=1e-12)


def test_fk_gradients_match_finite_differences(kinematics64):
    generator = torch.Generator().manual_seed(0)
    joint_pos = (0.3 * torch.randn(2, 29, generator=generator, dtype=torch.float64)).requires_grad_(True)
    root_rot = torch.eye(3, dtype=torch.float64).expand(2, 3, 3)
    root_pos = torch.zeros(2, 3, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda q: kinematics64.forward(root_pos, root_rot, q)[0], (joint_pos,))


def test_rot6d_round_trip_and_orthonormality():
    rot = torch.as_tensor(Rotation.random(50, random_state=3).as_matrix())
    assert torch.allclose(matrix_from_rot6d(rot6d_from_matrix(rot)), rot, atol=1e-12)
    raw = torch.randn(50, 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    made = matrix_from_rot6d(raw)
    assert torch.allclose(made.transpose(-1, -2) @ made, torch.eye(3, dtype=torch.float64).expand(50, 3, 3),
                          atol=1e-12)
    assert torch.allclose(torch.linalg.det(made), torch.ones(50, dtype=torch.float64), atol=1e-12)
