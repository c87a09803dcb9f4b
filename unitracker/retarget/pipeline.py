"""From target sequences to validated unitracker clips: batching by length, clips, per-clip quality rows."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from unitracker.motion.clip import MotionClip
from unitracker.retarget.optimize import FPS, RetargetConfig, RetargetResult, retarget

__all__ = ["RetargetJob", "RetargetedClip", "clip_from_result", "retarget_jobs"]


@dataclass(frozen=True)
class RetargetJob:
    """One sequence to retarget."""

    name: str
    """Clip name."""
    targets: np.ndarray
    """The 16 targets [m], shape [T, 16, 3] at 50 Hz, z-up world, ground at z = 0."""
    source: str
    """Source tag of the clip (the input file)."""
    licence: str
    """Licence tag of the clip."""


@dataclass(frozen=True)
class RetargetedClip:
    """A retargeted sequence: the validated clip and the optimiser's result (with its quality measures)."""

    clip: MotionClip
    """The clip at 50 Hz, bodies by MuJoCo FK, velocities by central differences, validated."""
    result: RetargetResult
    """Root, joints and quality of the fit."""


def clip_from_result(name: str, result: RetargetResult, *, source: str, licence: str, kinematics=None) -> MotionClip:
    """The validated 50 Hz clip of a retargeted sequence.

    Raises:
        MotionFileError: if the clip fails :func:`unitracker.motion.validate.validate` (e.g. fewer than 10 frames).
    """
    from unitracker.motion.fk import clip_from_joints
    from unitracker.motion.validate import default_kinematics, validate

    kinematics = kinematics or default_kinematics()
    clip = clip_from_joints(name, FPS, result.root_pos, result.root_quat_xyzw, result.joint_pos, source=source,
                            licence=licence, kinematics=kinematics)
    return validate(clip, kinematics=kinematics)


def retarget_jobs(jobs: Sequence[RetargetJob], *, config: RetargetConfig = RetargetConfig(), kinematics=None,
                  batch_size: int = 8, on_batch: Callable[[int], None] | None = None
                  ) -> list[RetargetedClip | Exception]:
    """Retarget many sequences, ``batch_size`` at a time, grouping similar lengths to limit padding.

    Args:
        jobs: The sequences.
        config: Optimiser settings.
        kinematics: A :class:`unitracker.retarget.kinematics.TorchG1Kinematics` (its device and dtype are used).
        batch_size: Sequences per optimisation batch.
        on_batch: Called with the number of sequences done after each batch (e.g. a progress bar's ``update``).

    Returns:
        Per job, in order: the clip and result, or the :class:`unitracker.motion.validate.MotionFileError` that
        rejected it (too short, or a clip that fails validation); other errors propagate.
    """
    from unitracker.motion.validate import MotionFileError

    out: list[RetargetedClip | Exception | None] = [None] * len(jobs)
    runnable = []
    for i, job in enumerate(jobs):
        if job.targets.shape[0] < 3:
            out[i] = MotionFileError(f"{job.source}: {job.targets.shape[0]} frames at 50 Hz, too short to retarget")
        else:
            runnable.append(i)
    runnable.sort(key=lambda i: jobs[i].targets.shape[0])
    for start in range(0, len(runnable), batch_size):
        batch = runnable[start:start + batch_size]
        results = retarget([jobs[i].targets for i in batch], config=config, kinematics=kinematics)
        for i, result in zip(batch, results):
            job = jobs[i]
            try:
                out[i] = RetargetedClip(clip_from_result(job.name, result, source=job.source, licence=job.licence),
                                        result)
            except MotionFileError as e:
                out[i] = e
        if on_batch is not None:
            on_batch(len(batch))
    return out
