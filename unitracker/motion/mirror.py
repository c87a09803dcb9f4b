"""Left/right mirroring of G1 clips about the world x-z plane (y -> -y).

A reflection ``M = diag(1, -1, 1)`` maps a rotation about axis ``a`` by ``θ`` to a rotation about ``-M a`` by
``θ`` (rotation axes are pseudo-vectors). A hinge of the mirrored clip therefore gets its partner's angle times
``dot(-M a, a_partner)``, with both axes in their own (mirror-image) body frames: +1 for the pitch joints (axis y),
-1 for the roll (x) and yaw (z) joints. The signs are read from the MJCF joint axes, not assumed. The root
position's y is negated and its quaternion ``(x, y, z, w)`` becomes ``(-x, y, -z, w)``; bodies then come from FK
and velocities from the poses, so the mirrored clip is exactly consistent with the model (whose left and right
halves agree to about 1e-5 m).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from unitracker import robot
from unitracker.motion.clip import MotionClip
from unitracker.motion.validate import default_kinematics

__all__ = ["MIRROR_SUFFIX", "body_mirror_index", "joint_mirror_map", "mirror_clip", "mirror_name", "mirror_position"]

MIRROR_SUFFIX = "@mirror"
"""Appended to the name and source of a mirrored clip."""

_REFLECTION = np.array([1.0, -1.0, 1.0])


def _partner(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name.removeprefix("left_")
    if name.startswith("right_"):
        return "left_" + name.removeprefix("right_")
    return name


def body_mirror_index() -> np.ndarray:
    """Index of each body's mirror-image body in :data:`unitracker.robot.BODY_NAMES`, shape [30]."""
    return np.array(robot.index_of(robot.BODY_NAMES, [_partner(n) for n in robot.BODY_NAMES]))


@lru_cache(maxsize=4)
def _joint_mirror_map(mjcf_path) -> tuple[tuple[int, ...], tuple[float, ...]]:
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(mjcf_path))
    axis = {model.joint(j).name: np.array(model.jnt_axis[j]) for j in range(model.njnt)}
    index = robot.index_of(robot.JOINT_NAMES, [_partner(n) for n in robot.JOINT_NAMES])
    sign = []
    for name, partner in zip(robot.JOINT_NAMES, (robot.JOINT_NAMES[i] for i in index), strict=True):
        s = float(np.dot(-_REFLECTION * axis[partner], axis[name]))
        if abs(abs(s) - 1.0) > 1e-6:
            raise ValueError(f"{mjcf_path}: joints {name!r} and {partner!r} do not have mirror-image axes")
        sign.append(round(s))
    return tuple(index), tuple(sign)


def joint_mirror_map(kinematics=None) -> tuple[np.ndarray, np.ndarray]:
    """How mirroring maps joints: ``mirrored[:, j] = sign[j] * joint_pos[:, index[j]]``.

    Returns:
        ``(index [29] int, sign [29] ±1.0)``, in :data:`unitracker.robot.JOINT_NAMES` order.
    """
    kinematics = kinematics or default_kinematics()
    index, sign = _joint_mirror_map(kinematics.mjcf_path)
    return np.array(index), np.array(sign, dtype=np.float64)


def mirror_position(pos: np.ndarray) -> np.ndarray:
    """Positions (or linear vectors) reflected y -> -y, shape [..., 3]."""
    return np.asarray(pos) * _REFLECTION


def mirror_name(name: str) -> str:
    """``name@mirror`` for a source name, and the source name back for a mirrored one."""
    return name.removesuffix(MIRROR_SUFFIX) if name.endswith(MIRROR_SUFFIX) else name + MIRROR_SUFFIX


def mirror_clip(clip: MotionClip, *, kinematics=None, name: str | None = None) -> MotionClip:
    """The left/right mirror image of a clip (see the module docstring); mirroring twice gives the clip back.

    Args:
        clip: A validated clip (joints and bodies in :mod:`unitracker.robot` order).
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).
        name: Name of the mirrored clip (default :func:`mirror_name` of the clip's name).

    Returns:
        A clip with joints swapped and sign-flipped, the root reflected, bodies from FK and velocities from
        central differences; source and name get (or lose) the ``@mirror`` suffix.
    """
    from unitracker.motion.fk import clip_from_joints

    kinematics = kinematics or default_kinematics()
    if clip.joint_names != robot.JOINT_NAMES or clip.body_names != robot.BODY_NAMES:
        raise ValueError(f"clip {clip.name!r}: validate it before mirroring (its axes are not in unitracker order)")
    index, sign = joint_mirror_map(kinematics)
    joint_pos = clip.joint_pos[:, index] * sign
    root_pos = mirror_position(clip.root_pos_w)
    root_quat = clip.root_quat_w * np.array([-1.0, 1.0, -1.0, 1.0])
    return clip_from_joints(name or mirror_name(clip.name), clip.fps, root_pos, root_quat, joint_pos,
                            source=mirror_name(clip.source), licence=clip.licence, kinematics=kinematics)
