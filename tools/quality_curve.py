"""Draw a time-to-quality curve from its CSV: success rate and MPKPE of each evaluation group against GPU minutes.

    python tools/quality_curve.py docs/results/universal/curve.csv

The CSV has a row per evaluation: ``evaluation`` (what was scored), ``group``, ``iteration``, ``samples_m``,
``gpu_minutes``, ``success_rate``, ``mpkpe_mm``, ``clips``. Writes the PNG beside it (same stem).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path


def main(path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from unitracker.eval.figures import save_figure

    rows = list(csv.DictReader(path.open()))
    series: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        series.setdefault((row["evaluation"], row["group"]), []).append(row)
    fig, (rate, error) = plt.subplots(1, 2, figsize=(11, 4))
    for (evaluation, group), points in series.items():
        minutes = [float(p["gpu_minutes"]) for p in points]
        style = dict(marker="o", lw=1.5) if evaluation == "test split" else dict(ls="--", lw=1.0, color="0.5")
        label = f"{group}, {evaluation} ({points[0]['clips']} clips)"
        rate.plot(minutes, [100.0 * float(p["success_rate"]) for p in points], label=label, **style)
        error.plot(minutes, [float(p["mpkpe_mm"]) for p in points], label=label, **style)
    rate.set_ylabel("success rate [%]")
    error.set_ylabel("MPKPE [mm]")
    for ax in (rate, error):
        ax.set_xlabel("GPU minutes of stage-1 training (one card: H100 to 34.6 min, then H200)")
        ax.grid(alpha=0.3)
    rate.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path.with_suffix(".png"))


if __name__ == "__main__":
    print(f"wrote {main(Path(sys.argv[1]))}")
