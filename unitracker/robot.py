"""The Unitree G1 (29-DoF, rev 1.0) as unitracker uses it: names, order, actuation and keypoints.

Everything a kernel or a learner needs to know about the robot lives here, as data. Indices are never
hard-coded elsewhere: they are resolved from these names once (see :func:`index_of`).

Actuation follows Unitree's motor data as used by mjlab 1.6.0: the armature is the reflected rotor inertia of
each motor class, ``kp = armature * (2π · 10 Hz)²``, ``kd = 2 · 2.0 · armature · (2π · 10 Hz)`` (natural
frequency 10 Hz, damping ratio 2) and the action scale is ``0.25 · effort / kp``. The waist pitch/roll and
ankle joints are driven by two 5020 motors through a linkage and get twice the 5020 values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "ACTION_SCALE",
    "ACTUATED_JOINT_NAMES",
    "BODY_NAMES",
    "DEFAULT_JOINT_POS",
    "DEFAULT_ROOT_HEIGHT",
    "FEET_BODY_NAMES",
    "JOINT_NAMES",
    "KEYPOINT_BODY_NAMES",
    "LOCKED_JOINT_NAMES",
    "MOTORS",
    "Motor",
    "ROOT_BODY_NAME",
    "actuated_indices",
    "index_of",
    "joint_motor",
]

ROOT_BODY_NAME = "pelvis"
"""The floating-base body."""

JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)
"""The 29 hinge joints in MJCF depth-first order: the order of every motion file's ``joint_pos``."""

LOCKED_JOINT_NAMES: tuple[str, ...] = tuple(n for n in JOINT_NAMES if "_wrist_" in n)
"""The six wrist joints, welded at zero when the simulator loads the robot (as in the paper)."""

ACTUATED_JOINT_NAMES: tuple[str, ...] = tuple(n for n in JOINT_NAMES if n not in LOCKED_JOINT_NAMES)
"""The 23 joints the policy drives, in :data:`JOINT_NAMES` order: the order of every action vector."""

BODY_NAMES: tuple[str, ...] = (
    "pelvis",
    "left_hip_pitch_link",
    "left_hip_roll_link",
    "left_hip_yaw_link",
    "left_knee_link",
    "left_ankle_pitch_link",
    "left_ankle_roll_link",
    "right_hip_pitch_link",
    "right_hip_roll_link",
    "right_hip_yaw_link",
    "right_knee_link",
    "right_ankle_pitch_link",
    "right_ankle_roll_link",
    "waist_yaw_link",
    "waist_roll_link",
    "torso_link",
    "left_shoulder_pitch_link",
    "left_shoulder_roll_link",
    "left_shoulder_yaw_link",
    "left_elbow_link",
    "left_wrist_roll_link",
    "left_wrist_pitch_link",
    "left_wrist_yaw_link",
    "right_shoulder_pitch_link",
    "right_shoulder_roll_link",
    "right_shoulder_yaw_link",
    "right_elbow_link",
    "right_wrist_roll_link",
    "right_wrist_pitch_link",
    "right_wrist_yaw_link",
)
"""The 30 links in MJCF depth-first order (no ``world``): the body axis of motion files and of the simulator.

The wrist links stay separate bodies in the simulator (welded by fixed joints), so body index ``i`` means the
same link in a motion file, in Newton's ``body_q`` and in MuJoCo's ``xpos[1:]``.
"""

KEYPOINT_BODY_NAMES: tuple[str, ...] = (
    "pelvis",
    "left_hip_roll_link",
    "left_knee_link",
    "left_ankle_roll_link",
    "right_hip_roll_link",
    "right_knee_link",
    "right_ankle_roll_link",
    "torso_link",
    "left_shoulder_roll_link",
    "left_elbow_link",
    "left_wrist_yaw_link",
    "right_shoulder_roll_link",
    "right_elbow_link",
    "right_wrist_yaw_link",
)
"""Tracked keypoints (link origins): the bodies of the keypoint reward, the MPKPE metric and the 0.5 m
termination."""

FEET_BODY_NAMES: tuple[str, ...] = ("left_ankle_roll_link", "right_ankle_roll_link")
"""Feet: the bodies of the feet-position reward, the slippage penalty and the contact sensor."""

DEFAULT_ROOT_HEIGHT = 0.76
"""Pelvis height [m] of the default (knees-bent) pose."""

DEFAULT_JOINT_POS: dict[str, float] = {
    "left_hip_pitch_joint": -0.312,
    "right_hip_pitch_joint": -0.312,
    "left_knee_joint": 0.669,
    "right_knee_joint": 0.669,
    "left_ankle_pitch_joint": -0.363,
    "right_ankle_pitch_joint": -0.363,
    "left_shoulder_pitch_joint": 0.2,
    "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
    "left_elbow_joint": 0.6,
    "right_elbow_joint": 0.6,
}
"""Default joint positions [rad] (mjlab's knees-bent keyframe); joints not listed are 0. Actions are offsets
from this pose."""

