"""The motion clip: a G1 reference motion at a fixed frame rate, in unitracker's conventions.

Conventions inside unitracker (files may differ; readers convert at the boundary):

* joints: the 29 of :data:`unitracker.robot.JOINT_NAMES`, in that order, radians;
* bodies: the 30 links of :data:`unitracker.robot.BODY_NAMES`, in that order, link-frame poses in world frame;
* quaternions: **(x, y, z, w)**, as Newton and Warp store them, sign-continuous over time;
* velocities: of the link **origin** (not the centre of mass) [m/s], angular velocity in world frame [rad/s].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from unitracker import robot

__all__ = ["FRAME_FIELDS", "MotionClip", "finite_difference_velocities", "quat_conjugate", "quat_continuous",
           "quat_multiply"]

FRAME_FIELDS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")
"""The per-frame arrays of a :class:`MotionClip` (leading axis: frames)."""


@dataclass(frozen=True, eq=False)
class MotionClip:
    """One reference motion of the G1."""

    name: str
    """Unique clip name (a dataset key)."""
    fps: float
    """Frame rate [Hz]."""
    joint_pos: np.ndarray
    """Joint positions [rad], shape [frame_count, 29], :data:`unitracker.robot.JOINT_NAMES` order."""
    joint_vel: np.ndarray
    """Joint velocities [rad/s], shape [frame_count, 29]."""
    body_pos_w: np.ndarray
    """Link-origin positions [m], shape [frame_count, 30, 3], world frame."""
    body_quat_w: np.ndarray
    """Link orientations, quaternions (x, y, z, w), shape [frame_count, 30, 4], world frame."""
    body_lin_vel_w: np.ndarray
    """Link-origin linear velocities [m/s], shape [frame_count, 30, 3], world frame."""
    body_ang_vel_w: np.ndarray
    """Link angular velocities [rad/s], shape [frame_count, 30, 3], world frame."""
    source: str = "unknown"
    """Where the clip comes from (a file path, a generator family and seed, a dataset name)."""
    licence: str = "unknown"
    """Licence tag of the motion data (e.g. ``CC0`` for procedural clips, ``research-only``)."""
    joint_names: tuple[str, ...] = field(default=robot.JOINT_NAMES)
    """Names of the joint axis (always :data:`unitracker.robot.JOINT_NAMES` once validated)."""
    body_names: tuple[str, ...] = field(default=robot.BODY_NAMES)
    """Names of the body axis (always :data:`unitracker.robot.BODY_NAMES` once validated)."""

    @property
    def frame_count(self) -> int:
        """Number of frames."""
        return int(self.joint_pos.shape[0])

    @property
    def duration(self) -> float:
        """Duration [s] from the first to the last frame."""
        return (self.frame_count - 1) / self.fps

    def head(self, frame_count: int) -> MotionClip:
        """The clip's first ``frame_count`` frames (views of its arrays), same name and tags."""
        return dataclasses.replace(self, **{key: getattr(self, key)[:frame_count] for key in FRAME_FIELDS})

    @property
    def root_pos_w(self) -> np.ndarray:
        """Pelvis position [m], shape [frame_count, 3]."""
        return self.body_pos_w[:, 0]

    @property
    def root_quat_w(self) -> np.ndarray:
        """Pelvis orientation (x, y, z, w), shape [frame_count, 4]."""
        return self.body_quat_w[:, 0]


def _unit(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of (x, y, z, w) quaternions, normalised first, broadcast over leading axes (the
    product's sign is kept)."""
    a, b = _unit(a), _unit(b)
    av, aw, bv, bw = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), aw * bw - np.sum(av * bv, axis=-1, keepdims=True)],
                          axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion), (x, y, z, w)."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0], dtype=q.dtype)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` rotated by the (x, y, z, w) quaternions ``q`` (normalised first), broadcast over leading axes."""
    q, v = _unit(q), np.asarray(v, dtype=np.float64)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so that consecutive quaternions have a non-negative dot product."""
    q = np.array(q, copy=True)
    if q.shape[0] < 2:
        return q
    # q[t] keeps its sign when it points the same way as q[t-1] after that one's flip: the signs are a running
    # product of the neighbours' dot-product signs.
    apart = np.sum(q[1:] * q[:-1], axis=-1) < 0.0
    q[1:] *= np.cumprod(np.where(apart, -1.0, 1.0), axis=0)[..., None]
    return q


def _quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of (x, y, z, w) quaternions, normalised first (shortest arc, angle in [0, π])."""
    q = _unit(q)
    q = np.where(q[..., 3:] < 0.0, -q, q)
    v, w = q[..., :3], q[..., 3]
    sin_half = np.linalg.norm(v, axis=-1)
    small = sin_half < 1e-8  # angle / sin(angle/2) -> 2 / cos(angle/2)
    scale = np.where(small, 2.0 / np.where(small, w, 1.0),
                     2.0 * np.arctan2(sin_half, w) / np.where(small, 1.0, sin_half))
    return v * scale[..., None]


def finite_difference_velocities(
    fps: float, joint_pos: np.ndarray, body_pos_w: np.ndarray, body_quat_w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint, link-origin linear and world angular velocities by central differences (one-sided at the ends).

    Angular velocity: ``ω_t = log(q_{t+1} ⊗ q_{t-1}⁻¹) / (2 dt)`` in world frame (one-sided at the ends).

    Returns:
        ``(joint_vel [T, 29], body_lin_vel_w [T, B, 3], body_ang_vel_w [T, B, 3])``.
    """
    if joint_pos.shape[0] < 2:
        raise ValueError("velocities need at least 2 frames")
    dt = 1.0 / fps
    joint_vel = np.gradient(joint_pos, dt, axis=0)
    lin_vel = np.gradient(body_pos_w, dt, axis=0)
    q = quat_continuous(body_quat_w)
    nxt = np.concatenate([q[1:], q[-1:]], axis=0)
    prv = np.concatenate([q[:1], q[:-1]], axis=0)
    span = np.full(q.shape[0], 2.0 * dt)
    span[0] = span[-1] = dt
    ang_vel = _quat_log(quat_multiply(nxt, quat_conjugate(prv))) / span[:, None, None]
    return joint_vel, lin_vel, ang_vel
