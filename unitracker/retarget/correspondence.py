"""Human ↔ G1 correspondences: the 16 link pairs of the paper, the G1 rest pose, the soles, and human skeletons.

The 16 pairs (:data:`CORRESPONDENCES`). The G1 MJCF has no toe, hand or head bodies, so those targets are points
fixed on a link (offset in the link frame, x forward, y left, z up when the robot stands in its zero pose):

==== =============== ========================= ===================== =================================================
 #    SMPL joint      G1 link                   offset [m]            why
==== =============== ========================= ===================== =================================================
 0    pelvis          pelvis                    (0, 0, 0)             the floating base
 1/2  left/right_hip  \\*_hip_pitch_link        (0, 0, 0)             on the hip pitch axis, fixed to the pelvis; its
                                                                      width (±6.4 cm) is a scaled human's
 3/4  \\*_knee         \\*_knee_link             (0, 0, 0)             on the knee axis
 5/6  \\*_ankle        \\*_ankle_roll_link       (0, 0, 0)             on the ankle roll axis, 1.8 cm below pitch
 7/8  \\*_foot (toe)   \\*_ankle_roll_link       (0.105, 0, -0.015)    ball of the foot, 2 cm above the sole
 9    head            torso_link                (0, 0, 0.35)          SMPL's head joint sits at the skull base, ~0.1 m
                                                                      above the shoulders of a G1-sized human: the
                                                                      G1's neck, below its head sphere (0.43)
10/11 \\*_shoulder     \\*_shoulder_roll_link    (0, 0, 0)             on the shoulder roll axis, ~on the pitch axis
12/13 \\*_elbow        \\*_elbow_link            (0, 0, 0)             on the elbow axis
14/15 \\*_wrist        \\*_wrist_yaw_link        (0, 0, 0)             the wrist centre (also mjlab's keypoint)
==== =============== ========================= ===================== =================================================

Ankles and toes weigh 2, the others 1: where the human's proportions cannot be matched, the error goes to knees and
pelvis rather than to the feet, so planted feet stay planted (the tracking reward weighs the feet most too).

G1 rest pose for the shape fit (:data:`REST_JOINT_POS`): SMPL's rest pose is a T-pose (legs straight, arms
horizontal and straight, palms down), so the G1 is put in the matching T-pose rather than its zero pose (whose
elbows are bent 90° and arms hang down): all joints zero except shoulder roll ±π/2 (arms raised sideways) and
elbow π/2 (forearm in line with the upper arm). Its wrists end up 8 mm above the shoulders.

Human skeletons (:class:`HumanSkeleton`) say how each of the 16 targets is made from a source's joints: SMPL's
24 joints, the 52 SMPL-H joints in PHC's depth-first order (OMOMO), and the 53-joint climbing mocap of
holosoma-retargeting's demo data. A target may blend two joints (the mocap's pelvis lies between its ``Spine``
and ``Spine1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from unitracker import robot

__all__ = [
    "CORRESPONDENCES",
    "Correspondence",
    "HumanSkeleton",
    "MOCAP_53",
    "REST_JOINT_POS",
    "SMPLH_PHC_52",
    "SMPL_24",
    "SMPL_JOINT_NAMES",
    "SMPL_TO_G1_FRAME",
    "SoleGeometry",
    "correspondence_index",
    "g1_height",
    "rest_joint_pos",
    "sole_geometry",
]


@dataclass(frozen=True)
class Correspondence:
    """One human joint ↔ G1 point pair."""

    name: str
    """Target name; also the SMPL joint it pairs with (see :data:`SMPL_JOINT_NAMES`)."""
    body: str
    """G1 link carrying the point (one of :data:`unitracker.robot.BODY_NAMES`)."""
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The point in the link's frame [m]."""
    weight: float = 1.0
    """Weight of the pair in the link-distance losses."""


_TOE = (0.105, 0.0, -0.015)
_FOOT_WEIGHT = 2.0

CORRESPONDENCES: tuple[Correspondence, ...] = (
    Correspondence("pelvis", "pelvis"),
    Correspondence("left_hip", "left_hip_pitch_link"),
    Correspondence("right_hip", "right_hip_pitch_link"),
    Correspondence("left_knee", "left_knee_link"),
    Correspondence("right_knee", "right_knee_link"),
    Correspondence("left_ankle", "left_ankle_roll_link", weight=_FOOT_WEIGHT),
    Correspondence("right_ankle", "right_ankle_roll_link", weight=_FOOT_WEIGHT),
    Correspondence("left_foot", "left_ankle_roll_link", _TOE, _FOOT_WEIGHT),
    Correspondence("right_foot", "right_ankle_roll_link", _TOE, _FOOT_WEIGHT),
    Correspondence("head", "torso_link", (0.0, 0.0, 0.35)),
    Correspondence("left_shoulder", "left_shoulder_roll_link"),
    Correspondence("right_shoulder", "right_shoulder_roll_link"),
    Correspondence("left_elbow", "left_elbow_link"),
    Correspondence("right_elbow", "right_elbow_link"),
    Correspondence("left_wrist", "left_wrist_yaw_link"),
    Correspondence("right_wrist", "right_wrist_yaw_link"),
)
"""The 16 pairs (see the module docstring's table), in the order of every target array's second axis."""


