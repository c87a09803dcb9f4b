"""Strip a training checkpoint to what its policy needs to act (networks, normalisers, config, layout).

    python train/ship.py runs/teacher/checkpoint.pt checkpoints/teacher.pt

The result loads wherever the full checkpoint does (``train/evaluate.py``, ``train/student.py --teacher``,
``train/export.py``) but cannot resume training: optimiser, episode buffers, generators and env state are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from unitracker.learn.checkpoint import strip_checkpoint


@dataclass(frozen=True)
class Args:
    source: tyro.conf.Positional[Path]
    """A checkpoint of train/teacher.py, train/student.py or train/adapt.py."""
    target: tyro.conf.Positional[Path]
    """Where the stripped copy goes."""


def main(args: Args) -> None:
    path = strip_checkpoint(args.source, args.target)
    print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB, from {args.source.stat().st_size / 2**20:.1f} MiB)")


if __name__ == "__main__":
    main(tyro.cli(Args))
