"""Evaluation reports: the per-clip CSV, the summary JSON and a PNG of success and error per motion family."""

from __future__ import annotations

import csv
import json
import math
from collections import Counter, defaultdict
from pathlib import Path

from unitracker import robot
from unitracker.eval.figures import save_figure
from unitracker.eval.metrics import ClipMetrics, pooled_keypoint_errors_mm, summarize
from unitracker.motion.corpus import EvaluationGroup, evaluation_group

__all__ = ["KEYPOINT_COLUMNS", "comparison_table", "group_table", "summary_line", "write_report"]

KEYPOINT_COLUMNS = ("keypoint", "error_mm", "offset_forward_mm", "offset_left_mm", "offset_up_mm")
"""Header of ``keypoints.csv``."""


def group_table(summary: dict) -> str:
    """The ``groups`` of a :func:`write_report` summary as a plain-text table: clips, SR, MPKPE, Vel-Dist, Acc-Dist."""
    lines = [f"{'group':<24}{'clips':>7}{'SR %':>8}{'MPKPE mm':>10}{'Vel-Dist':>10}{'Acc-Dist':>10}"]
    for group, row in summary["groups"].items():
        def cell(key, scale=1.0, digits=1):
            return "n/a" if row[key] is None else f"{row[key] * scale:.{digits}f}"
        lines.append(f"{group:<24}{row['clips']:>7d}{cell('success_rate', 100.0):>8}{cell('mpkpe_mm'):>10}"
                     f"{cell('vel_dist', digits=3):>10}{cell('acc_dist', digits=2):>10}")
    return "\n".join(lines)


def comparison_table(summaries: dict[str, dict], *, families: bool = False, gap: tuple[str, str] | None = None) -> str:
    """Summaries of one set of clips side by side, as a plain-text table: per evaluation group, then over all clips,
    the clips and each summary's SR and MPKPE.

    Args:
        summaries: :func:`write_report` summaries (``summary.json``) of the same clips, by column name.
        families: Also a row per family under its group (in groups of more than one family).
        gap: ``(a, b)``: also ``b - a`` of two of the columns, SR in points and MPKPE in mm.
    """
    first = next(iter(summaries.values()))
    rows: list[tuple[str, str, str | None]] = []  # (label, summary key, group or family)
    for group in first["groups"]:
        rows.append((group, "groups", group))
        members = [family for family in first["families"] if evaluation_group(family) == group]
        if families and len(members) > 1:
            rows += [(f"  {family}", "families", family) for family in members]
    rows.append(("all", "all", None))

    def cells(summary: dict, key: str, name: str | None) -> tuple[float | None, float | None]:
        row = summary[key] if name is None else summary[key].get(name, {})
        rate = row.get("success_rate")
        return None if rate is None else 100.0 * rate, row.get("mpkpe_mm")

    def text(value: float | None, sign: str = "") -> str:
        return "n/a" if value is None else f"{value:{sign}.1f}"

    width = max(len(label) for label, _, _ in rows) + 2
    names = list(summaries) + ([f"{gap[1]} - {gap[0]}"] if gap else [])
    units = [("SR %", "MPKPE mm")] * len(summaries) + ([("SR pts", "mm")] if gap else [])
    lines = [f"{'':<{width}}{'':>6}" + "".join(f" | {name:<16}" for name in names),
             f"{'group / family' if families else 'group':<{width}}{'clips':>6}"
             + "".join(f" | {sr:>6} {mm:>9}" for sr, mm in units)]
    for label, key, name in rows:
        clips = (first[key] if name is None else first[key].get(name, {})).get("clips", 0)
        line = f"{label:<{width}}{clips:>6d}"
        for summary in summaries.values():
            rate, error = cells(summary, key, name)
            line += f" | {text(rate):>6} {text(error):>9}"
        if gap:
            (rate_a, error_a), (rate_b, error_b) = (cells(summaries[g], key, name) for g in gap)
            rate = None if None in (rate_a, rate_b) else rate_b - rate_a
            error = None if None in (error_a, error_b) else error_b - error_a
            line += f" | {text(rate, '+'):>6} {text(error, '+'):>9}"
        lines.append(line)
    return "\n".join(line.rstrip() for line in lines)


