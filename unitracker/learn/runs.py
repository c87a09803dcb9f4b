"""Run directories, and the small parts of a training process: its torch numerics (:func:`start_process`), the
tally of reward terms and done reasons over a rollout (:class:`RolloutTally`), the files of each rank and the kept
checkpoints.

Run directories: a run writes its checkpoints, logs and config into one directory. With no ``--run-dir`` a script
makes a new one per run, ``<root>/<YYYYmmdd-HHMMSS>`` (local time; ``-2``, ``-3``, ... when two runs start within one
second), and points ``<root>/latest`` at it (a one-line text file, see :mod:`unitracker.fileio`;
``<root>/latest/checkpoint.pt`` reads through it), so running one command twice keeps both runs. A resume continues
in the directory of the checkpoint it resumes. A directory that already holds a checkpoint is refused unless the run
resumes that checkpoint or ``--overwrite`` says to replace it (:func:`prepare_run_dir`).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import torch

from unitracker.learn.distributed import DistributedContext, init_distributed

__all__ = [
    "RUN_CHECKPOINT",
    "RolloutTally",
    "RunDirError",
    "announce_run_dir",
    "keep_checkpoint",
    "prepare_run_dir",
    "rank_checkpoint",
    "start_process",
]


RUN_CHECKPOINT = "checkpoint.pt"
"""File name of a run's checkpoint in its run directory (rank r > 0: :func:`rank_checkpoint`)."""
_RUN_STAMP = "%Y%m%d-%H%M%S"


class RunDirError(ValueError):
    """A run directory that a new run must not write into (it holds another run's checkpoint)."""


def prepare_run_dir(run_dir: Path | None, *, root: Path, resume: Path | None, overwrite: bool,
                    context: DistributedContext | None = None) -> Path:
    """The directory a training run writes into, checked before any expensive work (see the module docstring).

    Args:
        run_dir: ``--run-dir``; ``None``: the resumed checkpoint's directory, else a new ``<root>/<time>``.
        root: Where the script's runs go by default (``runs/teacher``, ``runs/student/<ablation>``, ...).
        resume: ``--resume``: the checkpoint the run continues (``latest`` pointers are followed).
        overwrite: ``--overwrite``: a new run may replace the checkpoint in ``run_dir``.
        context: The data-parallel group: every rank gets rank 0's new directory name.

    Returns:
        The run directory (not created yet).

    Raises:
        RunDirError: if ``run_dir`` holds a checkpoint that this run neither resumes nor may overwrite, or is a file.
    """
    from unitracker.fileio import resolve_latest

    if resume is not None:
        resume = resolve_latest(resume)
    if run_dir is None:
        run_dir = resume.parent if resume is not None else _new_run_dir(root, context)
    run_dir = resolve_latest(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"--run-dir {run_dir} is a file, not a directory")
    held = sorted(run_dir.glob("*.pt")) if run_dir.is_dir() else []
    resumes_here = resume is not None and resume.resolve().parent == run_dir.resolve()
    if held and not resumes_here and not overwrite:
        raise RunDirError(f"--run-dir {run_dir} holds the checkpoint of another run ({held[0].name}): pass --resume "
                          f"{run_dir / RUN_CHECKPOINT} to continue it, --overwrite to replace it, or another --run-dir")
    return run_dir


def announce_run_dir(run_dir: Path, *, overwrite: bool, defaulted: bool, log) -> None:
    """Create the run directory, say where the run writes (and that it replaces a checkpoint, with ``--overwrite``),
    and point ``<root>/latest`` at a new default directory. Call on rank 0 once setup has succeeded."""
    from unitracker.fileio import write_latest

    replaced = sorted(run_dir.glob("*.pt")) if run_dir.is_dir() else []
    run_dir.mkdir(parents=True, exist_ok=True)
    if overwrite and replaced:
        log.print(f"--overwrite: this run replaces {', '.join(p.name for p in replaced)} in {run_dir}")
    if defaulted:
        write_latest(run_dir)
    log.print(f"run directory {run_dir}")


def _new_run_dir(root: Path, context: DistributedContext | None) -> Path:
    """``<root>/<local time>[-k]`` that does not exist yet, the same name on every rank (rank 0 picks it)."""
    stamp, suffix = int(time.time()), 1
    while (root / _stamp_name(stamp, suffix)).exists():
        suffix += 1
    if context is not None and context.is_distributed:
        agreed = torch.tensor([stamp, suffix] if context.is_main else [0, 0], dtype=torch.int64, device=context.device)
        context.all_reduce_sum_(agreed)
        stamp, suffix = (int(v) for v in agreed.tolist())
    return root / _stamp_name(stamp, suffix)


