"""The paper's fast-adaptation figure: adaptation on the frozen student against training from scratch.

    python train/adapt_compare.py --adapt-dir runs/adapt/residual_proc-steps-014 \
        --scratch-dir runs/adapt/scratch_proc-steps-014                          # plot two finished runs
    python train/adapt_compare.py --train --adapt.student runs/student/<run>/checkpoint.pt \
        --adapt.clips proc/steps/014 --adapt.device cuda --adapt.iterations 300  # train both, then plot

Reads the TensorBoard logs of an adaptation run of ``train/adapt.py`` and of a ``--from-scratch`` run (same clips,
observations and reward) and plots the mean episode length and the mean undiscounted episode return of the training
rollouts against the PPO iteration and against the accumulated training wall time (``perf/train_wall_s``: collection
and update, evaluation sweeps excluded, carried over resumes), as one PNG. With ``--train`` it first runs both
trainings in this process from the ``--adapt.*`` flags (the baseline with ``--from-scratch`` and its own run
directory). The last line printed is JSON with, per run, the iterations logged and the last values.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import tyro

import adapt
from unitracker import checks
from unitracker.eval.curves import finite_series, read_scalars
from unitracker.eval.figures import save_figure

_LENGTH, _RETURN, _WALL = "ppo/episode_length_mean", "ppo/episode_return_mean", "perf/train_wall_s"


@dataclass(frozen=True)
class Args:
    adapt_dir: Path = Path("runs/adapt/compare/residual")
    """Run directory of the adaptation run (its ``tensorboard/`` is read)."""
    scratch_dir: Path = Path("runs/adapt/compare/scratch")
    """Run directory of the from-scratch run."""
    out: Path = Path("out/adapt_compare.png")
    """The figure."""
    train: bool = False
    """Run both trainings first (``--adapt.*`` flags; run directories ``--adapt-dir`` and ``--scratch-dir``)."""
    adapt: adapt.Args = adapt.Args()
    """Settings of both trainings with ``--train`` (``run_dir`` and ``from_scratch`` are set per run)."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def curves(series: dict[str, dict[int, float]], tag: str) -> tuple[list[int], list[float], list[float]]:
    """``(iterations, wall times [s], values)`` of ``tag`` at the iterations where it is finite (the episode
    statistics are NaN in iterations in which no episode ended)."""
    wall = series[_WALL]
    pairs = [(step, value) for step, value in zip(*finite_series(series[tag])) if step in wall]
    return [step for step, _ in pairs], [wall[step] for step, _ in pairs], [value for _, value in pairs]


def plot(path: Path, runs: dict[str, dict[str, dict[int, float]]], title: str) -> Path:
    """Episode length and return (rows) against iterations and wall time (columns), one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10.0, 7.0), sharex="col")
    for row, (tag, label) in enumerate(((_LENGTH, "episode length [steps]"), (_RETURN, "episode return"))):
        for name, series in runs.items():
            steps, wall, values = curves(series, tag)
            axes[row, 0].plot(steps, values, label=name)
            axes[row, 1].plot(wall, values, label=name)
        axes[row, 0].set_ylabel(label)
    axes[1, 0].set_xlabel("PPO iteration")
    axes[1, 1].set_xlabel("training wall time [s]")
    for axis in axes.flat:
        axis.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def main(args: Args) -> None:
    checks.require_writable_file("out", args.out)
    if args.train:
        adapt.main(dataclasses.replace(args.adapt, run_dir=args.adapt_dir, from_scratch=False))
        adapt.main(dataclasses.replace(args.adapt, run_dir=args.scratch_dir, from_scratch=True))
    runs = {"fast adaptation (residual on the student)": args.adapt_dir, "from scratch": args.scratch_dir}
    series = {name: read_scalars(run_dir, (_LENGTH, _RETURN, _WALL)) for name, run_dir in runs.items()}
    config_path = args.adapt_dir / "config.json"
    clips = json.loads(config_path.read_text())["clips"] if config_path.exists() else []
    title = "Fast adaptation against training from scratch"
    if clips:
        title += f" on {', '.join(clips[:3])}{' ...' if len(clips) > 3 else ''}"
    print(f"wrote {plot(args.out, series, title)}")
    summary = {}
    for name, values in series.items():
        steps = sorted(values[_WALL])
        last = {tag: (curves(values, tag)[2] or [None])[-1] for tag in (_LENGTH, _RETURN)}
        summary[name] = {"iterations": steps[-1] if steps else 0,
                         "train_wall_s": values[_WALL][steps[-1]] if steps else None,
                         "episode_length_mean": last[_LENGTH], "episode_return_mean": last[_RETURN]}
    print(json.dumps(summary))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
