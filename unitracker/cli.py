"""``unitracker``: one installed command with a subcommand per job, each the repository's ``train/<job>.py``.

    unitracker --help                                   # the jobs, one line each
    unitracker demo                                     # = python train/demo.py
    unitracker teacher --env-count 4096 --time-budget-s 540
    unitracker export-usd --clips proc/squat/000 --help

A subcommand runs its script exactly as ``python train/<job>.py`` does (the same ``main``, the same flags and
``--help``; ``-`` in a job name stands for ``_`` in the file name). The scripts stay the one place each job is
written, readable top to bottom and runnable alone, so this is a dispatcher rather than a second CLI over their
``Args``: that would have to import every script, torch and Warp included, to print ``unitracker --help``, or
move each ``main`` out of ``train/``. It needs the scripts beside the package, as in a source checkout installed
with ``pip install -e`` (the README's set-up).
"""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["SCRIPTS_DIR", "job_names", "job_script", "main"]

SCRIPTS_DIR = Path(__file__).resolve().parents[1] / "train"
"""The ``train/`` scripts of the checkout this package is installed from."""


def job_names(scripts_dir: Path = SCRIPTS_DIR) -> list[str]:
    """Every job, by name (``export_usd.py`` is ``export-usd``), sorted."""
    return sorted(p.stem.replace("_", "-") for p in scripts_dir.glob("*.py") if not p.stem.startswith("_"))


def job_script(job: str, scripts_dir: Path = SCRIPTS_DIR) -> Path:
    """The script of a job.

    Raises:
        SystemExit: naming the known jobs, for a job without a script.
    """
    script = scripts_dir / f"{job.replace('-', '_')}.py"
    if "_" in job or not script.is_file():
        raise SystemExit(f"unitracker: no job {job!r}; jobs: {', '.join(job_names(scripts_dir)) or '(none)'}"
                         + ("" if scripts_dir.is_dir() else f" ({scripts_dir} is missing: install unitracker from "
                                                             f"a source checkout with pip install -e)"))
    return script


def _summary(script: Path, width: int = 100) -> str:
    """The first paragraph of a script's docstring (read, not imported), cut to ``width`` characters."""
    import ast

    doc = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8"))) or ""
    paragraph = " ".join(doc.strip().split("\n\n")[0].split())
    return paragraph if len(paragraph) <= width else paragraph[:width - 3].rsplit(" ", 1)[0] + " ..."


def _usage(scripts_dir: Path) -> str:
    jobs = job_names(scripts_dir)
    width = max((len(j) for j in jobs), default=0)
    lines = ["usage: unitracker JOB [FLAGS...]   (unitracker JOB --help: the job's flags)", "", "jobs:"]
    lines += [f"  {job:<{width}}  {_summary(job_script(job, scripts_dir))}" for job in jobs]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Run ``unitracker JOB FLAGS...``: ``train/<job>.py`` as ``__main__`` with ``FLAGS`` as its arguments
    (``sys.argv`` and ``sys.path`` as for ``python train/<job>.py``, restored afterwards)."""
    import runpy

    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage(SCRIPTS_DIR))
        return
    job, flags = argv[0], argv[1:]
    script = job_script(job)
    saved_argv, saved_path = sys.argv, list(sys.path)
    sys.argv = [f"unitracker {job}", *flags]
    sys.path.insert(0, str(script.parent))  # the scripts import their siblings, as under python train/<job>.py
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv, sys.path[:] = saved_argv, saved_path
