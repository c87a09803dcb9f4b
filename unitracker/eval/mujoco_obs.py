"""The deployable (student) observation computed on the host, from a plain-MuJoCo state and a motion clip.

The same quantities as :mod:`unitracker.kernels.observations` (student), in NumPy, for one robot, in the layout of
:mod:`unitracker.layout`. The proprio history is kept here: oldest first, refilled with the first step after a
reset. The ``K`` future reference frames are sampled from the clip as :mod:`unitracker.kernels.reference` does: lerp
of positions and velocities, shortest-arc slerp of orientations, clamped at the clip's ends, frame times read their
frame exactly.

State conventions at the MuJoCo boundary (Newton's on the right):

* ``qpos[3:7]`` is the root quaternion **(w, x, y, z)**; Newton's ``joint_q[3:7]`` is (x, y, z, w);
* ``qvel[0:3]`` is the velocity of the pelvis **origin** in world frame; Newton's ``joint_qd[0:3]`` is the velocity
  of the pelvis **centre of mass** in world frame: ``v_com = v_origin + ω × (R · com_b)``;
* ``qvel[3:6]`` is the pelvis angular velocity in the **pelvis frame**; Newton's ``joint_qd[3:6]`` is in world
  frame: ``ω_w = R · ω_b``. The observation's root angular velocity is ``ω_b``, i.e. MuJoCo's ``qvel[3:6]``.

Hinge coordinates and rates (23, :data:`unitracker.robot.ACTUATED_JOINT_NAMES` order) are the same in both, once
the wrist joints are removed from the MJCF.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unitracker.layout import (
    FUTURE_BODY_POS,
    FUTURE_FRAME_SIZE,
    FUTURE_ROOT_ANG_VEL,
    FUTURE_ROOT_HEIGHT,
    FUTURE_ROOT_LIN_VEL,
    FUTURE_ROOT_ROT,
    JOINT_COUNT,
    PROPRIO_GRAVITY,
    PROPRIO_JOINT_POS,
    PROPRIO_JOINT_VEL,
    PROPRIO_LAST_ACTION,
    PROPRIO_ROOT_ANG_VEL,
    PROPRIO_SIZE,
    ROOT_ANG_VEL,
    ROOT_COORD_COUNT,
    ROOT_DOF_COUNT,
    ROOT_LIN_VEL,
    ROOT_POS,
    ROOT_QUAT,
)
from unitracker.motion.clip import MotionClip

__all__ = [
    "FRAME_SNAP",
    "ReferenceFrames",
    "ReferenceMotion",
    "StudentObservationBuilder",
    "mujoco_state_from_newton",
    "newton_state_from_mujoco",
    "projected_gravity",
    "quat_to_matrix",
    "robot_proprio_state",
]

# The host side imports no Warp (a robot's computer needs only NumPy, SciPy, MuJoCo and onnxruntime), so these two
# constants of unitracker.kernels.math are repeated here; tests/eval/test_mujoco_sim.py checks that they agree.
FRAME_SNAP = 1.0e-6
"""Distance [frames] below which a motion time reads its frame exactly (``unitracker.kernels.math.FRAME_SNAP``)."""
_SLERP_NLERP_DOT = 0.9995  # above this cosine slerp is replaced by nlerp, as in unitracker.kernels.math.quat_slerp
# The free joint's quaternion in MuJoCo's qpos is (w, x, y, z), in Newton's joint_q (x, y, z, w); the rest agrees.
_QPOS_XYZW = [ROOT_QUAT + 1, ROOT_QUAT + 2, ROOT_QUAT + 3, ROOT_QUAT]
_JOINT_Q_WXYZ = [ROOT_QUAT + 3, ROOT_QUAT, ROOT_QUAT + 1, ROOT_QUAT + 2]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of (x, y, z, w) quaternions (normalised first), shape [..., 4] -> [..., 3, 3]."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, np.float64)
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def projected_gravity(root_quat_xyzw: np.ndarray) -> np.ndarray:
    """World ``-z`` in the root frame, ``R_rootᵀ (0, 0, -1)``, of an (x, y, z, w) quaternion [4] (normalised first)."""
    return -quat_to_matrix(root_quat_xyzw)[2]


def mujoco_state_from_newton(joint_q: np.ndarray, joint_qd: np.ndarray, root_com_b: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo ``(qpos [30], qvel [29])`` of one Newton world's ``(joint_q [30], joint_qd [29])``.

    Args:
        joint_q: Root position [m], root quaternion (x, y, z, w), 23 hinge angles [rad].
        joint_qd: Root COM linear velocity [m/s] and angular velocity [rad/s], world frame, 23 hinge rates.
        root_com_b: Pelvis centre of mass in the pelvis frame [m], shape [3].
    """
    joint_q, joint_qd = np.asarray(joint_q, np.float64), np.asarray(joint_qd, np.float64)
    rotation = quat_to_matrix(joint_q[ROOT_QUAT:ROOT_COORD_COUNT])
    w_world = joint_qd[ROOT_ANG_VEL:ROOT_DOF_COUNT]
    v_origin = joint_qd[ROOT_LIN_VEL:ROOT_ANG_VEL] - np.cross(w_world, rotation @ np.asarray(root_com_b, np.float64))
    qpos = np.concatenate([joint_q[ROOT_POS:ROOT_QUAT], joint_q[_JOINT_Q_WXYZ], joint_q[ROOT_COORD_COUNT:]])
    qvel = np.concatenate([v_origin, rotation.T @ w_world, joint_qd[ROOT_DOF_COUNT:]])
    return qpos, qvel


