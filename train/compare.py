"""Two evaluations of the same clips side by side (``train/evaluate.py --out-dir`` directories, or the prefix of the
same files kept together, as under ``docs/results/``).

    python train/compare.py out/eval_base out/eval_sharp --names base sharp
    python train/compare.py docs/results/teacher/gpu_501it/test docs/results/teacher/test --names GPU GPU+CPU

Prints Markdown: overall metrics with their differences, the clips one policy lost or gained, how many of the clips
both track the second policy tracks more closely (and the median difference), per-family SR and MPKPE, and per
keypoint the error and the mean offset (forward/left/up, mm) when both reports have ``keypoints.csv``. The last line
printed is JSON: ``{"lost", "gained", "both", "closer", "median_diff_mm"}``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import tyro

from unitracker import checks
from unitracker.eval.compare import compare, format_comparison, read_report


@dataclass(frozen=True)
class Args:
    base: tyro.conf.Positional[Path]
    """The reference evaluation (a directory, or a prefix of ``_summary.json``, ``_clips.csv``, ...)."""
    other: tyro.conf.Positional[Path]
    """The evaluation to compare with it (differences are other − base)."""
    names: tuple[str, str] = ("base", "other")
    """Column names of the two."""
    out: Path | None = None
    """Also write the Markdown here."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def main(args: Args) -> None:
    if args.out is not None:
        checks.require_writable_file("out", args.out)
    try:
        comparison = compare(read_report(args.base), read_report(args.other))
    except (FileNotFoundError, ValueError) as error:
        raise SystemExit(f"cannot compare: {error}") from None
    text = format_comparison(comparison, args.names)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
        print(f"wrote {args.out}")
    median = comparison.median_diff_mm
    print(json.dumps({"lost": list(comparison.lost), "gained": list(comparison.gained), "both": comparison.both,
                      "closer": comparison.closer, "median_diff_mm": None if math.isnan(median) else median}))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
