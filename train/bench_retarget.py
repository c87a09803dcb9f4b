"""Throughput of stage-2 retargeting: sequences per second, batched on one device, with the accuracy reached.

    python train/bench_retarget.py --device cuda --batch-sizes 8 32 128 512
    python train/bench_retarget.py --device cpu --batch-sizes 8

The sequences are the procedural G1 clips of at least ``--duration-s``, cut to that length, and turned into the 16
correspondence targets by the G1's own FK (:func:`~unitracker.retarget.optimize.g1_targets`): the same work per
sequence as a human clip of that length, with the answer known. A batch of B cycles through those clips. Each batch
size is timed on a fresh optimisation (the default :class:`~unitracker.retarget.optimize.RetargetConfig`, every
iteration of both phases, results copied back to the host) after one untimed warm-up batch. Printed per batch size:
seconds per batch, sequences/s, mean link error [mm], mean joint-angle error to the source clip [deg], foot skating
[mm per planted frame]. The last line printed is one JSON object. A benchmark prints measurements; it never passes
or fails.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass

import numpy as np
import torch
import tyro

from unitracker import checks, robot
from unitracker.motion.generator import generate_default_clips
from unitracker.retarget.kinematics import TorchG1Kinematics
from unitracker.retarget.optimize import FPS, RetargetConfig, align_ground, g1_targets, retarget


@dataclass(frozen=True)
class Args:
    device: str = checks.AUTO_DEVICE
    """Torch and Warp device: ``auto`` (the GPU where one is available, else the CPU), ``cpu``, ``cuda``."""
    batch_sizes: tuple[int, ...] = (8, 32, 128, 512)
    """Sequences optimised together, one timed batch each."""
    duration_s: float = 8.0
    """[s] length of every sequence."""
    seed_count: int = 5
    """Generator seeds per family of the procedural clips the sequences come from."""
    threads: int | None = None
    """Torch CPU threads (None keeps torch's choice)."""
    config: RetargetConfig = RetargetConfig()
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def main(args: Args) -> None:
    args = dataclasses.replace(args, device=checks.resolve_device(args.device))
    checks.require_positive(batch_sizes=min(args.batch_sizes, default=0), duration_s=args.duration_s,
                            seed_count=args.seed_count, threads=args.threads)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    frames = int(round(args.duration_s * FPS))
    clips = [c for c in generate_default_clips(seed_count=args.seed_count) if c.frame_count >= frames]
    if not clips:
        raise SystemExit(f"no procedural clip lasts {args.duration_s} s")
    kinematics64 = TorchG1Kinematics(dtype=torch.float64)
    sources = [c.head(frames) for c in clips]
    targets = [align_ground(g1_targets(c, kinematics64)) for c in sources]
    kinematics = TorchG1Kinematics(device=device)
    wrists = [robot.JOINT_NAMES.index(n) for n in robot.JOINT_NAMES if "wrist" in n]
    scored = np.setdiff1d(np.arange(len(robot.JOINT_NAMES)), wrists)
    print(f"{len(clips)} source clips of >= {args.duration_s} s ({frames} frames); device {device}; "
          f"{args.config.iterations} + {args.config.smooth_iterations} Adam steps")

    retarget(targets[:2], config=args.config, kinematics=kinematics)  # warm-up: kernels, allocator, cuBLAS
    rows = []
    for batch in args.batch_sizes:
        index = [i % len(targets) for i in range(batch)]
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        _sync(device)
        start = time.perf_counter()
        results = retarget([targets[i] for i in index], config=args.config, kinematics=kinematics)
        _sync(device)
        seconds = time.perf_counter() - start
        joint_error = np.mean([np.degrees(np.abs(r.joint_pos[:, scored] - sources[i].joint_pos[:, scored])).mean()
                               for r, i in zip(results, index, strict=True)])
        row = {"batch": batch, "s_per_batch": seconds, "seq_per_s": batch / seconds,
               "link_error_mm": float(np.mean([r.link_error_mm for r in results])),
               "joint_error_deg": float(joint_error),
               "foot_skating_mm": float(np.mean([r.foot_skating_mm for r in results])),
               "peak_mb": torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None}
        rows.append(row)
        print(f"batch {batch:5d}: {seconds:7.2f} s  {row['seq_per_s']:8.2f} seq/s  link {row['link_error_mm']:.1f} mm"
              f"  joints {row['joint_error_deg']:.2f} deg  skating {row['foot_skating_mm']:.2f} mm/frame")
    print(json.dumps({"device": str(device), "duration_s": args.duration_s, "results": rows}))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
