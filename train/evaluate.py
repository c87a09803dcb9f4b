"""Evaluate a policy on a split of the default dataset: every clip from its start, no randomisation or noise.

    python train/evaluate.py --checkpoint runs/teacher/latest/checkpoint.pt --split test
    python train/evaluate.py --replay --split test                   # the PD-replay baseline

Writes ``clips.csv`` (per clip: the metrics, the failure that ended the clip, root-relative MPKPE, root drift),
``summary.json`` (overall, over successful clips, failure counts, per family and per evaluation group: procedural
static, locomotion, whole-body, real), ``summary.png`` and
``keypoints.csv`` (per keypoint: mean error and mean signed offset, forward/left/up in the reference's heading
frame, mm) under ``--out-dir``; the last line printed is ``{"success_rate", "mpkpe_mm", "vel_dist", "acc_dist",
"mpkpe_local_mm", "clips"}``.
Metric definitions: :mod:`unitracker.eval.metrics`.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import torch
import tyro
import warp as wp

from unitracker import checks
from unitracker.motion.dataset import DatasetConfig

_LISTED_CLIPS = 12  # clips named in the message of an empty split

@dataclass(frozen=True)
class Args:
    checkpoint: Path | None = None
    """A checkpoint of train/teacher.py, train/student.py or train/adapt.py: its policy (its mean) acts."""
    replay: bool = False
    """Instead of a checkpoint, PD targets set to the reference act (no learning: the baseline)."""
    split: Literal["train", "test", "stress"] = "test"
    """Which split of the default dataset."""
    device: str = checks.AUTO_DEVICE
    """Torch and Warp device: ``auto`` (the GPU where one is available, else the CPU), ``cpu``, ``cuda``."""
    env_count: int = 1024
    """Clips played at once."""
    noise_level: int = 0
    """Student observation noise level (0, 1, 2: ``unitracker.env.NOISE_LEVELS``)."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The clips (``--seed-count``, ``--corpus``, ``--real``, ``--families``, ``--motions``: those of the training
    run, so that its splits are this run's)."""
    residual: bool = True
    """For a ``train/adapt.py`` checkpoint: play the adapted policy (``a + ã``); ``--no-residual``: the student
    alone."""
    out_dir: Path = Path("out/eval")
    """Where the CSV, JSON and PNG go (checked writable before the sweep)."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def empty_split_message(dataset, split) -> str:
    """Why a split holds no clip: which clips went to which split, and which were filtered out (one line)."""
    entries = dataset.manifest.entries
    counts = {s.value: sum(e.split is s for e in entries) for s in type(split)}
    listed = [f"{e.name} ({e.source}) -> {e.split.value}" for e in entries if e.family == "other"] or \
             [f"{e.name} -> {e.split.value}" for e in entries]
    more = f" and {len(listed) - _LISTED_CLIPS} more" if len(listed) > _LISTED_CLIPS else ""
    dropped = [f"{d.name} ({d.reason})" for d in dataset.filter_report.dropped]
    return (f"the {split.value} split is empty: of {len(entries)} clips, "
            + ", ".join(f"{n} {s}" for s, n in counts.items())
            + (f"; {'; '.join(listed[:_LISTED_CLIPS])}{more}" if listed else "")
            + (f"; filtered out: {'; '.join(dropped[:_LISTED_CLIPS])}" if dropped else "")
            + " (a clip's split follows its name's hash: choose another --split or rename the clips)")


def main(args: Args) -> None:
    from unitracker.eval.policies import policy_from_checkpoint
    from unitracker.eval.report import group_table, summary_line, write_report
    from unitracker.eval.sweep import evaluation_env, reference_replay_policy, sweep
    from unitracker.motion.dataset import Split, default_dataset
    from unitracker.motion.library import MotionLibrary

    from unitracker.env import NOISE_LEVELS
    from unitracker.learn.checkpoint import trained_dataset

    device = checks.resolve_device(args.device)
    checks.require_positive(env_count=args.env_count)
    checks.require_dataset(args.dataset)
    checks.require_range("noise_level", args.noise_level, min(NOISE_LEVELS), max(NOISE_LEVELS))
    if not args.replay and args.checkpoint is None:
        raise checks.UsageError("--checkpoint is required unless --replay")
    checks.require_file("checkpoint", args.checkpoint)
    checks.require_writable_dir("out_dir", args.out_dir)
    torch.set_flush_denormal(True)
    wp.config.log_level = logging.WARNING  # no Warp banner, no per-module load lines
    if args.checkpoint is not None:
        trained, seed_count = trained_dataset(args.checkpoint), args.dataset.seed_count
        if trained.get("seed_count", seed_count) != seed_count:
            print(f"warning: {args.checkpoint} was trained with --seed-count {trained['seed_count']}; with "
                  f"{seed_count} the split is another, and clips it trained on can be in this {args.split} split")
    dataset = default_dataset(args.dataset)
    clips = dataset.split_clips(Split(args.split))
    if not clips:
        raise checks.UsageError(empty_split_message(dataset, Split(args.split)))
    library = MotionLibrary.from_clips(clips, device=device)
    env_count = min(args.env_count, len(clips))
    # A checkpoint's windows (an ablation's), gains and action scale.
    env = evaluation_env(library, env_count, device=device, checkpoint=None if args.replay else args.checkpoint,
                         noise_level=args.noise_level)
    if args.replay:
        policy, name = reference_replay_policy(env), "PD replay"
    else:
        if args.checkpoint is None:
            raise SystemExit("give --checkpoint (or --replay for the PD-replay baseline)")
        policy, name = policy_from_checkpoint(args.checkpoint, env, residual=args.residual), str(args.checkpoint)
    metrics = sweep(env, list(range(len(clips))), policy, progress="evaluate")
    families = {clip.name: dataset.manifest.entry(clip.name).family for clip in clips}
    for path in write_report(args.out_dir, metrics, families, title=f"{name} on {args.split} ({len(clips)} clips)"):
        print(f"wrote {path}")
    print(group_table(json.loads((args.out_dir / "summary.json").read_text())))
    print(json.dumps(summary_line(metrics)))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
