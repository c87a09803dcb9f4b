"""Policies the evaluator can play: trained checkpoints of the teacher, a student or an adapted student.

A policy maps the env's observation dict to actions [E, 23]. A checkpoint says what it is through its layout: a
teacher (``actor_obs: teacher``, a PPO actor on the oracle observation), a student (``arch: cvae|mlp``, on the
deployable observation only) or an adaptation run of ``train/adapt.py`` (``adapt: residual|scratch``: the frozen
student plus the residual decoder, or the decoder alone; deployable observation only).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

__all__ = ["checkpoint_kind", "load_deployable", "policy_from_checkpoint"]


def checkpoint_kind(path: Path) -> str:
    """What a checkpoint holds, read from its layout: ``"teacher"``, ``"student"`` or ``"adapted"``.

    Raises:
        CheckpointError: if ``path`` is not a checkpoint of one of the training scripts (naming the problem).
    """
    from unitracker.learn.checkpoint import CheckpointMismatchError, layout_kind, read_checkpoint

    kind = layout_kind(read_checkpoint(path)["layout"])
    if kind is None:
        raise CheckpointMismatchError(f"{path} is a checkpoint, but of none of train/teacher.py, train/student.py and "
                                      "train/adapt.py")
    return kind.value


def load_deployable(path: Path, obs_layout, device):
    """The deployable policy of a student or adaptation checkpoint: ``forward(student_obs [N, D]) -> action [N, 23]``
    (a student's prior mean, or the student plus its residual decoder, ``a + ã``), on the deployable observation only.

    Raises:
        ValueError: for a teacher checkpoint (it reads the oracle observation, which no robot has).
    """
    kind = checkpoint_kind(path)
    if kind == "adapted":
        from unitracker.learn.residual import load_adapted

        return load_adapted(path, obs_layout, device)
    if kind == "student":
        from unitracker.learn.runs import load_student

        return load_student(path, obs_layout, device)
    raise ValueError(f"{path} is a teacher checkpoint: it reads the oracle observation and is not deployable")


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
    from unitracker.learn.runs import load_teacher

    kind = checkpoint_kind(path)
    if kind != "adapted" and not residual:
        raise ValueError(f"{path} is not a train/adapt.py checkpoint: it has no residual to switch off")
    if kind == "teacher":
        teacher, _ = load_teacher(path, env.obs_layout, env.action.device)
        return teacher.act_inference
    deployable = load_deployable(path, env.obs_layout, env.action.device)
    if not residual:
        if deployable.student is None:
            raise ValueError(f"{path} was trained from scratch: it has no student to play without the residual")
        deployable = deployable.student
    return lambda obs: deployable(obs["student"])
