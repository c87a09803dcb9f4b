"""The reference window: every env's motion interpolated at ``t, t + dt, ..., t + k·dt``, and the time advance.

Each env follows one clip of the :class:`unitracker.motion.library.MotionLibrary` from a motion time ``t`` [s]
(float64, see :mod:`unitracker.kernels.math`). Once per control step, :func:`advance_reference_time` adds the
control step to ``t`` and :func:`update_reference` writes the window of ``future_count + 1`` frames into the
preallocated :class:`ReferenceBuffers`: positions and velocities by lerp, orientations by slerp (unit norm), all
clamped to the clip's last frame past its end. Both launch only on preallocated arrays, so they are recorded into
the control step's graph; observations, rewards, terminations and resets read the buffers in place.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from unitracker import robot
from unitracker.kernels.math import FRAME_SNAP, frame_blend, quat_slerp
from unitracker.motion.library import MotionLibrary

__all__ = [
    "ReferenceBuffers",
    "ReferenceConfig",
    "advance_reference_time",
    "measure_reference_throughput",
    "update_reference",
]


@dataclass(frozen=True)
class ReferenceConfig:
    """Shape and spacing of the reference window."""

    future_count: int = 5
    """Future frames after the current one (the paper's 5): the window holds ``future_count + 1`` frames."""
    step_dt: float = 0.02
    """Control step [s]: spacing of the window's frames and the motion-time advance of one step (50 Hz)."""


class ReferenceBuffers:
    """Per-env motion state and the reference window, preallocated once on one device.

    ``E`` is the env count, ``K + 1`` the window length (frame 0 at the env's motion time, frame ``k`` at
    ``t + k·step_dt``), 30 the bodies of :data:`unitracker.robot.BODY_NAMES`, 29 the joints of
    :data:`unitracker.robot.JOINT_NAMES`. Write into these arrays, never replace them (a captured graph keeps the
    pointers it was recorded with).

    Attributes:
        env_count: ``E``.
        config: Window shape and control step.
        device: The Warp device of the arrays.
        ref_clip_id: Clip of each env (library index), shape [E], int32. Written by the start sampler.
        ref_time: Motion time of frame 0 [s] from the clip's first frame, shape [E], float64. Written by the start
            sampler, advanced by :func:`advance_reference_time`; may run past the clip's end (the window clamps).
        ref_body_pos_w: Link-origin positions [m], shape [E, K + 1, 30] of vec3, world frame.
        ref_body_quat_w: Link orientations, quaternions (x, y, z, w), unit norm, shape [E, K + 1, 30] of quat,
            world frame.
        ref_body_lin_vel_w: Link-origin linear velocities [m/s], shape [E, K + 1, 30] of vec3, world frame.
        ref_body_ang_vel_w: Link angular velocities [rad/s], shape [E, K + 1, 30] of vec3, world frame.
        ref_joint_pos: Joint positions [rad], shape [E, K + 1, 29].
        ref_joint_vel: Joint velocities [rad/s], shape [E, K + 1, 29].
        ref_time_left: Clip duration minus motion time [s], shape [E], float32; negative past the end.
        ref_done: Frame 0 has reached the clip's last frame (nothing left to track), shape [E], bool.
    """

    def __init__(self, env_count: int, *, config: ReferenceConfig = ReferenceConfig(),
                 device: str | wp.Device | None = None):
        if env_count < 1 or config.future_count < 0 or not config.step_dt > 0.0:
            raise ValueError(f"need env_count >= 1, future_count >= 0, step_dt > 0; got {env_count}, {config}")
        self.env_count = env_count
        self.config = config
        self.device = wp.get_device(device)
        body_shape = (env_count, config.future_count + 1, len(robot.BODY_NAMES))
        joint_shape = (env_count, config.future_count + 1, len(robot.JOINT_NAMES))
        d = self.device
        self.ref_clip_id = wp.zeros(env_count, dtype=wp.int32, device=d)
        self.ref_time = wp.zeros(env_count, dtype=wp.float64, device=d)
        self.ref_body_pos_w = wp.zeros(body_shape, dtype=wp.vec3, device=d)
        self.ref_body_quat_w = wp.full(body_shape, wp.quat_identity(), dtype=wp.quat, device=d)
        self.ref_body_lin_vel_w = wp.zeros(body_shape, dtype=wp.vec3, device=d)
        self.ref_body_ang_vel_w = wp.zeros(body_shape, dtype=wp.vec3, device=d)
        self.ref_joint_pos = wp.zeros(joint_shape, dtype=wp.float32, device=d)
        self.ref_joint_vel = wp.zeros(joint_shape, dtype=wp.float32, device=d)
        self.ref_time_left = wp.zeros(env_count, dtype=wp.float32, device=d)
        self.ref_done = wp.zeros(env_count, dtype=wp.bool, device=d)

    @property
    def window_count(self) -> int:
        """Frames per window, ``future_count + 1``."""
        return self.config.future_count + 1

    def memory_bytes(self) -> int:
        """Device memory [bytes] of all buffers."""
        return sum(int(value.capacity) for value in vars(self).values() if isinstance(value, wp.array))


@wp.kernel
def _reference_window(
    # Motion in:
    clip_start: wp.array[wp.int32],
    clip_frame_count: wp.array[wp.int32],
    clip_fps: wp.array[float],
    joint_pos: wp.array2d[float],
    joint_vel: wp.array2d[float],
    body_pos_w: wp.array2d[wp.vec3],
    body_quat_w: wp.array2d[wp.quat],
    body_lin_vel_w: wp.array2d[wp.vec3],
    body_ang_vel_w: wp.array2d[wp.vec3],
    # In:
    step_dt: wp.float64,
    ref_clip_id_in: wp.array[wp.int32],
    ref_time_in: wp.array[wp.float64],
    env_mask_in: wp.array[wp.bool],
    # Out:
    ref_body_pos_w_out: wp.array3d[wp.vec3],
    ref_body_quat_w_out: wp.array3d[wp.quat],
    ref_body_lin_vel_w_out: wp.array3d[wp.vec3],
    ref_body_ang_vel_w_out: wp.array3d[wp.vec3],
    ref_joint_pos_out: wp.array3d[float],
    ref_joint_vel_out: wp.array3d[float],
    ref_time_left_out: wp.array[float],
    ref_done_out: wp.array[wp.bool],
):
    env, k, i = wp.tid()  # i: a body and, where i < joint count, also a joint
    if env_mask_in:
        if not env_mask_in[env]:
            return
    clip = ref_clip_id_in[env]
    start = clip_start[clip]
    frame_count = clip_frame_count[clip]
    fps = clip_fps[clip]
    t = ref_time_in[env] + wp.float64(k) * step_dt
    frame0, frame1, blend = frame_blend(t, fps, frame_count)
    g0 = start + frame0
    g1 = start + frame1

    if i < body_pos_w.shape[1]:
        ref_body_pos_w_out[env, k, i] = wp.lerp(body_pos_w[g0, i], body_pos_w[g1, i], blend)
        ref_body_quat_w_out[env, k, i] = quat_slerp(body_quat_w[g0, i], body_quat_w[g1, i], blend)
        ref_body_lin_vel_w_out[env, k, i] = wp.lerp(body_lin_vel_w[g0, i], body_lin_vel_w[g1, i], blend)
        ref_body_ang_vel_w_out[env, k, i] = wp.lerp(body_ang_vel_w[g0, i], body_ang_vel_w[g1, i], blend)
    if i < joint_pos.shape[1]:
        ref_joint_pos_out[env, k, i] = wp.lerp(joint_pos[g0, i], joint_pos[g1, i], blend)
        ref_joint_vel_out[env, k, i] = wp.lerp(joint_vel[g0, i], joint_vel[g1, i], blend)
    if k == 0 and i == 0:
        last = wp.float64(frame_count - 1)
        ref_time_left_out[env] = float(last / wp.float64(fps) - t)
        ref_done_out[env] = t * wp.float64(fps) >= last - wp.float64(FRAME_SNAP)


def update_reference(library: MotionLibrary, buffers: ReferenceBuffers, *, env_mask: wp.array | None = None) -> None:
    """Write the reference window of every env (or of the envs of ``env_mask``) from its clip and motion time.

    Reads ``buffers.ref_clip_id`` [E] (int32) and ``buffers.ref_time`` [E] (float64, seconds). Writes window frame
    ``k`` at time ``t + k·step_dt`` of every field of :class:`ReferenceBuffers`: positions, velocities and joints by
    lerp, orientations by slerp along the shortest arc (unit norm); and per env ``ref_time_left`` [s] and
    ``ref_done``. Times before 0 read the first frame, times past the clip's last frame read the last frame, and times
    on a frame read that frame bitwise (see :func:`unitracker.kernels.math.frame_blend`). Only clip ``c``'s frames
    are read for an env on clip ``c``. With ``env_mask`` ([E], bool) the other envs' window is left untouched: a
    reset recomputes only the envs it moved to a new start.
    """
    if library.device != buffers.device:
        raise ValueError(f"library on {library.device}, reference buffers on {buffers.device}")
    b = buffers
    wp.launch(
        _reference_window,
        dim=(b.env_count, b.window_count, max(library.body_count, library.joint_count)),
        inputs=[library.clip_start, library.clip_frame_count, library.clip_fps, library.joint_pos, library.joint_vel,
                library.body_pos_w, library.body_quat_w, library.body_lin_vel_w, library.body_ang_vel_w,
                wp.float64(b.config.step_dt), b.ref_clip_id, b.ref_time, env_mask],
        outputs=[b.ref_body_pos_w, b.ref_body_quat_w, b.ref_body_lin_vel_w, b.ref_body_ang_vel_w, b.ref_joint_pos,
                 b.ref_joint_vel, b.ref_time_left, b.ref_done],
        device=b.device,
    )


@wp.kernel
def _advance_time(
    # In:
    step_dt: wp.float64,
    ref_time_in: wp.array[wp.float64],
    # Out:
    ref_time_out: wp.array[wp.float64],
):
    env = wp.tid()
    ref_time_out[env] = ref_time_in[env] + step_dt


def advance_reference_time(buffers: ReferenceBuffers) -> None:
    """Advance every env's motion time ``buffers.ref_time`` [E] (float64, s) by one control step, in place.

    Envs past their clip's end keep advancing (their window stays clamped at the last frame and ``ref_done`` is
    set); the reset path moves them to a new start.
    """
    wp.launch(_advance_time, dim=buffers.env_count, inputs=[wp.float64(buffers.config.step_dt), buffers.ref_time],
              outputs=[buffers.ref_time], device=buffers.device)


def measure_reference_throughput(library: MotionLibrary, env_count: int, future_count: int,
                                 device: str | wp.Device | None, steps: int) -> dict[str, float | int | str]:
    """Time the reference work of a control step (time advance + window) as a replayed graph.

    Every env gets a random clip and a random, off-frame motion time (so every lookup interpolates and slerps:
    the costly case; frame-aligned starts at ``dt = 1 / fps`` only copy frames). The graph restores those times
    before advancing them, so windows stay inside the clips as they do in an env that resets at the clip's end;
    that copy is ``8·env_count`` bytes per step.

    Returns:
        ``device``, ``env_count``, ``future_count``, ``steps``, ``seconds`` (wall time of the timed replays),
        ``ms_per_step``, ``env_steps_per_s``, ``samples_per_s`` (env-frames written per second,
        ``env_count·(future_count + 1)·steps / seconds``), ``buffer_bytes`` and ``library_bytes``.
    """
    device = wp.get_device(device)
    if library.device != device:
        raise ValueError(f"library on {library.device}, asked to measure on {device}")
    buffers = ReferenceBuffers(env_count, config=ReferenceConfig(future_count=future_count), device=device)
    rng = np.random.default_rng(0)
    clip = rng.integers(0, library.clip_count, env_count)
    fraction = rng.uniform(0.0, 1.0, env_count)
    start_time = wp.array(fraction * library.clip_duration.numpy()[clip], dtype=wp.float64, device=device)
    buffers.ref_clip_id.assign(clip.astype(np.int32))

    def step() -> None:
        wp.copy(buffers.ref_time, start_time)
        advance_reference_time(buffers)
        update_reference(library, buffers)

    step()  # compiles and loads the modules outside the capture
    with wp.ScopedCapture(device=device) as capture:
        step()
    for _ in range(3):
        wp.capture_launch(capture.graph)
    wp.synchronize_device(device)
    begin = time.perf_counter()
    for _ in range(steps):
        wp.capture_launch(capture.graph)
    wp.synchronize_device(device)
    seconds = time.perf_counter() - begin
    return {
        "device": str(device),
        "env_count": env_count,
        "future_count": future_count,
        "steps": steps,
        "seconds": seconds,
        "ms_per_step": 1e3 * seconds / steps,
        "env_steps_per_s": env_count * steps / seconds,
        "samples_per_s": env_count * (future_count + 1) * steps / seconds,
        "buffer_bytes": buffers.memory_bytes(),
        "library_bytes": library.memory_bytes()["total"],
    }