_NATURAL_FREQUENCY = 2.0 * math.pi * 10.0  # [rad/s]
_DAMPING_RATIO = 2.0


def _reflected_inertia(rotor_inertias: tuple[float, float, float], gears: tuple[float, float, float]) -> float:
    """Armature [kg·m²] of a two-stage planetary gearbox seen at the output shaft.

    The rotor turns at the motor speed (ratio ``g0·g1·g2`` to the output), the first-stage inertia at the
    second-stage ratio ``g2``, and the second-stage inertia at the output.
    """
    (i0, i1, i2), (g0, g1, g2) = rotor_inertias, gears
    return i0 * (g0 * g1 * g2) ** 2 + i1 * g2**2 + i2


@dataclass(frozen=True)
class Motor:
    """One motor class of the G1."""

    name: str
    """Unitree's motor name."""
    armature: float
    """Reflected rotor inertia at the joint [kg·m²]."""
    effort_limit: float
    """Peak torque [N·m]."""
    velocity_limit: float
    """Peak joint speed [rad/s]."""

    @property
    def kp(self) -> float:
        """PD stiffness [N·m/rad]."""
        return self.armature * _NATURAL_FREQUENCY**2

    @property
    def kd(self) -> float:
        """PD damping [N·m·s/rad]."""
        return 2.0 * _DAMPING_RATIO * self.armature * _NATURAL_FREQUENCY


def _linkage(motor: Motor) -> Motor:
    """Two motors of one class driving one joint through a linkage, at a nominal 1:1 ratio."""
    return Motor(f"2x{motor.name}", 2.0 * motor.armature, 2.0 * motor.effort_limit, motor.velocity_limit)


_M5020 = Motor("5020", _reflected_inertia((0.139e-4, 0.017e-4, 0.169e-4), (1.0, 1.0 + 46 / 18, 1.0 + 56 / 16)),
               25.0, 37.0)
_M7520_14 = Motor("7520-14", _reflected_inertia((0.489e-4, 0.098e-4, 0.533e-4), (1.0, 4.5, 1.0 + 48 / 22)), 88.0, 32.0)
_M7520_22 = Motor("7520-22", _reflected_inertia((0.489e-4, 0.109e-4, 0.738e-4), (1.0, 4.5, 5.0)), 139.0, 20.0)
_M4010 = Motor("4010", _reflected_inertia((0.068e-4, 0.0, 0.0), (1.0, 5.0, 5.0)), 5.0, 22.0)
_M5020_LINKAGE = _linkage(_M5020)

MOTORS: dict[str, Motor] = {m.name: m for m in (_M5020, _M7520_14, _M7520_22, _M4010, _M5020_LINKAGE)}
"""The motor classes by name."""


def joint_motor(joint_name: str) -> Motor:
    """The motor class that drives a joint.

    Raises:
        KeyError: if the name is not one of :data:`JOINT_NAMES`.
    """
    if joint_name not in JOINT_NAMES:
        raise KeyError(f"unknown G1 joint {joint_name!r}")
    short = joint_name.removeprefix("left_").removeprefix("right_").removesuffix("_joint")
    if short in ("hip_pitch", "hip_yaw", "waist_yaw"):
        return _M7520_14
    if short in ("hip_roll", "knee"):
        return _M7520_22
    if short in ("wrist_pitch", "wrist_yaw"):
        return _M4010
    if short in ("waist_pitch", "waist_roll", "ankle_pitch", "ankle_roll"):
        return _M5020_LINKAGE
    return _M5020  # shoulders, elbow, wrist roll


ACTION_SCALE: dict[str, float] = {n: 0.25 * joint_motor(n).effort_limit / joint_motor(n).kp for n in JOINT_NAMES}
"""Action scale [rad per unit action] per joint: ``0.25 · effort / kp``."""


def index_of(names: tuple[str, ...], wanted: tuple[str, ...] | list[str]) -> list[int]:
    """Positions of ``wanted`` in ``names``.

    Raises:
        ValueError: naming every wanted entry that ``names`` does not hold.
    """
    missing = [w for w in wanted if w not in names]
    if missing:
        raise ValueError(f"names not found: {missing}")
    return [names.index(w) for w in wanted]


def actuated_indices() -> list[int]:
    """Positions of the 23 actuated joints within the 29 of :data:`JOINT_NAMES`."""
    return index_of(JOINT_NAMES, ACTUATED_JOINT_NAMES)
