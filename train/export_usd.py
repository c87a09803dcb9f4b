"""Record chosen clips played by a policy (or by PD replay) into a USD rollout with reference ghosts.

    python train/export_usd.py --clips proc/squat/003 proc/kick/011 --out out/rollout.usdc
    python train/export_usd.py --checkpoint runs/teacher/checkpoint.pt --clips proc/march/002 --device cuda

Every clip starts from its first frame; the rollout holds one time sample per control step (50 Hz) until the
longest clip's end. A robot that failed plays on, and a shorter clip's ghost holds its last frame. Opens in usdview,
Omniverse or Blender.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import torch
import tyro
import warp as wp

from unitracker import checks
from unitracker.motion.dataset import DatasetConfig


@dataclass(frozen=True)
class Args:
    clips: tuple[str, ...] = ("proc/squat/000", "proc/arms/000")
    """Clip names of the default dataset (see ``python train/dataset.py list``)."""
    checkpoint: Path | None = None
    """A policy checkpoint; without it the robots replay the reference under PD."""
    out: Path = Path("out/rollout.usdc")
    """The USD file (.usd, .usda or .usdc)."""
    device: str = checks.AUTO_DEVICE
    """Torch and Warp device: ``auto`` (the GPU where one is available, else the CPU), ``cpu``, ``cuda``."""
    gain_scale: float = 1.0
    """PD gain multiplier of the PD replay (it stands only with stiff gains, e.g. 10); a checkpoint uses its own."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The clips (``--seed-count``, ``--real``, ``--motions``, ...)."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def main(args: Args) -> None:
    args = dataclasses.replace(args, device=checks.resolve_device(args.device))
    checks.require_positive(gain_scale=args.gain_scale)
    checks.require_dataset(args.dataset)
    checks.require_file("checkpoint", args.checkpoint)
    checks.require_writable_file("out", args.out)
    from unitracker.eval.policies import policy_from_checkpoint
    from unitracker.eval.sweep import evaluation_env, reference_replay_policy, sweep
    from unitracker.export.rollout import EnvRecorder
    from unitracker.motion.dataset import default_dataset
    from unitracker.motion.library import MotionLibrary

    torch.set_flush_denormal(True)
    wp.config.log_level = logging.WARNING  # no Warp banner, no per-module load lines
    dataset = default_dataset(args.dataset)
    try:
        clips = dataset.named(args.clips)
    except KeyError as e:
        raise SystemExit(f"unknown clips {e.args[0]}; see python train/dataset.py list") from None
    library = MotionLibrary.from_clips(clips, device=args.device)
    env = evaluation_env(library, len(clips), device=args.device, checkpoint=args.checkpoint,
                         gain_scale=args.gain_scale)
    policy = reference_replay_policy(env) if args.checkpoint is None else policy_from_checkpoint(args.checkpoint, env)
    recorder = EnvRecorder(args.out, len(clips), list(library.clip_names))
    metrics = sweep(env, list(range(len(clips))), policy, on_step=recorder, progress="export-usd")
    path, frames = recorder.close()
    for m in metrics:
        print(f"{m.name}: {'tracked' if m.success else 'failed'} after {m.frames_tracked} of {m.frame_count} "
              f"frames, MPKPE {m.mpkpe_mm:.1f} mm")
    print(f"wrote {path}: {frames} frames, {path.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
