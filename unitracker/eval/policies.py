"""Policies the evaluator plays: a trained checkpoint of the teacher, a student or an adapted student.

A policy maps the env's observation dict to actions [E, 23]. The checkpoint's kind and its reader come from
:mod:`unitracker.learn.checkpoint`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

__all__ = ["policy_from_checkpoint"]


def policy_from_checkpoint(path: Path, env, *, residual: bool = True) -> Callable:
    """The deterministic policy of a checkpoint (teacher: action mean; student: prior mean; adapted: ``a + ã``),
    for :func:`unitracker.eval.sweep.sweep`.

    Args:
        path: A checkpoint of train/teacher.py, train/student.py or train/adapt.py.
        env: The env the policy plays in (its observation layout and device are read).
        residual: Adapted checkpoints only: ``False`` plays the frozen student alone (``a``, the residual off).

    Raises:
        ValueError: with ``residual=False``, for a checkpoint that is not an adaptation of a student.
    """
    from unitracker.learn.checkpoint import CheckpointKind, checkpoint_kind, load_deployable, load_teacher

    kind = checkpoint_kind(path)
    if kind is not CheckpointKind.ADAPTED and not residual:
        raise ValueError(f"{path} is not a train/adapt.py checkpoint: it has no residual to switch off")
    if kind is CheckpointKind.TEACHER:
        teacher, _ = load_teacher(path, env.obs_layout, env.action.device)
        return teacher.act_inference
    deployable = load_deployable(path, env.obs_layout, env.action.device)
    if not residual:
        if deployable.student is None:
            raise ValueError(f"{path} was trained from scratch: it has no student to play without the residual")
        deployable = deployable.student
    return lambda obs: deployable(obs["student"])