def newton_state_from_mujoco(qpos: np.ndarray, qvel: np.ndarray, root_com_b: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Newton ``(joint_q [30], joint_qd [29])`` of a MuJoCo ``(qpos [30], qvel [29])`` (the inverse of
    :func:`mujoco_state_from_newton`)."""
    qpos, qvel = np.asarray(qpos, np.float64), np.asarray(qvel, np.float64)
    quat_xyzw = qpos[_QPOS_XYZW]
    rotation = quat_to_matrix(quat_xyzw)
    w_world = rotation @ qvel[ROOT_ANG_VEL:ROOT_DOF_COUNT]
    v_com = qvel[ROOT_LIN_VEL:ROOT_ANG_VEL] + np.cross(w_world, rotation @ np.asarray(root_com_b, np.float64))
    return (np.concatenate([qpos[ROOT_POS:ROOT_QUAT], quat_xyzw, qpos[ROOT_COORD_COUNT:]]),
            np.concatenate([v_com, w_world, qvel[ROOT_DOF_COUNT:]]))


def robot_proprio_state(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(root_quat_xyzw [4], joint_pos [23], joint_vel [23], root_ang_vel_b [3])`` of a MuJoCo G1 state with the
    wrists removed (``qpos`` [30], ``qvel`` [29])."""
    return (qpos[_QPOS_XYZW], qpos[ROOT_COORD_COUNT:], qvel[ROOT_DOF_COUNT:], qvel[ROOT_ANG_VEL:ROOT_DOF_COUNT])


@dataclass(frozen=True)
class ReferenceFrames:
    """A clip sampled at ``n`` times (world frame, link origins, (x, y, z, w) quaternions).

    :meth:`ReferenceMotion.future` fills only what the observation reads: every body's position, the root's
    orientation and velocities (body axis of length 1) and no joints (length 0).
    """

    body_pos_w: np.ndarray
    """Link-origin positions [m], shape [n, 30, 3]."""
    body_quat_w: np.ndarray
    """Link orientations, unit (x, y, z, w), shape [n, 30, 4]."""
    body_lin_vel_w: np.ndarray
    """Link-origin linear velocities [m/s], shape [n, 30, 3]."""
    body_ang_vel_w: np.ndarray
    """Angular velocities [rad/s], shape [n, 30, 3]."""
    joint_pos: np.ndarray
    """Joint positions [rad], shape [n, 29]."""
    joint_vel: np.ndarray
    """Joint velocities [rad/s], shape [n, 29]."""


class ReferenceMotion:
    """One clip, sampled at arbitrary motion times as the env's reference window samples it.

    Attributes:
        clip: The clip.
        last_frame: Index of its last frame.
    """

    def __init__(self, clip: MotionClip):
        self.clip = clip
        self.last_frame = clip.frame_count - 1
        self._fps = float(np.float32(clip.fps))  # the library stores the rate as float32
        self._arrays = [np.asarray(a, np.float64) for a in (clip.body_pos_w, clip.body_lin_vel_w, clip.body_ang_vel_w,
                                                            clip.joint_pos, clip.joint_vel)]
        self._quat = np.asarray(clip.body_quat_w, np.float64)

    def blend(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(frame0, frame1, blend)`` per time [s], as :func:`unitracker.kernels.math.frame_blend`."""
        phase = np.asarray(times, np.float64) * self._fps
        base = np.floor(phase)
        frac = phase - base
        frame0 = base.astype(np.int64)
        frame1 = frame0 + 1
        blend = frac.copy()
        on_frame = frac < FRAME_SNAP
        frame1[on_frame], blend[on_frame] = frame0[on_frame], 0.0
        next_frame = frac > 1.0 - FRAME_SNAP
        frame0[next_frame] += 1
        frame1[next_frame], blend[next_frame] = frame0[next_frame], 0.0
        start = phase <= FRAME_SNAP
        frame0[start], frame1[start], blend[start] = 0, 0, 0.0
        end = phase >= self.last_frame - FRAME_SNAP
        frame0[end], frame1[end], blend[end] = self.last_frame, self.last_frame, 0.0
        return frame0, frame1, blend

    def frames(self, times: np.ndarray) -> ReferenceFrames:
        """The clip at motion times [s] from its first frame, shape [n] (clamped to the first and last frame)."""
        frame0, frame1, blend = self.blend(times)
        lerped = []
        for a in self._arrays:
            b = blend.reshape((-1,) + (1,) * (a.ndim - 1))
            lerped.append(a[frame0] + b * (a[frame1] - a[frame0]))
        body_pos, lin_vel, ang_vel, joint_pos, joint_vel = lerped
        return ReferenceFrames(body_pos, _slerp(self._quat[frame0], self._quat[frame1], blend), lin_vel, ang_vel,
                               joint_pos, joint_vel)

    def future(self, times: np.ndarray) -> ReferenceFrames:
        """What the observation reads of the clip at motion times [s], shape [n]: ``body_pos_w`` [n, 30, 3] and the
        root's orientation and velocities as [n, 1, ...] (joint fields left empty); cheaper than :meth:`frames`."""
        frame0, frame1, blend = self.blend(times)
        pos, quat = self._arrays[0], self._quat[:, :1]
        lin_vel, ang_vel = self._arrays[1][:, :1], self._arrays[2][:, :1]
        empty = np.empty((len(frame0), 0))
        if not blend.any():  # motion times on the frame grid (a 50 Hz clip at 50 Hz control) read frames as stored
            return ReferenceFrames(pos[frame0], quat[frame0], lin_vel[frame0], ang_vel[frame0], empty, empty)
        b = blend[:, None, None]

        def lerp(a):
            return a[frame0] + b * (a[frame1] - a[frame0])

        return ReferenceFrames(lerp(pos), _slerp(quat[frame0], quat[frame1], blend), lerp(lin_vel), lerp(ang_vel),
                               empty, empty)

    def done(self, time: float) -> bool:
        """Frame 0 at ``time`` [s] has reached the clip's last frame (the env's ``ref_done``)."""
        return time * self._fps >= self.last_frame - FRAME_SNAP


def _slerp(q0: np.ndarray, q1: np.ndarray, blend: np.ndarray) -> np.ndarray:
    """Shortest-arc slerp of (x, y, z, w) quaternions [n, B, 4] with per-row blends [n] (nlerp when close).

    By hand, not scipy's ``Slerp``/``Rotation``: it mirrors the env kernel's nlerp switch, and scipy's pairwise slerp
    took 5-7x as long per control step (0.6-0.8 ms against 0.09-0.15 ms for 6 x 30 quaternions on a 2-core CPU).
    """
    out = q0.copy()
    rows = np.flatnonzero(blend != 0.0)
    if rows.size == 0:
        return out
    a, b, t = q0[rows], q1[rows], blend[rows][:, None]
    d = np.sum(a * b, axis=-1)
    b = np.where(d[..., None] < 0.0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_theta = np.where(d > _SLERP_NLERP_DOT, 1.0, np.sin(theta))
    w0 = np.where(d > _SLERP_NLERP_DOT, 1.0 - t, np.sin((1.0 - t) * theta) / sin_theta)
    w1 = np.where(d > _SLERP_NLERP_DOT, t, np.sin(t * theta) / sin_theta)
    q = w0[..., None] * a + w1[..., None] * b
    out[rows] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


class StudentObservationBuilder:
    """The deployable observation of one robot, with its own proprio history.

    Call :meth:`reset` at the start of an episode and :meth:`push` after every control step, each with
    :meth:`proprio` of the robot's state then; :meth:`observation` assembles the history and the future frames.
    """

    def __init__(self, *, default_joint_pos: np.ndarray, history_length: int, future_count: int):
        """
        Args:
            default_joint_pos: Default joint positions [rad], shape [23].
            history_length: Proprio steps ``H``.
            future_count: Future reference frames ``K``.
        """
        self.default_joint_pos = np.asarray(default_joint_pos, np.float64)
        if self.default_joint_pos.shape != (JOINT_COUNT,):
            raise ValueError(f"default joint positions of shape {self.default_joint_pos.shape}, the layout has "
                             f"{JOINT_COUNT} joints")
        self.history_length = history_length
        self.future_count = future_count
        self.proprio_size = PROPRIO_SIZE
        self._history = np.zeros((history_length, PROPRIO_SIZE), np.float32)

    @classmethod
    def for_contract(cls, contract) -> StudentObservationBuilder:
        """A builder for the layout of a :class:`unitracker.export.contract.PolicyContract`."""
        return cls(default_joint_pos=np.asarray(contract.default_joint_pos), history_length=contract.history_length,
                   future_count=contract.future_count)

    def proprio(self, root_quat_xyzw: np.ndarray, joint_pos: np.ndarray, joint_vel: np.ndarray,
                root_ang_vel_b: np.ndarray, last_action: np.ndarray) -> np.ndarray:
        """One proprio step [75]: ``q − q_default`` (23), ``q̇`` (23), root angular velocity in the root frame (3),
        projected gravity (3), the clipped action applied at the previous step (23)."""
        out = np.empty(PROPRIO_SIZE, np.float64)
        out[PROPRIO_JOINT_POS:PROPRIO_JOINT_VEL] = np.asarray(joint_pos, np.float64) - self.default_joint_pos
        out[PROPRIO_JOINT_VEL:PROPRIO_ROOT_ANG_VEL] = joint_vel
        out[PROPRIO_ROOT_ANG_VEL:PROPRIO_GRAVITY] = root_ang_vel_b
        out[PROPRIO_GRAVITY:PROPRIO_LAST_ACTION] = projected_gravity(root_quat_xyzw)
        out[PROPRIO_LAST_ACTION:] = last_action
        return out.astype(np.float32)

    def reset(self, proprio: np.ndarray) -> None:
        """Start an episode: every history slot holds ``proprio`` (a fresh episode has no past)."""
        self._history[:] = proprio

    def push(self, proprio: np.ndarray) -> None:
        """Append the newest proprio step, dropping the oldest."""
        self._history[:-1] = self._history[1:]
        self._history[-1] = proprio

    @property
    def history(self) -> np.ndarray:
        """The proprio history, oldest first, shape [H, 75] (a copy)."""
        return self._history.copy()

    def future(self, root_quat_xyzw: np.ndarray, frames: ReferenceFrames) -> np.ndarray:
        """The future part [K · 103] for the robot's root orientation and reference frames ``k = 1..K``.

        Args:
            root_quat_xyzw: The robot's pelvis orientation now, shape [4].
            frames: The reference at ``t + k / control_rate`` for ``k = 1..K`` (``n = K``;
                :meth:`ReferenceMotion.future` or :meth:`ReferenceMotion.frames`).
        """
        count = frames.body_pos_w.shape[0]
        rotations = quat_to_matrix(np.concatenate([np.asarray(root_quat_xyzw, np.float64)[None],
                                                   frames.body_quat_w[:, 0]]))
        rotation, ref_rotation = rotations[0], rotations[1:]  # [3, 3], [K, 3, 3]
        relative = rotation.T @ ref_rotation
        root_vel = np.concatenate([frames.body_lin_vel_w[:, 0], frames.body_ang_vel_w[:, 0]], axis=-1)
        root_vel = (root_vel.reshape(count, 2, 3) @ rotation).reshape(count, 6)
        offsets = frames.body_pos_w - frames.body_pos_w[:, :1]
        body_pos = (offsets @ ref_rotation).reshape(count, -1)
        out = np.empty((count, FUTURE_FRAME_SIZE), np.float32)
        out[:, FUTURE_ROOT_HEIGHT] = frames.body_pos_w[:, 0, 2]
        rot = FUTURE_ROOT_ROT
        out[:, rot:rot + 3], out[:, rot + 3:rot + 6] = relative[:, :, 0], relative[:, :, 1]
        out[:, FUTURE_ROOT_LIN_VEL:FUTURE_ROOT_ANG_VEL] = root_vel[:, :3]
        out[:, FUTURE_ROOT_ANG_VEL:FUTURE_BODY_POS] = root_vel[:, 3:]
        out[:, FUTURE_BODY_POS:] = body_pos
        return out.reshape(-1)

    def observation(self, root_quat_xyzw: np.ndarray, frames: ReferenceFrames) -> np.ndarray:
        """The whole observation [H · 75 + K · 103], float32: the history, then :meth:`future`."""
        if frames.body_pos_w.shape[0] != self.future_count:
            raise ValueError(f"{frames.body_pos_w.shape[0]} future frames given, the layout has {self.future_count}")
        return np.concatenate([self._history.reshape(-1), self.future(root_quat_xyzw, frames)])
