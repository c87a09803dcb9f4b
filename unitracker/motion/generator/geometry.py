"""The parts of the G1 MJCF the generator needs, resolved from names once: feet, soles, collision pairs.

Everything here is read from :class:`unitracker.motion.fk.G1Kinematics` (the model of ``assets/mjcf/g1.xml``);
no index or offset is typed in by hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from unitracker import robot
from unitracker.motion.fk import G1Kinematics

__all__ = ["RobotGeometry", "robot_geometry"]


@dataclass(frozen=True, eq=False)
class RobotGeometry:
    """Indices and foot geometry of the G1 model, shared by the planner, the IK and the gates."""

    kinematics: G1Kinematics
    """The MuJoCo model and a scratch ``MjData`` (not thread-safe: one per process)."""
    foot_body_ids: tuple[int, int]
    """MuJoCo body ids of :data:`unitracker.robot.FEET_BODY_NAMES` (left, right)."""
    pelvis_body_id: int
    """MuJoCo body id of the pelvis (its subtree is the whole robot)."""
    root_qpos: int
    """qpos address of the pelvis free joint: position (3) then quaternion (w, x, y, z) (4)."""
    root_dof: int
    """dof address of the pelvis free joint: linear velocity (3, world frame) then angular velocity (3, local)."""
    joint_dof: np.ndarray
    """MuJoCo dof address of each of the 29 joints, shape [29], :data:`unitracker.robot.JOINT_NAMES` order."""
    joint_qpos: np.ndarray
    """MuJoCo qpos address of each of the 29 joints, shape [29]."""
    leg_joints: np.ndarray
    """Positions within the 29 joints of the 12 leg joints (hips, knees, ankles), shape [12]."""
    leg_joints_of_foot: tuple[np.ndarray, np.ndarray]
    """Positions within the 29 joints of each foot's six leg joints (left, right)."""
    sole_points_b: np.ndarray
    """Capsule end points of each foot's sole geoms [m], shape [2, P, 3], in that foot's link frame."""
    sole_radius: float
    """Radius of the sole capsules [m]."""
    sole_height: float
    """Height [m] of a foot link's origin above the ground when the foot lies flat on it."""
    sole_centre_b: np.ndarray
    """Centre of each sole's bounding box [m], shape [2, 3], foot link frame, on the ground plane of a flat
    foot: where the generator puts the centre of mass in single support."""
    collision_geoms: np.ndarray
    """MuJoCo ids of the collision geoms (``contype`` or ``conaffinity`` set), shape [G]."""


def _capsule_ends(model, geom: int) -> np.ndarray:
    """End points [m], shape [2, 3], of a capsule geom in its body's frame (the capsule axis is the geom z)."""
    import mujoco

    half = model.geom_size[geom, 1]
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom])
    axis = rot.reshape(3, 3)[:, 2]
    centre = model.geom_pos[geom]
    return np.stack([centre - half * axis, centre + half * axis])


@lru_cache(maxsize=1)
def robot_geometry() -> RobotGeometry:
    """The geometry of ``assets/mjcf/g1.xml``, built once per process."""
    import mujoco

    kin = G1Kinematics()
    model = kin.model

    def body_id(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))

    foot_ids = tuple(body_id(n) for n in robot.FEET_BODY_NAMES)
    joint_ids = [int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)) for n in robot.JOINT_NAMES]
    pelvis = body_id(robot.ROOT_BODY_NAME)
    root_joint = int(model.body_jntadr[pelvis])
    if model.jnt_type[root_joint] != int(mujoco.mjtJoint.mjJNT_FREE):
        raise ValueError(f"{kin.mjcf_path}: the pelvis has no free joint")
    joint_dof = np.array([model.jnt_dofadr[j] for j in joint_ids])
    joint_qpos = np.array([model.jnt_qposadr[j] for j in joint_ids])

    leg_names = [n for n in robot.JOINT_NAMES if any(p in n for p in ("_hip_", "_knee_", "_ankle_"))]
    leg_joints = np.array(robot.index_of(robot.JOINT_NAMES, leg_names))
    side_of_foot = [name.split("_")[0] for name in robot.FEET_BODY_NAMES]
    leg_of_foot = tuple(np.array(robot.index_of(robot.JOINT_NAMES, [n for n in leg_names if n.startswith(side + "_")]))
                        for side in side_of_foot)

    collision = np.array([g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]])
    capsule = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
    soles, radii = [], []
    for foot in foot_ids:
        geoms = [g for g in collision if model.geom_bodyid[g] == foot and model.geom_type[g] == capsule]
        if not geoms:
            raise ValueError(f"{kin.mjcf_path}: no sole capsules under {model.body(foot).name}")
        soles.append(np.concatenate([_capsule_ends(model, g) for g in geoms]))
        radii.extend(model.geom_size[g, 0] for g in geoms)
    if len(soles[0]) != len(soles[1]) or np.ptp(radii) > 1e-9:
        raise ValueError(f"{kin.mjcf_path}: the two feet have different sole geoms")
    sole_points = np.stack(soles)
    radius = float(radii[0])
    # A flat foot rests on its lowest capsule ends; the frame origin sits that far above the ground.
    sole_height = float(radius - sole_points[..., 2].min())
    lo, hi = sole_points.min(axis=1), sole_points.max(axis=1)
    centre = (lo + hi) / 2.0
    centre[:, 2] = -sole_height

    return RobotGeometry(
        kinematics=kin, foot_body_ids=foot_ids, pelvis_body_id=pelvis, root_qpos=int(model.jnt_qposadr[root_joint]),
        root_dof=int(model.jnt_dofadr[root_joint]),
        joint_dof=joint_dof, joint_qpos=joint_qpos, leg_joints=leg_joints, leg_joints_of_foot=leg_of_foot,
        sole_points_b=sole_points, sole_radius=radius, sole_height=sole_height, sole_centre_b=centre,
        collision_geoms=collision,
    )
