"""The motion library: every clip packed into flat Warp arrays on one device.

Frames of all clips are stacked along one axis, clip after clip (frame-major within a clip): clip ``c`` owns the
global frames ``clip_start[c] .. clip_start[c] + clip_frame_count[c] - 1``. Kernels address a frame as
``clip_start[c] + local_frame`` with ``local_frame`` clamped to the clip (see
:func:`unitracker.kernels.math.frame_blend`), so no lookup ever reads a neighbouring clip.

Anchoring: float32 resolves about 7 significant digits, so a clip recorded far from the origin (x = 1e6 m: steps of
6 cm) would lose its shape in the cast. Each clip is moved, in float64 before the cast, so that its root starts at
the origin horizontally: ``body_pos_w - clip_anchor[c]`` with ``clip_anchor[c] = (x_0, y_0, 0)`` of its root's first
frame (heights and orientations are kept). The env resets the robot onto this reference, so everything it measures
(world-frame MPKPE included) is unchanged for a clip that starts at the origin and does not depend on where a clip
was recorded. :meth:`MotionLibrary.clip` adds the anchor back for exports that want the clip's own coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import warp as wp

from unitracker import robot
from unitracker.motion.clip import FRAME_FIELDS, MotionClip

__all__ = ["MotionLibrary"]

_CLIP_FIELDS = ("clip_start", "clip_frame_count", "clip_fps", "clip_duration")
_QUAT_NORM_TOLERANCE = 1e-3  # beyond this a quaternion is a data error, not rounding: refuse instead of normalising


def _check_clip(clip: MotionClip) -> None:
    """Raise ``ValueError`` naming the clip and the problem if it cannot be packed."""
    frame_count, joint_count, body_count = clip.frame_count, len(robot.JOINT_NAMES), len(robot.BODY_NAMES)
    if tuple(clip.joint_names) != robot.JOINT_NAMES or tuple(clip.body_names) != robot.BODY_NAMES:
        raise ValueError(f"clip {clip.name!r}: joint or body names differ from unitracker.robot (order matters)")
    if not (np.isfinite(clip.fps) and clip.fps > 0.0):
        raise ValueError(f"clip {clip.name!r}: fps must be positive, got {clip.fps}")
    if frame_count < 1:
        raise ValueError(f"clip {clip.name!r}: no frames")
    expected = {
        "joint_pos": (frame_count, joint_count), "joint_vel": (frame_count, joint_count),
        "body_pos_w": (frame_count, body_count, 3), "body_quat_w": (frame_count, body_count, 4),
        "body_lin_vel_w": (frame_count, body_count, 3), "body_ang_vel_w": (frame_count, body_count, 3),
    }
    for name, shape in expected.items():
        value = np.asarray(getattr(clip, name))
        if value.shape != shape:
            raise ValueError(f"clip {clip.name!r}: {name} has shape {value.shape}, expected {shape}")
        if not np.all(np.isfinite(value)):
            frame = int(np.flatnonzero(~np.isfinite(value).reshape(frame_count, -1).all(axis=1))[0])
            raise ValueError(f"clip {clip.name!r}: {name} is not finite at frame {frame}")
    norm_error = np.abs(np.linalg.norm(clip.body_quat_w, axis=-1) - 1.0).max(axis=1)
    if norm_error.max() > _QUAT_NORM_TOLERANCE:
        frame = int(np.flatnonzero(norm_error > _QUAT_NORM_TOLERANCE)[0])
        raise ValueError(f"clip {clip.name!r}: body_quat_w is not unit-norm at frame {frame} "
                         f"(off by {norm_error[frame]:.2e})")


class MotionLibrary:
    """All clips of a dataset in flat Warp arrays (float32) on one device, read by the reference kernels.

    Attributes:
        clip_names: Clip names, in clip-index order.
        device: The Warp device holding the arrays.
        clip_start: First global frame of each clip, shape [clip_count], int32.
        clip_frame_count: Frames of each clip (at least 1), shape [clip_count], int32.
        clip_fps: Frame rate of each clip [Hz], shape [clip_count], float32 (50 Hz after loading; kept per clip).
        clip_duration: ``(frame_count - 1) / fps`` [s], time of each clip's last frame, shape [clip_count], float32.
        joint_pos: Joint positions [rad], shape [frame_count, 29], :data:`unitracker.robot.JOINT_NAMES` order.
        joint_vel: Joint velocities [rad/s], shape [frame_count, 29].
        body_pos_w: Link-origin positions [m], shape [frame_count, 30] of vec3, world frame,
            :data:`unitracker.robot.BODY_NAMES` order.
        body_quat_w: Link orientations, quaternions (x, y, z, w), unit norm, shape [frame_count, 30] of quat,
            world frame.
        body_lin_vel_w: Link-origin linear velocities [m/s], shape [frame_count, 30] of vec3, world frame.
        body_ang_vel_w: Link angular velocities [rad/s], shape [frame_count, 30] of vec3, world frame.
        clip_anchor: Where each clip's anchored frame sits in its own coordinates [m], shape [clip_count, 3], float64,
            on the host (see the module docstring); ``body_pos_w`` is relative to it.
    """

    def __init__(self, clip_names: tuple[str, ...], device: wp.Device, arrays: dict[str, wp.array],
                 clip_anchor: np.ndarray | None = None):
        """Wrap already packed arrays (their positions relative to ``clip_anchor``, default zeros); use
        :meth:`from_clips` to build a library."""
        self.clip_names = clip_names
        self.device = device
        self.clip_anchor = np.zeros((len(clip_names), 3)) if clip_anchor is None else \
            np.asarray(clip_anchor, np.float64)
        self.clip_start: wp.array = arrays["clip_start"]
        self.clip_frame_count: wp.array = arrays["clip_frame_count"]
        self.clip_fps: wp.array = arrays["clip_fps"]
        self.clip_duration: wp.array = arrays["clip_duration"]
        self.joint_pos: wp.array = arrays["joint_pos"]
        self.joint_vel: wp.array = arrays["joint_vel"]
        self.body_pos_w: wp.array = arrays["body_pos_w"]
        self.body_quat_w: wp.array = arrays["body_quat_w"]
        self.body_lin_vel_w: wp.array = arrays["body_lin_vel_w"]
        self.body_ang_vel_w: wp.array = arrays["body_ang_vel_w"]

    @classmethod
    def from_clips(cls, clips: Sequence[MotionClip], *, device: str | wp.Device | None = None) -> MotionLibrary:
        """Pack clips, in the given order, into arrays on ``device``.

        Quaternions are renormalised and positions anchored (the module docstring) in float64 before the cast to
        float32 (quaternions must already be unit to 1e-3); nothing else is changed: clips keep their own frame rate.

        Raises:
            ValueError: for an empty list, a repeated clip name, or a clip with wrong names, shapes, fps,
                non-finite values or non-unit quaternions (naming the clip, the field and the frame).
        """
        if not clips:
            raise ValueError("a motion library needs at least one clip")
        names = tuple(clip.name for clip in clips)
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"clip names must be unique; repeated: {repeated}")
        for clip in clips:
            _check_clip(clip)

        device = wp.get_device(device)
        frame_counts = np.array([clip.frame_count for clip in clips], dtype=np.int32)
        fps = np.array([clip.fps for clip in clips], dtype=np.float64)
        starts = np.concatenate([[0], np.cumsum(frame_counts)[:-1]]).astype(np.int32)
        quat = np.concatenate([clip.body_quat_w for clip in clips]).astype(np.float64)
        anchor = np.array([[*np.asarray(clip.body_pos_w, np.float64)[0, 0, :2], 0.0] for clip in clips])
        host = {
            "clip_start": starts,
            "clip_frame_count": frame_counts,
            "clip_fps": fps.astype(np.float32),
            "clip_duration": ((frame_counts - 1) / fps).astype(np.float32),
            "joint_pos": np.concatenate([clip.joint_pos for clip in clips]),
            "joint_vel": np.concatenate([clip.joint_vel for clip in clips]),
            "body_pos_w": np.concatenate([np.asarray(clip.body_pos_w, np.float64) - clip_anchor
                                          for clip, clip_anchor in zip(clips, anchor)]),
            "body_quat_w": quat / np.linalg.norm(quat, axis=-1, keepdims=True),
            "body_lin_vel_w": np.concatenate([clip.body_lin_vel_w for clip in clips]),
            "body_ang_vel_w": np.concatenate([clip.body_ang_vel_w for clip in clips]),
        }
        dtypes = {"clip_start": wp.int32, "clip_frame_count": wp.int32, "clip_fps": wp.float32,
                  "clip_duration": wp.float32, "joint_pos": wp.float32, "joint_vel": wp.float32,
                  "body_pos_w": wp.vec3, "body_quat_w": wp.quat, "body_lin_vel_w": wp.vec3, "body_ang_vel_w": wp.vec3}
        arrays = {}
        for name, value in host.items():
            value = np.ascontiguousarray(value, dtype=np.int32 if dtypes[name] is wp.int32 else np.float32)
            arrays[name] = wp.array(value, dtype=dtypes[name], device=device)
        return cls(names, device, arrays, anchor)

    # Sizes ----------------------------------------------------------------------------------------------------

    @property
    def clip_count(self) -> int:
        """Number of clips."""
        return len(self.clip_names)

    @property
    def frame_count(self) -> int:
        """Frames of all clips together."""
        return int(self.joint_pos.shape[0])

    @property
    def joint_count(self) -> int:
        """Joints per frame (29)."""
        return int(self.joint_pos.shape[1])

    @property
    def body_count(self) -> int:
        """Bodies per frame (30)."""
        return int(self.body_pos_w.shape[1])

    def clip_index(self, name: str) -> int:
        """Index of the clip called ``name``.

        Raises:
            KeyError: if no clip has that name.
        """
        try:
            return self.clip_names.index(name)
        except ValueError:
            raise KeyError(f"no clip named {name!r} in the motion library") from None

    def clip(self, index: int) -> MotionClip:
        """Clip ``index`` read back from the device (float32 values, as the kernels see them), in its own coordinates:
        positions in float64 with the anchor added back."""
        start = int(self.clip_start.numpy()[index])
        stop = start + int(self.clip_frame_count.numpy()[index])
        frames = {name: getattr(self, name)[start:stop].numpy().copy() for name in FRAME_FIELDS}
        frames["body_pos_w"] = frames["body_pos_w"].astype(np.float64) + self.clip_anchor[index]
        return MotionClip(name=self.clip_names[index], fps=float(self.clip_fps.numpy()[index]),
                          source="motion library", **frames)

    def memory_bytes(self) -> dict[str, int]:
        """Device memory [bytes] of each array, and their sum under ``"total"``."""
        report = {name: int(getattr(self, name).capacity) for name in _CLIP_FIELDS + FRAME_FIELDS}
        report["total"] = sum(report.values())
        return report

    def describe(self) -> str:
        """One line: clip and frame counts, total duration, device memory."""
        duration = float(np.sum(self.clip_duration.numpy()))
        return (f"MotionLibrary on {self.device}: {self.clip_count} clips, {self.frame_count} frames, "
                f"{duration:.1f} s, {self.memory_bytes()['total'] / 2**20:.2f} MiB")
