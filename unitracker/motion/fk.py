"""Forward kinematics of the G1 on plain MuJoCo, from ``assets/mjcf/g1.xml`` (the source of ``assets/usd``).

The simulator's FK (Newton on ``assets/usd/g1.usda``) equals this one to 1e-4 m (``tests/sim/test_asset_fk.py``),
so motion files checked or recomputed here are consistent with what the simulator tracks.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.asset import G1_MJCF_PATH
from unitracker.motion.clip import MotionClip, finite_difference_velocities, quat_continuous

__all__ = ["G1Kinematics", "clip_from_joints"]


class G1Kinematics:
    """The 29-DoF G1 (wrists free) in MuJoCo, for FK and Jacobians of motion data."""

    def __init__(self, mjcf_path: Path = G1_MJCF_PATH):
        import mujoco

        self.mjcf_path = Path(mjcf_path)
        self.model = mujoco.MjModel.from_xml_path(str(self.mjcf_path))
        self.data = mujoco.MjData(self.model)
        joints = tuple(self.model.joint(j).name for j in range(1, self.model.njnt))
        bodies = tuple(self.model.body(b).name for b in range(1, self.model.nbody))
        if joints != robot.JOINT_NAMES or bodies != robot.BODY_NAMES:
            raise ValueError(f"{self.mjcf_path}: joint or body order differs from unitracker.robot")

    @cached_property
    def joint_limits(self) -> np.ndarray:
        """Joint limits [rad], shape [29, 2] (lower, upper)."""
        return np.array(self.model.jnt_range[1:], dtype=np.float64)

    @cached_property
    def body_com_offsets(self) -> np.ndarray:
        """Centre of mass of each body in its link frame [m], shape [30, 3]."""
        return np.array(self.model.body_ipos[1:], dtype=np.float64)

    def set_qpos(self, root_pos: np.ndarray, root_quat_xyzw: np.ndarray, joint_pos: np.ndarray) -> None:
        """Set one configuration and run MuJoCo's kinematics on :attr:`data`."""
        import mujoco

        d = self.data
        d.qpos[0:3] = root_pos
        d.qpos[3:7] = (root_quat_xyzw[3], root_quat_xyzw[0], root_quat_xyzw[1], root_quat_xyzw[2])
        d.qpos[7:] = joint_pos
        mujoco.mj_kinematics(self.model, d)

    def body_poses(
        self, root_pos: np.ndarray, root_quat_xyzw: np.ndarray, joint_pos: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Link-frame poses of every frame.

        Args:
            root_pos: Pelvis positions [m], shape [T, 3].
            root_quat_xyzw: Pelvis orientations (x, y, z, w), shape [T, 4].
            joint_pos: Joint positions [rad], shape [T, 29].

        Returns:
            ``(body_pos_w [T, 30, 3], body_quat_w [T, 30, 4] (x, y, z, w))``.
        """
        import mujoco

        m, d = self.model, self.data
        qpos = np.concatenate([root_pos, root_quat_xyzw[:, 3:], root_quat_xyzw[:, :3], joint_pos], axis=-1)
        pos = np.empty((joint_pos.shape[0], m.nbody, 3))
        quat = np.empty((joint_pos.shape[0], m.nbody, 4))
        for t in range(joint_pos.shape[0]):
            d.qpos[:] = qpos[t]
            mujoco.mj_kinematics(m, d)
            pos[t], quat[t] = d.xpos, d.xquat
        pos, quat = np.ascontiguousarray(pos[:, 1:]), quat[:, 1:][..., [1, 2, 3, 0]]
        return pos, quat_continuous(quat)


def clip_from_joints(
    name: str,
    fps: float,
    root_pos: np.ndarray,
    root_quat_xyzw: np.ndarray,
    joint_pos: np.ndarray,
    *,
    source: str,
    licence: str,
    kinematics: G1Kinematics | None = None,
) -> MotionClip:
    """A clip whose bodies come from FK and whose velocities come from central differences of the poses."""
    kinematics = kinematics or G1Kinematics()
    joint_pos = np.asarray(joint_pos, dtype=np.float64)
    body_pos, body_quat = kinematics.body_poses(np.asarray(root_pos), quat_continuous(np.asarray(root_quat_xyzw)),
                                                joint_pos)
    joint_vel, lin_vel, ang_vel = finite_difference_velocities(fps, joint_pos, body_pos, body_quat)
    return MotionClip(name=name, fps=float(fps), joint_pos=joint_pos, joint_vel=joint_vel, body_pos_w=body_pos,
                      body_quat_w=body_quat, body_lin_vel_w=lin_vel, body_ang_vel_w=ang_vel, source=source,
                      licence=licence)
