"""Differentiable forward kinematics of the G1 in torch, read from the compiled MuJoCo model of ``assets/mjcf/g1.xml``.

The body tree, the fixed link offsets (``body_pos``, ``body_quat``), the hinge axes and anchors (``jnt_axis``,
``jnt_pos``) come from :class:`mujoco.MjModel`; nothing is restated here. Link ``b`` with parent ``p`` and hinge
angle ``q``::

    R_b = R_p · R0_b · Rot(a_b, q)
    x_b = x_p + R_p · o_b + R_p · R0_b · (c_b - Rot(a_b, q) · c_b)

with ``o_b``/``R0_b`` the body offset and rotation in the parent frame, ``a_b`` the joint axis and ``c_b`` the
joint anchor in the body frame (zero for every G1 joint). The pelvis pose is the floating base's. This equals
:class:`unitracker.motion.fk.G1Kinematics` (MuJoCo's ``mj_kinematics``) to 1e-5 m (``tests/retarget``).

Rotation helpers for the retargeter live here too: the continuous 6-D rotation parameterisation (the first two
columns of the rotation matrix, Gram-Schmidt-orthonormalised) and matrix → (x, y, z, w) quaternion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from unitracker import robot
from unitracker.asset import G1_MJCF_PATH

__all__ = ["TorchG1Kinematics", "matrix_from_rot6d", "quat_xyzw_from_matrix", "rot6d_from_matrix"]


def _quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix [3, 3] of a MuJoCo (w, x, y, z) quaternion (normalised first)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=np.float64)[[1, 2, 3, 0]]).as_matrix()


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class TorchG1Kinematics:
    """Batched, differentiable FK of the 29-DoF G1 (wrists free).

    Args:
        mjcf_path: The MJCF (default ``assets/mjcf/g1.xml``); its joint and body order must be
            :data:`unitracker.robot.JOINT_NAMES` / :data:`unitracker.robot.BODY_NAMES`.
        device: Torch device of the constants (and of the inputs).
        dtype: Torch dtype of the constants (and of the inputs).
    """

    def __init__(self, mjcf_path: Path = G1_MJCF_PATH, *, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32):
        import mujoco

        model = mujoco.MjModel.from_xml_path(str(mjcf_path))
        joints = tuple(model.joint(j).name for j in range(1, model.njnt))
        bodies = tuple(model.body(b).name for b in range(1, model.nbody))
        if joints != robot.JOINT_NAMES or bodies != robot.BODY_NAMES:
            raise ValueError(f"{mjcf_path}: joint or body order differs from unitracker.robot")
        self.model = model
        self.device = torch.device(device)
        self.dtype = dtype
        body_count = model.nbody - 1
        self.parent = [int(model.body_parentid[b]) - 1 for b in range(1, model.nbody)]
        """Parent index of each link in :data:`unitracker.robot.BODY_NAMES` (-1 for the pelvis)."""
        self.joint_of_body = [-1] * body_count
        """Hinge index (into the 29 joints) that moves each link, -1 for the pelvis."""
        offset = np.zeros((body_count, 3))
        rest = np.tile(np.eye(3), (body_count, 1, 1))
        rest_k = np.zeros((body_count, 3, 3))
        rest_k2 = np.zeros((body_count, 3, 3))
        anchor = np.zeros((body_count, 3))
        for b in range(1, model.nbody):
            i = b - 1
            if model.body_jntnum[b] != 1:
                raise ValueError(f"{mjcf_path}: body {bodies[i]!r} has {model.body_jntnum[b]} joints, expected 1")
            jnt = int(model.body_jntadr[b])
            if model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE:
                if self.parent[i] != -1:
                    raise ValueError(f"{mjcf_path}: free joint below the root ({bodies[i]!r})")
                continue
            if model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ValueError(f"{mjcf_path}: joint {model.joint(jnt).name!r} is not a hinge")
            self.joint_of_body[i] = jnt - 1
            offset[i] = model.body_pos[b]
            rest[i] = _quat_wxyz_to_matrix(np.asarray(model.body_quat[b], dtype=np.float64))
            k = _skew(np.asarray(model.jnt_axis[jnt], dtype=np.float64))
            rest_k[i] = rest[i] @ k
            rest_k2[i] = rest[i] @ k @ k
            anchor[i] = model.jnt_pos[jnt]
        as_tensor = lambda a: torch.as_tensor(a, dtype=dtype, device=self.device)  # noqa: E731
        self._offset = as_tensor(offset)
        self._rest = as_tensor(rest)
        self._rest_k = as_tensor(rest_k)
        self._rest_k2 = as_tensor(rest_k2)
        self._anchor = as_tensor(anchor)
        self._has_anchor = bool(np.abs(anchor).max() > 0.0)
        self.joint_limits = as_tensor(np.asarray(model.jnt_range[1:], dtype=np.float64))
        """Joint limits [rad], shape [29, 2] (lower, upper)."""

    @property
    def body_count(self) -> int:
        """Links (30)."""
        return len(self.parent)

    def _forward_soa(self, root_pos: torch.Tensor, root_rot: torch.Tensor, joint_pos: torch.Tensor
                     ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Per link, position [3, N] and rotation [3, 3, N]: the batch axis last, so that the 3×3 products are
        elementwise over long contiguous rows (torch's batched matmul of tiny matrices is ~40x slower on CPU)."""
        sin, cos = torch.sin(joint_pos).T, 1.0 - torch.cos(joint_pos).T  # [29, N]
        positions, rotations = [root_pos.T], [root_rot.permute(1, 2, 0)]
        for i in range(1, self.body_count):
            p, j = self.parent[i], self.joint_of_body[i]
            local = (self._rest[i][..., None] + self._rest_k[i][..., None] * sin[j]
                     + self._rest_k2[i][..., None] * cos[j])  # R0 · Rot(a, q), [3, 3, N]
            parent_rot = rotations[p]
            pos = positions[p] + (parent_rot * self._offset[i][None, :, None]).sum(1)
            if self._has_anchor:
                shift = (self._rest[i] @ self._anchor[i])[:, None] - (local * self._anchor[i][None, :, None]).sum(1)
                pos = pos + (parent_rot * shift[None]).sum(1)
            positions.append(pos)
            rotations.append((parent_rot[:, :, None] * local[None]).sum(1))
        return positions, rotations

    def forward(self, root_pos: torch.Tensor, root_rot: torch.Tensor, joint_pos: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Link-frame poses.

        Args:
            root_pos: Pelvis positions [m], shape [N, 3], world frame.
            root_rot: Pelvis rotation matrices (body → world), shape [N, 3, 3].
            joint_pos: Joint positions [rad], shape [N, 29], :data:`unitracker.robot.JOINT_NAMES` order.

        Returns:
            ``(body_pos_w [N, 30, 3], body_rot_w [N, 30, 3, 3])`` in :data:`unitracker.robot.BODY_NAMES` order.
        """
        positions, rotations = self._forward_soa(root_pos, root_rot, joint_pos)
        return torch.stack(positions).permute(2, 0, 1), torch.stack(rotations).permute(3, 0, 1, 2)

    def points(self, root_pos: torch.Tensor, root_rot: torch.Tensor, joint_pos: torch.Tensor,
               body_index: list[int], offset: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World positions of points fixed on links, and the link positions.

        Args:
            root_pos, root_rot, joint_pos: As for :meth:`forward`.
            body_index: Link of each point, length P.
            offset: Each point in its link's frame [m], shape [P, 3].

        Returns:
            ``(points [N, P, 3], body_pos_w [N, 30, 3])``, world frame.
        """
        positions, rotations = self._forward_soa(root_pos, root_rot, joint_pos)
        groups: dict[int, list[int]] = {}
        for k, b in enumerate(body_index):
            groups.setdefault(int(b), []).append(k)
        parts, order = [], []
        for b, ks in groups.items():
            local = offset[ks]  # [k, 3]
            parts.append(positions[b][None] + (rotations[b][None] * local[:, None, :, None]).sum(2))  # [k, 3, N]
            order += ks
        stacked = torch.cat(parts) if len(parts) > 1 else parts[0]
        inverse = torch.as_tensor(np.argsort(order), device=stacked.device)
        return stacked[inverse].permute(2, 0, 1), torch.stack(positions).permute(2, 0, 1)


def matrix_from_rot6d(rot6d: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from the 6-D parameterisation (Zhou et al. 2019), shape [..., 6] -> [..., 3, 3].

    The 6 numbers are the first two matrix columns before Gram-Schmidt; the map is continuous and surjective.
    """
    a, b = rot6d[..., :3], rot6d[..., 3:]
    x = torch.nn.functional.normalize(a, dim=-1)
    y = torch.nn.functional.normalize(b - (x * b).sum(-1, keepdim=True) * x, dim=-1)
    z = torch.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def rot6d_from_matrix(rot: torch.Tensor) -> torch.Tensor:
    """The 6-D parameters of rotation matrices, shape [..., 3, 3] -> [..., 6]."""
    return torch.cat([rot[..., :, 0], rot[..., :, 1]], dim=-1)


def quat_xyzw_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation matrices, shape [N, 3, 3] -> [N, 4]."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(rot, dtype=np.float64)).as_quat()
