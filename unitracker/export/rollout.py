"""Record a running :class:`unitracker.env.TrackingEnv` into a USD rollout: robots and their reference ghosts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["EnvRecorder", "PoseRecorder"]


class EnvRecorder:
    """An ``on_step`` hook for :func:`unitracker.eval.sweep.sweep` that records the first envs of the first batch.

    Each call appends one frame: the simulated link poses of envs ``0 .. robot_count - 1`` and the reference frame 0
    of the same envs as translucent ghosts. :meth:`close` writes the file. Both are in the env's frame, where each
    clip starts at the origin horizontally (:mod:`unitracker.motion.library` anchors it), so a clip recorded far from
    the origin is drawn beside the others, not kilometres away; ``env.library.clip_anchor`` holds the offsets.
    """

    def __init__(self, path: Path, robot_count: int, labels: list[str], *, fps: float = 50.0):
        from unitracker.export.usd import RolloutWriter

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.robot_count = robot_count
        self._first_batch = None
        self.writer = RolloutWriter(path, robot_count=robot_count, labels=labels[:robot_count], fps=fps)

    def __call__(self, env, batch) -> None:
        if self._first_batch is None:
            self._first_batch = tuple(batch)
        if tuple(batch) != self._first_batch:
            return
        n = self.robot_count
        body_q = env.sim.state.body_q.numpy().reshape(env.env_count, -1, 7)[:n]
        ref_q = np.concatenate([env.reference.ref_body_pos_w.numpy()[:n, 0],
                                env.reference.ref_body_quat_w.numpy()[:n, 0]], axis=-1)
        self.writer.add_frame(body_q, ref_q)

    def close(self) -> tuple[Path, int]:
        """Write the file; returns its path and the number of frames."""
        frames = self.writer.frame_count
        return self.writer.close(), frames


class PoseRecorder:
    """An ``on_step`` hook for :func:`unitracker.eval.sweep.sweep` that keeps env 0's link positions and its
    reference's, frame by frame, from the first batch (for :func:`unitracker.eval.figures.save_pose_strip`)."""

    def __init__(self):
        self._first_batch = None
        self._robot: list[np.ndarray] = []
        self._reference: list[np.ndarray] = []

    def __call__(self, env, batch) -> None:
        if self._first_batch is None:
            self._first_batch = tuple(batch)
        if tuple(batch) != self._first_batch:
            return
        self._robot.append(env.robot.body_pos_w.numpy()[0].copy())
        self._reference.append(env.reference.ref_body_pos_w.numpy()[0, 0].copy())

    @property
    def body_pos_w(self) -> np.ndarray:
        """The robot's link-origin positions [m], shape [frame_count, body_count, 3], world frame."""
        return np.stack(self._robot)

    @property
    def ref_body_pos_w(self) -> np.ndarray:
        """The reference's, same shape."""
        return np.stack(self._reference)
