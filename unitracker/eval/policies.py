"""Policies the evaluator can play: trained checkpoints of the teacher or a student.

A policy maps the env's observation dict to actions [E, 23]. A checkpoint says what it is through its layout: a
teacher (``actor_obs: teacher``, a PPO actor on the oracle observation) or a student (``arch: cvae|mlp``, on the
deployable observation only).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

__all__ = ["policy_from_checkpoint"]


def policy_from_checkpoint(path: Path, env) -> Callable:
    """The deterministic policy of a checkpoint (teacher: action mean; student: prior mean), for
    :func:`unitracker.eval.sweep.sweep`."""
    import torch

    from unitracker.learn.runs import load_student, load_teacher

    layout = torch.load(path, map_location="cpu", weights_only=True)["layout"]
    device = env.action.device
    if "arch" in layout:
        student = load_student(path, env.obs_layout, device)

        def deployed(obs: dict) -> torch.Tensor:
            return student(obs["student"])

        return deployed
    teacher, _ = load_teacher(path, env.obs_layout, device)
    return teacher.act_inference
