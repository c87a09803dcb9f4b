"""Two evaluation reports side by side: what changed between policies scored on the same clips.

Reads the directories :func:`unitracker.eval.report.write_report` writes (``summary.json``, ``clips.csv`` and, when
present, ``keypoints.csv``), or the same files kept under a common prefix (``docs/results/teacher/test`` for
``test_summary.json``, ``test_clips.csv``, ``test_keypoints.csv``). The overall and per-family numbers are the
reports' own (pooled over frames); the per-clip comparison is over the clips both policies tracked to the end, so
that a lost clip does not count as a small error.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

from unitracker.eval.report import KEYPOINT_COLUMNS

__all__ = ["ClipRow", "Comparison", "Report", "compare", "format_comparison", "read_report"]

_OVERALL_LABELS = {"success_rate": "SR %", "mpkpe_mm": "MPKPE mm", "mpkpe_local_mm": "root-relative mm",
                   "vel_dist": "Vel-Dist rad/s", "acc_dist": "Acc-Dist rad/s²"}
"""The overall metrics compared, in order, and their row labels."""


@dataclass(frozen=True)
class ClipRow:
    """What the comparison reads of a row of ``clips.csv`` (columns every report version has)."""

    success: bool
    mpkpe_mm: float


@dataclass(frozen=True)
class Report:
    """An evaluation directory, read back."""

    path: Path
    overall: dict[str, float | None]
    """``summary.json``'s ``all``: success rate, MPKPE, root-relative MPKPE, Vel-Dist, Acc-Dist."""
    successful: dict[str, float | None]
    """The same metrics (but the success rate) over the successful clips."""
    families: dict[str, dict[str, float | None]]
    """Per motion family: ``summary_line`` of its clips."""
    clips: dict[str, ClipRow]
    keypoints: dict[str, tuple[float, float, float, float]]
    """Per keypoint: mean error and mean offset forward, left, up [mm]; empty without ``keypoints.csv``."""


def read_report(path: Path) -> Report:
    """Read the report under ``path`` (a ``train/evaluate.py --out-dir``), or with ``path`` as its files' prefix."""
    path = Path(path)

    def file(name: str) -> Path:
        return path / name if path.is_dir() else path.with_name(f"{path.name}_{name}")

    summary = json.loads(file("summary.json").read_text())
    with open(file("clips.csv"), newline="") as f:
        clips = {
            row["clip"]: ClipRow(row["success"] == "1", float(row["mpkpe_mm"]))
            for row in csv.DictReader(f)
        }
    keypoints = {}
    if file("keypoints.csv").exists():
        with open(file("keypoints.csv"), newline="") as f:
            for row in csv.DictReader(f):
                keypoints[row["keypoint"]] = tuple(float(row[key]) for key in KEYPOINT_COLUMNS[1:])
    return Report(path, summary["all"], summary["successful"], summary["families"], clips, keypoints)


@dataclass(frozen=True)
class Comparison:
    """``other`` against ``base``, clip by clip (differences are ``other - base``)."""

    base: Report
    other: Report
    lost: tuple[str, ...]
    """Clips ``base`` tracked to the end and ``other`` failed."""
    gained: tuple[str, ...]
    """Clips ``base`` failed and ``other`` tracked to the end."""
    both: int
    """Clips both tracked to the end."""
    closer: int
    """Of those, the clips on which ``other``'s MPKPE is lower."""
    median_diff_mm: float
    """Median per-clip MPKPE difference over those clips (NaN if none)."""


def compare(base: Report, other: Report) -> Comparison:
    """Compare two reports of the same clips; raises if their clip sets differ."""
    if base.clips.keys() != other.clips.keys():
        only = sorted(base.clips.keys() ^ other.clips.keys())
        raise ValueError(f"the reports score different clips ({len(only)} in one only, e.g. {only[0]})")
    names = sorted(base.clips)
    lost = tuple(n for n in names if base.clips[n].success and not other.clips[n].success)
    gained = tuple(n for n in names if other.clips[n].success and not base.clips[n].success)
    diffs = [other.clips[n].mpkpe_mm - base.clips[n].mpkpe_mm
             for n in names if base.clips[n].success and other.clips[n].success]
    return Comparison(base, other, lost, gained, len(diffs), sum(d < 0.0 for d in diffs),
                      statistics.median(diffs) if diffs else math.nan)


def format_comparison(comparison: Comparison, names: tuple[str, str] = ("base", "other")) -> str:
    """The comparison as Markdown: overall metrics, lost and gained clips, per family, per keypoint."""
    base, other = comparison.base, comparison.other
    a, b = names
    lines = [f"| | {a} | {b} | Δ |", "|---|---|---|---|"]
    for key, label in _OVERALL_LABELS.items():
        scale = 100.0 if key == "success_rate" else 1.0
        lines.append(_row(label, base.overall.get(key), other.overall.get(key), scale))
    lines.append(_row("MPKPE mm, successful clips", base.successful.get("mpkpe_mm"),
                      other.successful.get("mpkpe_mm")))
    lines.append("")
    lines.append(f"Clips: {len(base.clips)}; lost by {b}: {', '.join(comparison.lost) or 'none'}; "
                 f"gained: {', '.join(comparison.gained) or 'none'}.")
    if comparison.both:
        lines.append(f"On the {comparison.both} clips both track, {b} is closer on {comparison.closer}; median "
                     f"per-clip MPKPE difference {comparison.median_diff_mm:+.1f} mm.")
    lines += ["", f"| family | clips | SR % {a} | SR % {b} | MPKPE {a} | MPKPE {b} | Δ mm |",
              "|---|---|---|---|---|---|---|"]
    for family in sorted(base.families.keys() & other.families.keys()):
        fa, fb = base.families[family], other.families[family]
        lines.append(f"| {family} | {fa['clips']} | {_num(fa['success_rate'], 100.0)} | "
                     f"{_num(fb['success_rate'], 100.0)} | {_num(fa['mpkpe_mm'])} | {_num(fb['mpkpe_mm'])} | "
                     f"{_diff(fa['mpkpe_mm'], fb['mpkpe_mm'])} |")
    shared = [k for k in base.keypoints if k in other.keypoints]
    if shared:
        lines += ["", f"| keypoint | error {a} | error {b} | offset fwd/left/up {a} | offset fwd/left/up {b} |",
                  "|---|---|---|---|---|"]
        for k in shared:
            ka, kb = base.keypoints[k], other.keypoints[k]
            lines.append(f"| {k} | {ka[0]:.1f} | {kb[0]:.1f} | {_offset(ka)} | {_offset(kb)} |")
    return "\n".join(lines)


def _row(label: str, x: float | None, y: float | None, scale: float = 1.0) -> str:
    return f"| {label} | {_num(x, scale)} | {_num(y, scale)} | {_diff(x, y, scale)} |"


def _num(x: float | None, scale: float = 1.0) -> str:
    return "–" if x is None else f"{scale * x:.{_digits(scale * x)}f}"


def _diff(x: float | None, y: float | None, scale: float = 1.0) -> str:
    if x is None or y is None:
        return "–"
    d = scale * (y - x)
    return f"{d:+.{_digits(d)}f}"


def _digits(x: float) -> int:
    """Three significant digits, at least one decimal: 58.6, 0.273, 3.72."""
    magnitude = abs(x)
    return 1 if magnitude >= 10.0 or magnitude == 0.0 else max(1, 2 - math.floor(math.log10(magnitude)))


def _offset(row: tuple[float, float, float, float]) -> str:
    return "/".join(f"{v:+.0f}" for v in row[1:])
