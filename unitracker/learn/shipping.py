"""Checkpoints to ship: a copy that holds only what a policy needs to act, its weights averaged or halved.

A shipped checkpoint keeps the iteration, config and layout of its source, so every loader of the full checkpoint
(:mod:`unitracker.learn.checkpoint`) loads it; it cannot resume training (no optimiser, episode buffers, generators
or env state).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import torch

from unitracker.learn.checkpoint import (
    Checkpoint,
    CheckpointMismatchError,
    layout_digest,
    open_checkpoint,
    save_checkpoint,
)
from unitracker.learn.normalizer import ObsNormalizer

__all__ = ["INFERENCE_EXTRA", "INFERENCE_LEARNER", "average_checkpoints", "strip_checkpoint"]

INFERENCE_LEARNER = ("actor_critic", "network", "normalizers")
"""Learner entries a policy needs to act: the networks (PPO's ``actor_critic``, DAgger's ``network``) and the
observation normalisers."""
INFERENCE_EXTRA = ("student", "teacher_digest", "averaged_iterations", "ema")
"""Extra entries a policy needs to act or be identified: an adapted policy's frozen student, a student's teacher, the
iterations an averaged policy's weights come from, the decay and length of a moving average shipped instead of the
weights."""
_NETWORKS = ("actor_critic", "network")


def strip_checkpoint(source: str | os.PathLike, target: str | os.PathLike, *,
                     drop_network: tuple[str, ...] = (), half: bool = False, ema: bool = False) -> Path:
    """Write a copy of a checkpoint that holds only what its policy needs to act, to ship or to commit.

    Args:
        drop_network: Name prefixes of ``learner["network"]`` entries to leave out as well (a CVAE student's
            ``training_only`` encoder: its deployable loader accepts their absence).
        half: Store the networks' floating-point weights as float16 (half the file; ``load_state_dict`` casts them
            back to the module's float32, so the policy acts with weights rounded to 11 significant bits). The
            normalisers keep their precision, also those inside a network (an adapted policy's).
        ema: Ship the moving average of the weights kept in training (a student's, ``DAggerConfig.ema_decay``; an
            adapted policy's decoder, ``train/adapt.py --ema-decay``) in their place, with ``extra["ema"]`` holding
            its decay and the updates averaged.

    Raises:
        ValueError: if ``source`` is not a checkpoint of this format, or holds no networks, or (with ``ema``) no
            moving average.
    """
    source = Path(source)
    checkpoint = open_checkpoint(source)
    if ema:
        average = checkpoint.learner.get("ema")
        if average is None:
            raise ValueError(f"{source} keeps no moving average of its weights (train with --dagger.ema-decay, "
                             "or train/adapt.py --ema-decay)")
        key = next(key for key in _NETWORKS if key in checkpoint.learner)
        network = dict(checkpoint.learner[key], **average["weights"])  # the average may cover part of the network
        checkpoint = dataclasses.replace(
            checkpoint, learner=dict(checkpoint.learner, **{key: network}),
            extra=dict(checkpoint.extra, ema={"decay": average["decay"], "count": average["count"]}))
    return _write_inference(checkpoint, target, drop_network, half)


def average_checkpoints(sources: list[str | os.PathLike], target: str | os.PathLike, *,
                        drop_network: tuple[str, ...] = (), half: bool = False) -> Path:
    """Write a stripped checkpoint (as :func:`strip_checkpoint`) whose networks are the mean of several checkpoints'.

    Weight averaging over checkpoints of one run some iterations apart, as in stochastic weight averaging: late in
    training, single checkpoints a few iterations apart can differ by several clips of success while the loss barely
    moves, and their mean is a point between them that is often better than each (measured in
    ``docs/results/README.md``). Every floating-point network weight is averaged (in float64, then cast back; one
    source comes back unchanged); the normalisers (also those inside a network), iteration, config and extra come
    from the last source, and ``extra["averaged_iterations"]`` lists the sources' iterations.

    Raises:
        ValueError: if no source is given, a source is not a checkpoint, or the sources' networks differ in names,
            shapes or non-float entries, or their frozen student or teacher differ.
        CheckpointMismatchError: if the sources were written for different layouts.
    """
    sources = [Path(source) for source in sources]
    if not sources:
        raise ValueError("average_checkpoints needs at least one checkpoint")
    checkpoints = [open_checkpoint(source) for source in sources]
    last = checkpoints[-1]
    for source, checkpoint in zip(sources[:-1], checkpoints[:-1]):
        if layout_digest(checkpoint.layout) != layout_digest(last.layout):
            raise CheckpointMismatchError(f"{source} and {sources[-1]} were written for different layouts")
        if _frozen(checkpoint) != _frozen(last):
            raise ValueError(f"{source} and {sources[-1]} come from different teachers or frozen students: not "
                             "checkpoints of one run")
    learner = dict(last.learner)
    for key in _NETWORKS:
        if key not in learner:
            continue
        networks = [checkpoint.learner.get(key) or {} for checkpoint in checkpoints]
        if any(network.keys() != learner[key].keys() for network in networks):
            raise ValueError(f"the checkpoints' {key} hold different entries: not one architecture")
        averaged = {}
        for name, value in learner[key].items():
            if any(network[name].shape != value.shape for network in networks):
                raise ValueError(f"the checkpoints' {key} differ at {name!r}: not one architecture")
            if value.is_floating_point() and not _is_statistic(name):
                mean = sum(network[name].double() for network in networks) / len(networks)
                averaged[name] = mean.to(value.dtype)
            elif _is_statistic(name) or all(torch.equal(network[name], value) for network in networks):
                averaged[name] = value
            else:
                raise ValueError(f"the checkpoints' {key} differ in the non-float entry {name!r}")
        learner[key] = averaged
    iterations = [checkpoint.iteration for checkpoint in checkpoints]
    last = dataclasses.replace(last, learner=learner, extra=dict(last.extra, averaged_iterations=iterations))
    return _write_inference(last, target, drop_network, half)


def _write_inference(checkpoint: Checkpoint, target: str | os.PathLike, drop_network: tuple[str, ...],
                     half: bool) -> Path:
    learner = {key: value for key, value in checkpoint.learner.items() if key in INFERENCE_LEARNER}
    if drop_network and "network" in learner:
        learner["network"] = {k: v for k, v in learner["network"].items() if not k.startswith(drop_network)}
    if half:
        for key in _NETWORKS:
            if key in learner:
                learner[key] = {k: v.half() if v.is_floating_point() and not _is_statistic(k) else v
                                for k, v in learner[key].items()}
    if not learner.keys() - {"normalizers"}:
        raise ValueError(f"{checkpoint.path} holds no networks (learner entries {sorted(checkpoint.learner)})")
    return save_checkpoint(target, iteration=checkpoint.iteration, learner=learner, layout=checkpoint.layout,
                           config=checkpoint.config,
                           extra={k: v for k, v in checkpoint.extra.items() if k in INFERENCE_EXTRA})


def _is_statistic(name: str) -> bool:
    """Whether a network entry is a normaliser's statistic (an adapted policy keeps its normalisers in its module)."""
    return name.rsplit(".", 1)[-1] in ObsNormalizer.STATISTICS


def _frozen(checkpoint: Checkpoint) -> tuple[Any, Any]:
    """What a checkpoint's policy was trained from: its teacher's digest and its frozen student's digest (or None)."""
    student = checkpoint.extra.get("student")
    return checkpoint.extra.get("teacher_digest"), None if student is None else student["digest"]