def _stamp_name(stamp: int, suffix: int) -> str:
    name = time.strftime(_RUN_STAMP, time.localtime(stamp))
    return name if suffix == 1 else f"{name}-{suffix}"


class RolloutTally:
    """Sums over one rollout of every reward term and done reason (all envs and steps, kept on the device)."""

    def __init__(self, term_names: tuple[str, ...], device: torch.device):
        from unitracker.kernels.terminations import INVALID_BITS, DoneReason

        self.term_names = term_names
        self.reasons = [reason for reason in DoneReason if reason != DoneReason.NONE]
        self.invalid = [reason for reason in self.reasons if reason & int(INVALID_BITS)]
        self.terms = torch.zeros(len(term_names), device=device)
        self.dones = torch.zeros(len(self.reasons), device=device)
        self.invalid_counts: dict[str, int] = {}
        """Ends of the last counted rollout by each invalid done reason (non-finite action or state, overflow)."""

    def add(self, info: dict) -> None:
        """Count one env step (``info`` of :meth:`unitracker.env.TrackingEnv.step`)."""
        self.terms += info["reward_terms"].sum(dim=0)
        self.dones += torch.stack([((info["done_reason"] & int(r)) != 0).sum() for r in self.reasons])

    def scalars(self, samples: int) -> dict[str, float]:
        """Per-sample means as ``reward/<term>`` and ``done/<reason>`` (one host sync), then start afresh."""
        out = {f"reward/{n}": v / samples for n, v in zip(self.term_names, self.terms.tolist())}
        counts = self.dones.tolist()
        out |= {f"done/{r.name.lower()}": v / samples for r, v in zip(self.reasons, counts)}
        self.invalid_counts = {r.name.lower(): int(v) for r, v in zip(self.reasons, counts) if r in self.invalid and v}
        self.terms.zero_()
        self.dones.zero_()
        return out

    def invalid_message(self, iteration: int) -> str | None:
        """A line for the log when the last counted rollout held invalid transitions (else None)."""
        if not self.invalid_counts:
            return None
        counts = ", ".join(f"{count} {name}" for name, count in self.invalid_counts.items())
        return (f"iteration {iteration}: invalid env steps ({counts}) on this process: those envs were reset alone and "
                "their transitions left out of learning")


def rank_checkpoint(path: Path, rank: int) -> Path:
    """The checkpoint file of process ``rank`` for a run whose checkpoint is ``path``: rank 0's is the run's own;
    every other rank keeps its own env, sampler and generator states (its envs differ) beside it, as
    ``<stem>.rank<r>.pt``. A resume reads each rank's own."""
    return path if rank == 0 else path.with_name(f"{path.stem}.rank{rank}{path.suffix}")


def keep_checkpoint(path: str | os.PathLike, iteration: int) -> Path:
    """Keep the checkpoint of ``iteration`` at ``path`` as ``<its directory>/kept/<iteration>.pt`` beside the latest.

    A hard link where the file system allows it (no copy; the next save replaces ``path`` with a new file and leaves
    the kept one alone), else a copy. Returns the kept file's path.
    """
    path = Path(path)
    kept = path.parent / "kept" / f"{iteration}.pt"
    kept.parent.mkdir(exist_ok=True)
    kept.unlink(missing_ok=True)
    try:
        os.link(path, kept)
    except OSError:
        shutil.copyfile(path, kept)
    return kept


def start_process(device: str, *, tf32: bool) -> DistributedContext:
    """Set a training process's torch numerics, then join the data-parallel group (or run alone).

    Denormals are flushed to zero: Adam's second moments and the small output layers underflow to denormals, which
    run ~50x slower on CPUs. With ``tf32`` the networks' float32 matmuls may run on CUDA tensor cores with TF32
    inputs (10-bit mantissa, float32 accumulation): at fp32 rate the PPO update of the teacher, about 10 MFLOP per
    sample and epoch for its actor and critic, takes as long as the rollout. The env's Warp kernels are unaffected.
    """
    torch.set_flush_denormal(True)
    torch.backends.cuda.matmul.allow_tf32 = tf32
    torch.backends.cudnn.allow_tf32 = tf32
    return init_distributed(device=device)