def correspondence_index(name: str) -> int:
    """Position of a target in :data:`CORRESPONDENCES`."""
    return [c.name for c in CORRESPONDENCES].index(name)


SMPL_JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)
"""SMPL's 24 joints in the model's order (SMPL-H and SMPL-X share the first 22)."""

SMPL_TO_G1_FRAME = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Rotation from SMPL's canonical frame (x left, y up, z forward) to the G1's (x forward, y left, z up)."""

REST_JOINT_POS: dict[str, float] = {
    "left_shoulder_roll_joint": math.pi / 2,
    "right_shoulder_roll_joint": -math.pi / 2,
    "left_elbow_joint": math.pi / 2,
    "right_elbow_joint": math.pi / 2,
}
"""The G1's T-pose [rad] that matches SMPL's rest pose (joints not listed are zero)."""


def rest_joint_pos() -> np.ndarray:
    """:data:`REST_JOINT_POS` as a vector [rad], shape [29], :data:`unitracker.robot.JOINT_NAMES` order."""
    return np.array([REST_JOINT_POS.get(n, 0.0) for n in robot.JOINT_NAMES])


@dataclass(frozen=True)
class HumanSkeleton:
    """How the 16 targets are made from the joints of one human source."""

    name: str
    """Skeleton name."""
    joint_names: tuple[str, ...]
    """The source's joints, in the order of its position arrays' joint axis."""
    blends: tuple[tuple[tuple[str, float], ...], ...]
    """Per target of :data:`CORRESPONDENCES`: (joint name, weight) pairs whose weighted sum is the target."""

    def target_matrix(self) -> np.ndarray:
        """Weights [16, joint_count] such that ``targets = W @ joints``."""
        if len(self.blends) != len(CORRESPONDENCES):
            raise ValueError(f"skeleton {self.name!r}: {len(self.blends)} targets, expected {len(CORRESPONDENCES)}")
        matrix = np.zeros((len(CORRESPONDENCES), len(self.joint_names)))
        for i, blend in enumerate(self.blends):
            for joint, weight in blend:
                if joint not in self.joint_names:
                    raise ValueError(f"skeleton {self.name!r}: unknown joint {joint!r}")
                matrix[i, self.joint_names.index(joint)] += weight
        if not np.allclose(matrix.sum(axis=1), 1.0):
            raise ValueError(f"skeleton {self.name!r}: target weights must sum to 1")
        return matrix

    def targets(self, joints: np.ndarray) -> np.ndarray:
        """Target positions [m], shape [T, 16, 3], from joint positions [T, joint_count, 3]."""
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (len(self.joint_names), 3):
            raise ValueError(f"skeleton {self.name!r}: joints have shape {joints.shape}, expected "
                             f"[T, {len(self.joint_names)}, 3]")
        return np.einsum("kj,tjc->tkc", self.target_matrix(), joints)


def _one_to_one(name: str, joint_names: tuple[str, ...], mapping: dict[str, str | tuple[tuple[str, float], ...]]
                ) -> HumanSkeleton:
    blends = []
    for c in CORRESPONDENCES:
        source = mapping[c.name]
        blends.append(((source, 1.0),) if isinstance(source, str) else source)
    return HumanSkeleton(name, joint_names, tuple(blends))


SMPL_24 = _one_to_one("smpl", SMPL_JOINT_NAMES, {c.name: c.name for c in CORRESPONDENCES})
"""SMPL's 24 joints (as :func:`unitracker.retarget.body_model.smpl_joints` returns them)."""

_FINGERS = ("Index1", "Index2", "Index3", "Middle1", "Middle2", "Middle3", "Pinky1", "Pinky2", "Pinky3",
            "Ring1", "Ring2", "Ring3", "Thumb1", "Thumb2", "Thumb3")
_SMPLH_PHC_NAMES = (
    "Pelvis", "L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe",
    "Torso", "Spine", "Chest", "Neck", "Head",
    "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist", *(f"L_{f}" for f in _FINGERS),
    "R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist", *(f"R_{f}" for f in _FINGERS),
)

