"""Show a running :class:`unitracker.env.TrackingEnv` in one of Newton's viewers, with reference ghosts.

The robots are the simulator's own model and state (``viewer.log_state``); each env's reference frame 0 is drawn
beside it as a ghost: a sphere per reference body and a bone per joint (``viewer.log_points`` / ``log_lines``).
Any :class:`newton.viewer.ViewerBase` works: ``ViewerGL`` (a window; needs a display and ``pyglet``),
``ViewerRerun`` (live, or a ``.rrd`` recording; needs ``rerun-sdk``), ``ViewerNull`` (nothing drawn: tests). For a
file without a viewer, :class:`unitracker.export.rollout.EnvRecorder` writes the same scene as a USD rollout.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GHOST_RADIUS", "ViewerClosed", "ViewerHook", "display_available", "viewer_bones"]

GHOST_RADIUS = 0.03
"""Radius [m] of a ghost body's sphere."""
_GHOST_COLOR = (0.3, 0.65, 1.0)
_BONE_WIDTH = 0.015  # [m]
_MIN_BONE_LENGTH = 1e-3  # [m]


class ViewerClosed(Exception):
    """The viewer's window was closed: stop playing."""


def display_available() -> bool:
    """Whether a GL window can open here: a display is set and ``pyglet`` (``ViewerGL``'s window) imports."""
    import importlib.util
    import os

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    return importlib.util.find_spec("pyglet") is not None


def viewer_bones(model) -> np.ndarray:
    """Body index pairs (parent, child) of world 0's joints that join two bodies, shape [joint_count, 2], as
    world-local body indices (:data:`unitracker.robot.BODY_NAMES` order)."""
    parent, child = model.joint_parent.numpy(), model.joint_child.numpy()
    world = model.joint_world.numpy()
    first_body = int(model.body_world_start.numpy()[0])
    keep = (world == 0) & (parent >= 0)
    return np.stack([parent[keep], child[keep]], axis=1) - first_body


class ViewerHook:
    """An ``on_step`` hook for :func:`unitracker.eval.sweep.sweep` that draws every step of the first batch.

    Args:
        viewer: A Newton viewer (not yet given a model).
        env: The env the sweep plays (its simulator's model is shown).
        spacing: Display distance [m] between neighbouring envs along world +y (display only: the viewer's world
            offsets, applied to the ghosts too).
        fps: Control rate [Hz]: frame ``k`` is shown at ``k / fps`` seconds.
        realtime: Wait before each frame until its time has come (a window; a recording does not wait).

    Raises:
        ViewerClosed: from a call, once the viewer's window has been closed.
    """

    def __init__(self, viewer, env, *, spacing: float = 1.5, fps: float = 50.0, realtime: bool = False):
        import warp as wp

        self.viewer, self.fps, self.realtime = viewer, fps, realtime
        self._started: float | None = None
        viewer.set_model(env.sim.model)
        if env.sim.model.world_count > 1:
            viewer.set_world_offsets((0.0, spacing, 0.0))
        offsets = getattr(viewer, "world_offsets", None)
        self._offsets = (np.zeros((env.env_count, 3), np.float32) if offsets is None
                         else offsets.numpy().reshape(-1, 3)[:env.env_count].astype(np.float32))
        self._bones = viewer_bones(env.sim.model)
        self._device = wp.get_device(env.sim.model.device)
        self._first_batch = None
        self.frame_count = 0

    def _array(self, values: np.ndarray):
        import warp as wp

        return wp.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3,
                        device=self._device)

    def __call__(self, env, batch) -> None:
        if self._first_batch is None:
            self._first_batch = tuple(batch)
        if tuple(batch) != self._first_batch:
            return
        if not self.viewer.is_running():
            raise ViewerClosed
        ghost = env.reference.ref_body_pos_w.numpy()[:, 0] + self._offsets[:, None, :]  # [env, body, 3]
        if self.frame_count == 0:  # bodies that share an origin (hip and wrist links) give no bone to draw
            length = np.linalg.norm(ghost[0, self._bones[:, 1]] - ghost[0, self._bones[:, 0]], axis=-1)
            self._bones = self._bones[length > _MIN_BONE_LENGTH]
        viewer = self.viewer
        if self.realtime:
            import time

            now = time.perf_counter()
            self._started = now if self._started is None else self._started
            time.sleep(max(0.0, self._started + self.frame_count / self.fps - now))
        viewer.begin_frame(self.frame_count / self.fps)
        viewer.log_state(env.sim.state)
        viewer.log_points("ghost/bodies", self._array(ghost), GHOST_RADIUS, _GHOST_COLOR)
        viewer.log_lines("ghost/bones", self._array(ghost[:, self._bones[:, 0]]),
                         self._array(ghost[:, self._bones[:, 1]]), _GHOST_COLOR, _BONE_WIDTH)
        viewer.end_frame()
        self.frame_count += 1

    def close(self) -> int:
        """Close the viewer (a recording viewer writes its file); returns the frames shown."""
        self.viewer.close()
        return self.frame_count
