"""Learning curves of a training run (teacher, student or adaptation) from its TensorBoard logs, as one PNG.

    python train/plot_run.py runs/teacher --out docs/teacher_curves.png
    python train/plot_run.py runs/student/cvae_latent64_future5_kl0.1_noise0 --tags eval/success_rate dagger/loss_action

Without ``--tags`` the panels are the teacher's (episode length and return, evaluation success rate and MPKPE,
penalty curriculum, samples/s); a tag the run lacks is left out.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import tyro

from unitracker import checks
from unitracker.eval.curves import CURVE_PANELS, finite_series, plot_curves, read_scalars


@dataclass(frozen=True)
class Args:
    run_dir: tyro.conf.Positional[Path]
    """The run directory (holding ``tensorboard/``)."""
    out: Path | None = None
    """The PNG (default: ``<run_dir>/curves.png``)."""
    tags: tuple[str, ...] = ()
    """Scalar tags to plot, one panel each (default: the teacher's panels)."""
    smooth: int = 10
    """Trailing moving-average width over per-iteration curves."""
    title: str | None = None
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def main(args: Args) -> None:
    from unitracker.fileio import resolve_latest

    checks.require_positive(smooth=args.smooth)
    args = dataclasses.replace(args, run_dir=resolve_latest(args.run_dir))
    if not args.run_dir.is_dir():
        raise checks.UsageError(f"{args.run_dir} is not a run directory")
    checks.require_writable_file("out", args.out or args.run_dir / "curves.png")
    panels = tuple((tag, tag) for tag in args.tags) or CURVE_PANELS
    series = read_scalars(args.run_dir, tuple(tag for tag, _ in panels))
    out = args.out or args.run_dir / "curves.png"
    print(f"wrote {plot_curves(out, series, args.title or str(args.run_dir), panels, smooth=args.smooth)}")
    last = {}
    for tag, _ in panels:
        steps, values = finite_series(series.get(tag, {}))
        if steps:
            last[tag] = {"iteration": steps[-1], "value": values[-1]}
    print(json.dumps(last))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