def summary_line(metrics: list[ClipMetrics]) -> dict:
    """``{"success_rate", "mpkpe_mm", "vel_dist", "acc_dist", "mpkpe_local_mm", "clips"}`` over all clips (NaN as
    None)."""
    out = summarize(metrics).to_dict()
    out["clips"] = len(metrics)
    return out


def write_report(out_dir: Path, metrics: list[ClipMetrics], families: dict[str, str], *, title: str) -> list[Path]:
    """Write ``clips.csv``, ``summary.json``, ``summary.png`` and (when the clips carry them) ``keypoints.csv``
    under ``out_dir``.

    ``summary.json`` holds the metrics over all clips and over the successful ones (whose ``success_rate`` is still
    that of all clips), the count of each failure
    termination (``{"tracking": 3, "fall": 1}``), the metrics per family and per evaluation group
    (:func:`unitracker.motion.corpus.evaluation_group`: procedural static, locomotion, whole-body, real).
    ``keypoints.csv``: per keypoint,
    the mean distance and the mean signed offset (forward, left, up, in the reference's heading frame) over every
    tracked frame, in mm.

    Args:
        metrics: One entry per evaluated clip.
        families: Motion family of each clip name (the CSV column and the plot's groups).
        title: Plot title (e.g. the policy and split).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "clips.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["clip", "family", "frame_count", "frames_tracked", "success", "mpkpe_mm", "vel_dist",
                         "acc_dist", "failure", "mpkpe_local_mm", "root_drift_m"])
        for m in metrics:
            writer.writerow([m.name, families.get(m.name, ""), m.frame_count, m.frames_tracked, int(m.success),
                             f"{m.mpkpe_mm:.3f}", f"{m.vel_dist:.5f}", f"{m.acc_dist:.5f}", m.failure,
                             f"{m.mpkpe_local_mm:.3f}", f"{m.root_drift_m:.4f}"])
    by_family = defaultdict(list)
    by_group = defaultdict(list)
    for m in metrics:
        by_family[families.get(m.name, "other")].append(m)
        by_group[evaluation_group(families.get(m.name, "other"))].append(m)
    summary = {
        "all": summary_line(metrics),
        "successful": {k: v for k, v in summarize(metrics, successful_only=True).to_dict().items() if k != "clips"},
        "failures": dict(sorted(Counter(m.failure for m in metrics if m.failure).items())),
        "families": {family: summary_line(ms) for family, ms in sorted(by_family.items())},
        "groups": {group: summary_line(by_group[group]) for group in EvaluationGroup if by_group[group]},
    }
    json_path = out_dir / "summary.json"
    json_path.write_text(json.dumps(summary, indent=1, allow_nan=False))
    png_path = out_dir / "summary.png"
    _plot(png_path, summary["families"], title)
    written = [csv_path, json_path, png_path]
    pooled = pooled_keypoint_errors_mm(metrics)
    if pooled is not None:
        written.append(_write_keypoints(out_dir / "keypoints.csv", *pooled))
    return written


def _write_keypoints(path: Path, distance, offset) -> Path:
    names = robot.KEYPOINT_BODY_NAMES
    if len(names) != len(distance):
        raise ValueError(f"{len(distance)} keypoints measured, {len(names)} named")
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(KEYPOINT_COLUMNS)
        for name, d, (x, y, z) in zip(names, distance, offset):
            writer.writerow([name, f"{d:.1f}", f"{x:.1f}", f"{y:.1f}", f"{z:.1f}"])
    return path


def _plot(path: Path, families: dict[str, dict], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(families)
    rate = [100.0 * (families[n]["success_rate"] or 0.0) for n in names]
    error = [families[n]["mpkpe_mm"] if families[n]["mpkpe_mm"] is not None else math.nan for n in names]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(max(6.0, 0.6 * len(names)), 6.0), sharex=True)
    top.bar(names, rate, color="tab:green")
    top.set_ylabel("success rate [%]")
    top.set_ylim(0, 100)
    top.set_title(title)
    bottom.bar(names, error, color="tab:blue")
    bottom.set_ylabel("MPKPE [mm]")
    bottom.tick_params(axis="x", rotation=60)
    fig.tight_layout()
    save_figure(fig, path)
