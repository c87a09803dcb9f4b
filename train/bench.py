"""Throughput of the G1 simulation, the tracking environment and the reference sampler.

    python train/bench.py --device cuda --env-count 1024 4096 8192 16384              # physics only
    python train/bench.py --device cuda --mode env --env-count 1024 4096 8192 16384   # env and physics
    python train/bench.py --device cuda --mode env --checkpoint checkpoints/teacher.pt   # ... and a tracking policy
    python train/bench.py --device cuda --mode reference --env-count 8192             # motion library
    python train/bench.py --device cuda --mode ppo --env-count 4096 --checkpoint checkpoints/teacher.pt  # stage-1 PPO
    python train/bench.py --device cuda --mode ppo --env-count 4096 --profile-ppo     # ... and torch's profile
    python train/bench.py --device cuda --mode ppo --env-count 4096 --ppo.no-cuda-graph  # ... launched eagerly
    python train/bench.py --device cpu --mode env --env-count 4 16

What each mode measures: :mod:`unitracker.eval.bench`. Env-steps count robots: 4096 envs stepped once make 4096
env-steps. The last line printed is one JSON object. A benchmark prints measurements; it never passes or fails.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro
import warp as wp

from unitracker import checks
from unitracker.eval.bench import BenchConfig, Mode, run_benchmark
from unitracker.motion.dataset import DatasetConfig


@dataclass(frozen=True)
class Args:
    device: str = checks.AUTO_DEVICE
    """Torch and Warp device: ``auto`` (the GPU where one is available, else the CPU), ``cpu``, ``cuda``."""
    env_count: tuple[int, ...] = (1024, 4096, 8192, 16384)
    """World counts to measure, one simulator (and env) each."""
    mode: Mode = "physics"
    """What a step contains."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The clips of ``env``, ``reference`` and ``ppo`` modes (their train split; ``--seed-count``, ``--corpus``,
    ...)."""
    checkpoint: Path | None = None
    """``env`` mode: a checkpoint whose policy also drives the env (teacher, student or adapted); ``ppo`` mode: a
    teacher checkpoint whose networks and normalisers start the learner (else fresh networks)."""
    bench: Annotated[BenchConfig, tyro.conf.arg(name="")] = BenchConfig()
    """Steps, warm-up, PPO iterations, physics settings (``--steps``, ``--ppo.*``, ``--sim.*``)."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def main(args: Args) -> None:
    device = checks.resolve_device(args.device)
    config = args.bench
    checks.require_positive(steps=config.steps, iterations=config.iterations, future_count=config.future_count,
                            gain_scale=config.gain_scale, env_count=min(args.env_count, default=0))
    checks.require_non_negative(warmup_steps=config.warmup_steps, profile_steps=config.profile_steps)
    checks.require_dataset(args.dataset)
    checks.require_file("checkpoint", args.checkpoint)
    wp.config.log_level = logging.WARNING  # no Warp banner, no per-module load lines
    result = run_benchmark(args.mode, config, device=device, env_counts=args.env_count, dataset=args.dataset,
                           checkpoint=args.checkpoint, out=lambda text: print(text, flush=True))
    print(json.dumps(result))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
