"""Strip a training checkpoint to what its policy needs to act (networks, normalisers, config, layout).

    python train/ship.py runs/teacher/checkpoint.pt checkpoints/teacher.pt
    python train/ship.py runs/student/cvae_latent64_future5_kl0.1_noise0/checkpoint.pt checkpoints/student.pt \
        --deployable --half                                  # as the shipped student: its moving average of weights
    python train/ship.py runs/student/mlp_future5_noise0/checkpoint.pt student_avg.pt \
        --average runs/student/mlp_future5_noise0/kept/{360,380}.pt      # weights averaged (student.py --keep-every)
    python train/ship.py runs/student/mlp_future5_noise0/checkpoint.pt student_last.pt --no-ema  # its last weights
    python train/ship.py runs/adapt/residual_proc-steps-014+9/checkpoint.pt adapted_ema.pt  # adapt --ema-decay

The result loads wherever the full checkpoint does (``train/evaluate.py``, ``train/student.py --teacher``,
``train/export.py``) but cannot resume training: optimiser, episode buffers, generators and env state are dropped.
With ``--deployable`` a student also drops what only training reads (the CVAE's encoder of oracle observations):
it still evaluates, exports and adapts, but can no longer be distilled further. With ``--average`` the networks are the
mean of the source's and those checkpoints' (of the same run; the source's normalisers and config are kept). A
student's network, or an adapted policy's decoder, is the moving average of its weights when training kept one
(``train/student.py --dagger.ema-decay``, 0.95 by default; ``train/adapt.py --ema-decay``), as for the shipped
student; ``--no-ema`` ships the last weights instead. The line printed says which.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from unitracker import checks
from unitracker.learn.shipping import average_checkpoints, strip_checkpoint


@dataclass(frozen=True)
class Args:
    source: tyro.conf.Positional[Path]
    """A checkpoint of train/teacher.py, train/student.py or train/adapt.py."""
    target: tyro.conf.Positional[Path]
    """Where the stripped copy goes."""
    deployable: bool = False
    """A student checkpoint: also leave out the networks deployment does not use (the CVAE's encoder)."""
    half: bool = False
    """Store the network weights as float16 (half the size; the policy acts with the rounded weights)."""
    average: tuple[Path, ...] = ()
    """Earlier checkpoints of the source's run to average the networks with (weight averaging)."""
    ema: bool = True
    """Ship the moving average of the weights kept in training (a student's, an adapted decoder's) in their place,
    when the checkpoint keeps one (a teacher's never does); ``--no-ema``: its last weights."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def main(args: Args) -> None:
    checks.require_file("<source>", args.source)
    for path in args.average:
        checks.require_file("average", path)
    checks.require_writable_file("<target>", args.target)
    drop = ()
    if args.deployable:
        from unitracker.learn.cvae import CVAE

        drop = CVAE.training_only
    weights = "last weights"
    if args.average:  # another kind of weight averaging: the moving average is not used
        path = average_checkpoints([*args.average, args.source], args.target, drop_network=drop, half=args.half)
        weights = f"mean of {len(args.average) + 1} checkpoints' weights"
    elif args.ema:
        try:
            path = strip_checkpoint(args.source, args.target, drop_network=drop, half=args.half, ema=True)
            weights = "moving average of the weights"
        except ValueError:  # no moving average kept (else the same error comes again below)
            path = strip_checkpoint(args.source, args.target, drop_network=drop, half=args.half)
    else:
        path = strip_checkpoint(args.source, args.target, drop_network=drop, half=args.half)
    print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB, from {args.source.stat().st_size / 2**20:.1f} MiB): "
          f"its {weights}")


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
