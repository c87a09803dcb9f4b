"""Replay the embedded default motions on simulated G1s under PD and measure how well plain PD tracks them.

    python train/replay.py                       # the test split of the procedural dataset, CPU
    python train/replay.py --split train --device cuda --env-count 4096

Every clip starts from its first frame (reference state initialisation); each control step the PD targets are set
to the next reference frame's joint positions (no learned policy: this is the baseline a tracker must beat). The
tracking environment's terminations decide failure (fall, or mean keypoint error > 0.5 m). Prints a per-family
table, the throughput, and, as its last line, the JSON summary; writes a USD rollout of the first clips with their
reference as a ghost.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro
import warp as wp

from unitracker import checks
from unitracker.motion.dataset import DatasetConfig


@dataclass(frozen=True)
class Args:
    split: Literal["train", "test"] = "test"
    """Which split of the default dataset to replay."""
    device: str = checks.AUTO_DEVICE
    """Torch and Warp device: ``auto`` (the GPU where one is available, else the CPU), ``cpu``, ``cuda``."""
    env_count: int = 64
    """Envs (G1 worlds) stepped together; clips are played in batches of this size."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The clips (``--seed-count``, ``--real``, ``--motions``, ...)."""
    out: Path | None = Path("out/replay.usdc")
    """USD rollout of the first ``usd_robots`` clips (robot and reference ghost); None to skip."""
    usd_robots: int = 4
    """Clips recorded into the USD file."""
    gain_scale: float = 1.0
    """Multiplier on the robot table's PD gains (1: the real G1's; plain PD at these gains cannot balance it)."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def main(args: Args) -> None:
    args = dataclasses.replace(args, device=checks.resolve_device(args.device))
    checks.require_positive(env_count=args.env_count, gain_scale=args.gain_scale)
    checks.require_non_negative(usd_robots=args.usd_robots)
    checks.require_dataset(args.dataset)
    if args.out is not None:
        checks.require_writable_file("out", args.out)
    from unitracker.eval.metrics import summarize
    from unitracker.eval.sweep import evaluation_env, reference_replay_policy, sweep
    from unitracker.motion.dataset import Split, default_dataset
    from unitracker.motion.library import MotionLibrary

    wp.config.log_level = logging.WARNING  # no Warp banner, no per-module load lines
    start = time.perf_counter()
    dataset = default_dataset(args.dataset)
    clips = dataset.split_clips(Split(args.split))
    print(f"dataset: {len(dataset.clips)} clips; {args.split} split: {len(clips)} clips, "
          f"{sum(c.duration for c in clips):.0f} s ({time.perf_counter() - start:.1f} s to load)")
    library = MotionLibrary.from_clips(clips, device=args.device)
    env_count = min(args.env_count, len(clips))
    env = evaluation_env(library, env_count, device=args.device, gain_scale=args.gain_scale)
    print(env.sim.describe())

    robots = min(args.usd_robots, env_count)
    recorder = None
    if args.out is not None and robots > 0:
        from unitracker.export.rollout import EnvRecorder

        recorder = EnvRecorder(args.out, robots, list(library.clip_names))

    start = time.perf_counter()
    metrics = sweep(env, list(range(len(clips))), reference_replay_policy(env), on_step=recorder, progress="replay")
    elapsed = time.perf_counter() - start
    tracked_steps = sum(m.frames_tracked for m in metrics)
    if recorder is not None:
        path, frames = recorder.close()
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {frames} frames of {robots} robots and ghosts)")

    by_family = defaultdict(list)
    for clip, m in zip(clips, metrics):
        by_family[dataset.manifest.entry(clip.name).family].append(m)
    print(f"{'family':<16} {'clips':>5} {'SR %':>6} {'MPKPE mm':>9}")
    for family, ms in sorted(by_family.items()):
        s = summarize(ms)
        print(f"{family:<16} {len(ms):>5} {100 * s.success_rate:>6.1f} {s.mpkpe_mm:>9.1f}")
    summary = summarize(metrics)
    print(f"throughput: {tracked_steps / elapsed:,.0f} env-steps/s tracked over {elapsed:.1f} s "
          f"({env_count} envs on {args.device}, observation reads included)")
    out = summary.to_dict()
    out["clips"] = len(metrics)
    print(json.dumps(out))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
