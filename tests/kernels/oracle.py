"""NumPy oracles shared by the kernel tests: quaternion and frame helpers, random scenes, and scene transforms.

Everything is float64 NumPy, written from the kernels' docstrings and the named offsets of
:mod:`unitracker.layout`, independent of the kernel code.
Quaternions are (x, y, z, w) and rotate body-frame vectors into the world frame, as in
:mod:`unitracker.kernels.math`. Leading axes broadcast.
"""

from __future__ import annotations

import numpy as np

from unitracker import robot
from unitracker.layout import (
    BODY_COUNT,
    ROOT_ANG_VEL,
    ROOT_COORD_COUNT,
    ROOT_DOF_COUNT,
    ROOT_LIN_VEL,
    ROOT_POS,
    ROOT_QUAT,
)
from unitracker.layout import JOINT_COUNT as ACTUATED_COUNT

JOINT_COUNT = len(robot.JOINT_NAMES)
"""All joints of a reference (29); the robot actuates :data:`ACTUATED_COUNT` (23) of them."""


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of (x, y, z, w) quaternions."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    vec = aw * bv + bw * av + np.cross(av, bv)
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([vec, w], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse of a unit quaternion."""
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q) · v`` for a unit quaternion ``q``."""
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q)ᵀ · v``: a world vector in the frame of ``q``."""
    return quat_rotate(quat_conjugate(q), v)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix [..., 3, 3] whose columns are the images of the unit axes."""
    eye = np.eye(3)
    columns = [quat_rotate(q, np.broadcast_to(eye[k], q.shape[:-1] + (3,))) for k in range(3)]
    return np.stack(columns, axis=-1)


def rotation_6d(q: np.ndarray) -> np.ndarray:
    """The 6-D rotation form: the first column of the rotation matrix, then the second, shape [..., 6]."""
    m = quat_to_matrix(q)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the unit ``axis``."""
    axis = np.asarray(axis, dtype=np.float64)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1)


def random_quat(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Uniformly random unit quaternions (either sign), shape ``shape + (4,)``."""
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def small_rotation(rng: np.random.Generator, shape: tuple[int, ...], max_angle: float) -> np.ndarray:
    """Random rotations about random axes by angles uniform in [0, max_angle]."""
    axis = rng.normal(size=shape + (3,))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    return quat_from_axis_angle(axis, rng.uniform(0.0, max_angle, size=shape))


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [rad] in [0, π] of the rotation ``a ⊗ b⁻¹`` (sign-independent, atan2 for precision near 0)."""
    r = quat_multiply(a, quat_conjugate(b))
    return 2.0 * np.arctan2(np.linalg.norm(r[..., :3], axis=-1), np.abs(r[..., 3]))


def gravity_projected(q: np.ndarray) -> np.ndarray:
    """Unit gravity (world ``-z``) in the frame of ``q``."""
    return quat_rotate_inv(q, np.broadcast_to([0.0, 0.0, -1.0], q.shape[:-1] + (3,)))


def random_scene(rng: np.random.Generator, env_count: int, future_count: int) -> dict[str, np.ndarray]:
    """Random robot bodies, joints and a reference window of ``future_count + 1`` frames.

    Keys: ``body_pos``, ``body_quat``, ``body_lin_vel``, ``body_ang_vel`` [E, 30, ·] (world frame);
    ``ref_body_pos``, ``ref_body_quat``, ``ref_body_lin_vel``, ``ref_body_ang_vel`` [E, K + 1, 30, ·];
    ``ref_joint_pos``, ``ref_joint_vel`` [E, K + 1, 29]; ``joint_q`` [E, 30] (root pose = body 0), ``joint_qd``
    [E, 29]; ``last_action`` [E, 23]; ``feet_force`` [E, 2, 3].
    """
    e, w = env_count, future_count + 1
    body = (e, BODY_COUNT)
    ref = (e, w, BODY_COUNT)
    scene = {
        "body_pos": rng.normal(size=body + (3,)) + [0.0, 0.0, 0.8],
        "body_quat": random_quat(rng, body),
        "body_lin_vel": rng.normal(size=body + (3,)),
        "body_ang_vel": rng.normal(size=body + (3,)),
        "ref_body_pos": rng.normal(size=ref + (3,)) + [0.0, 0.0, 0.8],
        "ref_body_quat": random_quat(rng, ref),
        "ref_body_lin_vel": rng.normal(size=ref + (3,)),
        "ref_body_ang_vel": rng.normal(size=ref + (3,)),
        "ref_joint_pos": rng.normal(size=(e, w, JOINT_COUNT)),
        "ref_joint_vel": rng.normal(size=(e, w, JOINT_COUNT)),
        "joint_qd": rng.normal(size=(e, ROOT_DOF_COUNT + ACTUATED_COUNT)),
        "last_action": rng.normal(size=(e, ACTUATED_COUNT)),
        "feet_force": rng.normal(scale=200.0, size=(e, 2, 3)),
    }
    scene["joint_q"] = np.concatenate(
        [scene["body_pos"][:, 0], scene["body_quat"][:, 0], rng.normal(size=(e, ACTUATED_COUNT))], axis=-1)
    return scene


def rotate_scene_about_z(scene: dict[str, np.ndarray], angle: float, shift_xy: tuple[float, float]) -> dict:
    """The same scene turned by ``angle`` [rad] about world z and moved by ``shift_xy`` [m] in x and y.

    Positions rotate and move, orientations are pre-multiplied by the turn, velocities and forces rotate; joint
    coordinates keep their hinge values and get the moved root pose.
    """
    turn = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(angle))
    shift = np.array([shift_xy[0], shift_xy[1], 0.0])
    out = dict(scene)
    for key in ("body_pos", "ref_body_pos"):
        out[key] = quat_rotate(turn, scene[key]) + shift
    for key in ("body_quat", "ref_body_quat"):
        out[key] = quat_multiply(np.broadcast_to(turn, scene[key].shape), scene[key])
    for key in ("body_lin_vel", "body_ang_vel", "ref_body_lin_vel", "ref_body_ang_vel", "feet_force"):
        out[key] = quat_rotate(turn, scene[key])
    joint_q = scene["joint_q"].copy()
    joint_q[:, ROOT_POS:ROOT_QUAT] = out["body_pos"][:, 0]
    joint_q[:, ROOT_QUAT:ROOT_COORD_COUNT] = out["body_quat"][:, 0]
    out["joint_q"] = joint_q
    joint_qd = scene["joint_qd"].copy()
    for start in (ROOT_LIN_VEL, ROOT_ANG_VEL):
        joint_qd[:, start:start + 3] = quat_rotate(turn, scene["joint_qd"][:, start:start + 3])
    out["joint_qd"] = joint_qd
    return out