SMPLH_PHC_52 = _one_to_one("smplh_phc", _SMPLH_PHC_NAMES, {
    "pelvis": "Pelvis", "left_hip": "L_Hip", "right_hip": "R_Hip", "left_knee": "L_Knee", "right_knee": "R_Knee",
    "left_ankle": "L_Ankle", "right_ankle": "R_Ankle", "left_foot": "L_Toe", "right_foot": "R_Toe", "head": "Head",
    "left_shoulder": "L_Shoulder", "right_shoulder": "R_Shoulder", "left_elbow": "L_Elbow",
    "right_elbow": "R_Elbow", "left_wrist": "L_Wrist", "right_wrist": "R_Wrist",
})
"""The 52 SMPL-H joints in PHC's depth-first order (InterMimic's OMOMO ``.pt`` files)."""

_MOCAP_HAND = ("Thumb1", "Thumb2", "Thumb3", "Index1", "Index2", "Index3", "Middle1", "Middle2", "Middle3",
               "Ring1", "Ring2", "Ring3", "Pinky1", "Pinky2", "Pinky3")
_MOCAP_NAMES = (
    "Hips", "Spine", "Spine1", "Neck", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", *(f"LeftHand{f}" for f in _MOCAP_HAND),
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", *(f"RightHand{f}" for f in _MOCAP_HAND),
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LeftFootMod", "RightFootMod",
)

MOCAP_53 = _one_to_one("mocap", _MOCAP_NAMES, {
    # The mocap's "Hips" is at hip-joint height; the G1's pelvis origin is ~13 cm above its hips: halfway between
    # "Spine" (5 cm above the hips at G1 scale) and "Spine1" (22 cm).
    "pelvis": (("Spine", 0.5), ("Spine1", 0.5)),
    "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "left_knee": "LeftLeg", "right_knee": "RightLeg",
    "left_ankle": "LeftFoot", "right_ankle": "RightFoot", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "head": "Head", "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
})
"""The 53 joints of holosoma-retargeting's climbing mocap (``mocap_climb_seq_*_joint_positions_*.npy``)."""


@dataclass(frozen=True)
class SoleGeometry:
    """The G1's foot collision capsules as sphere-swept points, for ground contact."""

    body_index: np.ndarray
    """Link of each capsule end, shape [P] (an ``*_ankle_roll_link``)."""
    offset: np.ndarray
    """Capsule end in its link's frame [m], shape [P, 3]."""
    radius: np.ndarray
    """Capsule radius [m], shape [P]; a capsule end at height ``z`` is in the ground when ``z < radius``."""
    foot: np.ndarray
    """Foot of each point, shape [P]: 0 left, 1 right (the order of :data:`unitracker.robot.FEET_BODY_NAMES`)."""


@lru_cache(maxsize=1)
def _model():
    import mujoco

    from unitracker.asset import G1_MJCF_PATH

    return mujoco.MjModel.from_xml_path(str(G1_MJCF_PATH))


@lru_cache(maxsize=1)
def sole_geometry() -> SoleGeometry:
    """Both ends of every capsule on the two ankle-roll links of ``assets/mjcf/g1.xml``."""
    import mujoco

    from unitracker.retarget.kinematics import _quat_wxyz_to_matrix

    model = _model()
    body_index, offset, radius, foot = [], [], [], []
    for side, body in enumerate(robot.FEET_BODY_NAMES):
        body_id = model.body(body).id
        for g in range(model.ngeom):
            if model.geom_bodyid[g] != body_id or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
                continue
            axis = _quat_wxyz_to_matrix(np.asarray(model.geom_quat[g], dtype=np.float64))[:, 2]
            for sign in (-1.0, 1.0):
                body_index.append(body_id - 1)
                offset.append(model.geom_pos[g] + sign * model.geom_size[g][1] * axis)
                radius.append(float(model.geom_size[g][0]))
                foot.append(side)
    if not body_index:
        raise ValueError("the G1 MJCF has no capsules on its ankle-roll links")
    return SoleGeometry(np.array(body_index), np.array(offset), np.array(radius), np.array(foot))


@lru_cache(maxsize=1)
def g1_height() -> float:
    """Standing height of the G1 [m] in its zero pose: sole to the top of the head collision sphere (≈1.33 m).

    Human sources without a body model are scaled by ``g1_height() / human height``.
    """
    import mujoco

    model = _model()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    head = model.geom("head_collision").id
    top = data.geom_xpos[head][2] + model.geom_size[head][0]
    sole = sole_geometry()
    ends = np.array([data.xpos[b + 1] + data.xmat[b + 1].reshape(3, 3) @ o
                     for b, o in zip(sole.body_index, sole.offset)])
    return float(top - np.min(ends[:, 2] - sole.radius))
