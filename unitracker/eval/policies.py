"""Policies the evaluator can play: trained checkpoints of the teacher, a student or an adapted student.

A policy maps the env's observation dict to actions [E, 23]. A checkpoint says what it is through its layout: a
teacher (``actor_obs: teacher``, a PPO actor on the oracle observation), a student (``arch: cvae|mlp``, on the
deployable observation only) or an adaptation run of ``train/adapt.py`` (``adapt: residual|scratch``: the frozen
student plus the residual decoder, or the decoder alone; deployable observation only).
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
    import torch

    from unitracker.learn.runs import load_student, load_teacher

    layout = torch.load(path, map_location="cpu", weights_only=True)["layout"]
    device = env.action.device
    if "adapt" in layout:
        from unitracker.learn.residual import load_adapted

        adapted = load_adapted(path, env.obs_layout, device)
        if residual:
            return lambda obs: adapted(obs["student"])
        if adapted.student is None:
            raise ValueError(f"{path} was trained from scratch: it has no student to play without the residual")
        return lambda obs: adapted.student(obs["student"])
    if not residual:
        raise ValueError(f"{path} is not a train/adapt.py checkpoint: it has no residual to switch off")
    if "arch" in layout:
        student = load_student(path, env.obs_layout, device)

        def deployed(obs: dict) -> torch.Tensor:
            return student(obs["student"])

        return deployed
    teacher, _ = load_teacher(path, env.obs_layout, device)
    return teacher.act_inference
