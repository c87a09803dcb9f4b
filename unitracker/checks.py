"""Argument checks the ``train/`` scripts run before any expensive work, and their one-line way of failing.

Each script calls a few of these at the top of ``main`` and runs ``main`` through :func:`run_script`::

    def main(args: Args) -> None:
        device = checks.resolve_device(args.device)
        checks.require_positive(env_count=args.env_count, iterations=args.iterations)
        ...

    if __name__ == "__main__":
        checks.run_script(main, tyro.cli(Args))

A check names the flag (keyword ``env_count`` is ``--env-count``) and what is wrong, and raises :class:`UsageError`.
:func:`run_script` prints any error as one line, ``error: ...``, and exits with status 2 (a usage error) or 1; with
``--debug`` (``args.debug``) the traceback comes instead.
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["AUTO_DEVICE", "UsageError", "require_dataset", "require_file", "require_non_negative", "require_positive",
           "require_range", "require_run", "require_writable_dir", "require_writable_file", "resolve_device",
           "run_script"]

AUTO_DEVICE = "auto"
"""``--device auto``: the GPU where one is available (``cuda``, the rank's under torchrun), else the CPU."""
_USAGE_STATUS = 2  # as argparse exits on a bad flag
_ERROR_STATUS = 1
_INTERRUPTED_STATUS = 130  # 128 + SIGINT


class UsageError(ValueError):
    """A command-line argument that the script cannot run with; the message names the flag."""


def flag(name: str) -> str:
    """The command-line flag of an ``Args`` field: ``env_count`` -> ``--env-count``; a positional argument's name in
    angle brackets, ``<source>``, stays as it is."""
    return name if name.startswith("<") else "--" + name.replace("_", "-")


def resolve_device(device: str) -> str:
    """The torch and Warp device a script runs on: ``auto`` resolved once, a CUDA device checked to exist.

    Raises:
        UsageError: for a CUDA device that this machine lacks (suggesting ``--device cpu``), or an unknown name.
    """
    import torch

    if device == AUTO_DEVICE:
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        return device
    if device == "cuda" or device.startswith("cuda:"):
        index = device.partition(":")[2]
        if not torch.cuda.is_available():
            raise UsageError(f"--device {device}: no CUDA GPU is available on this machine (torch sees none); "
                             "pass --device cpu")
        if index and (not index.isdigit() or int(index) >= torch.cuda.device_count()):
            raise UsageError(f"--device {device}: this machine has CUDA devices 0..{torch.cuda.device_count() - 1}")
        return device
    raise UsageError(f"--device {device}: expected auto, cpu, cuda or cuda:<index>")


def require_positive(**values: float | None) -> None:
    """Each value (a count, a cadence, a budget) is > 0; ``None`` (not set) passes."""
    for name, value in values.items():
        if value is not None and not value > 0:
            raise UsageError(f"{flag(name)} must be greater than 0, got {value}")


def require_non_negative(**values: float | None) -> None:
    """Each value is >= 0 (cadences where 0 means never); ``None`` passes."""
    for name, value in values.items():
        if value is not None and not value >= 0:
            raise UsageError(f"{flag(name)} must be 0 or more, got {value}")


def require_range(name: str, value: float, low: float, high: float) -> None:
    """``low <= value <= high``."""
    if not low <= value <= high:
        raise UsageError(f"{flag(name)} must lie in [{low}, {high}], got {value}")


def require_file(name: str, path: Path | None) -> None:
    """An input file exists (``latest`` pointers are followed); ``None`` passes."""
    from unitracker.fileio import resolve_latest

    if path is None:
        return
    try:
        resolved = resolve_latest(path)
    except FileNotFoundError as error:
        raise UsageError(f"{flag(name)} {path}: {error}") from None
    if not resolved.is_file():
        problem = "a directory, not a file" if resolved.is_dir() else "no such file"
        raise UsageError(f"{flag(name)} {path}: {problem}")


def require_run(run) -> None:
    """A training run's :class:`~unitracker.learn.runner.RunConfig` (flags ``--env-count``, ``--iterations``, ...):
    sizes and cadences in range, ``--keep-every`` a multiple of ``--save-every``, the ``--resume`` file there."""
    require_positive(env_count=run.env_count, iterations=run.iterations, save_every=run.save_every,
                     time_budget_s=run.time_budget_s)
    require_non_negative(eval_every=run.eval_every, keep_every=run.keep_every)
    if run.keep_every > 0 and run.keep_every % run.save_every != 0:
        raise UsageError(f"--keep-every {run.keep_every} is not a multiple of --save-every {run.save_every}")
    require_file("resume", run.resume)


def require_dataset(dataset) -> None:
    """A :class:`~unitracker.motion.dataset.DatasetConfig` (flags ``--seed-count``, ``--workers``, ...)."""
    require_non_negative(seed_count=dataset.seed_count)
    require_positive(workers=dataset.workers, motions_csv_fps=dataset.motions_csv_fps)


def require_writable_dir(name: str, path: Path) -> None:
    """An output directory is one, or can be made, and accepts files: it is created and a probe file written and
    removed, so a read-only place fails now and not after the work."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag(name)} {path} is a file, not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        raise UsageError(f"{flag(name)} {path} is not writable ({error.strerror or error})") from None


def require_writable_file(name: str, path: Path) -> None:
    """An output file can be written: it is not a directory and its directory is writable."""
    if path.is_dir():
        raise UsageError(f"{flag(name)} {path} is a directory, not a file")
    require_writable_dir(name, path.parent if str(path.parent) else Path("."))


def run_script(main: Callable[[object], object], args) -> None:
    """Run a script's ``main(args)``; an error ends it with one line on stderr (with ``args.debug``: re-raised)."""
    if getattr(args, "debug", False):
        main(args)
        return
    try:
        main(args)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        sys.exit(_INTERRUPTED_STATUS)
    except Exception as error:  # noqa: BLE001 -- the one place a script's failure becomes its last line
        print(f"error: {_describe(error)}", file=sys.stderr)
        sys.exit(_USAGE_STATUS if isinstance(error, UsageError) else _ERROR_STATUS)


def _describe(error: Exception) -> str:
    """The message of an error the package raises on purpose, else its type and message and the ``--debug`` hint."""
    from unitracker.learn.checkpoint import CheckpointError
    from unitracker.learn.runs import RunDirError

    clear = (UsageError, CheckpointError, RunDirError, FileNotFoundError, NotADirectoryError, PermissionError)
    message = "; ".join(line.strip() for line in str(error).splitlines() if line.strip()) or type(error).__name__
    if isinstance(error, clear) or type(error).__name__ == "MotionFileError":
        return message
    return f"{type(error).__name__}: {message} (pass --debug for the traceback)"

