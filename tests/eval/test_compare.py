"""Comparing two evaluation reports: written by the report writer, read back, clip by clip."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from unitracker import robot
from unitracker.eval.compare import compare, format_comparison, read_report
from unitracker.eval.metrics import ClipMetrics
from unitracker.eval.report import write_report

ROOT = Path(__file__).resolve().parents[2]
FAMILIES = {"a/0": "a", "a/1": "a", "b/0": "b", "b/1": "b"}


def _clip(name, mpkpe, *, success=True, offset=(0.0, 0.0, 0.0)):
    count = len(robot.KEYPOINT_BODY_NAMES)
    return ClipMetrics(name=name, frame_count=10, frames_tracked=10 if success else 4, success=success,
                       mpkpe_mm=mpkpe, vel_dist=0.2, acc_dist=3.0, mpkpe_local_mm=0.5 * mpkpe, root_drift_m=0.01,
                       failure="" if success else "tracking", keypoint_error_mm=(mpkpe,) * count,
                       keypoint_offset_mm=(offset,) * count)


def _reports(tmp_path):
    base = [_clip("a/0", 50.0), _clip("a/1", 60.0), _clip("b/0", 70.0), _clip("b/1", 80.0, success=False)]
    other = [_clip("a/0", 40.0, offset=(-5.0, 1.0, 2.0)), _clip("a/1", 66.0), _clip("b/0", 68.0, success=False),
             _clip("b/1", 75.0)]
    write_report(tmp_path / "base", base, FAMILIES, title="base")
    write_report(tmp_path / "other", other, FAMILIES, title="other")
    return tmp_path / "base", tmp_path / "other"


def test_lost_gained_and_closer_over_the_clips_both_track(tmp_path):
    base_dir, other_dir = _reports(tmp_path)
    comparison = compare(read_report(base_dir), read_report(other_dir))
    assert comparison.lost == ("b/0",)
    assert comparison.gained == ("b/1",)
    assert comparison.both == 2  # a/0 (-10 mm) and a/1 (+6 mm)
    assert comparison.closer == 1
    assert comparison.median_diff_mm == pytest.approx(-2.0)
    text = format_comparison(comparison, ("old", "new"))
    assert "| SR % | 75.0 | 75.0 | +0.0 |" in text
    assert "lost by new: b/0; gained: b/1." in text
    assert "| a | 2 | 100.0 | 100.0 | 55.0 | 53.0 | -2.00 |" in text  # frame-pooled means per family
    assert f"| {robot.KEYPOINT_BODY_NAMES[0]} |" in text


def test_reports_of_different_clips_are_refused(tmp_path):
    base_dir, _ = _reports(tmp_path)
    write_report(tmp_path / "fewer", [_clip("a/0", 1.0)], FAMILIES, title="fewer")
    with pytest.raises(ValueError, match="different clips"):
        compare(read_report(base_dir), read_report(tmp_path / "fewer"))


def test_script_prints_markdown_and_a_json_last_line(tmp_path):
    base_dir, other_dir = _reports(tmp_path)
    out = tmp_path / "compare.md"
    result = subprocess.run([sys.executable, str(ROOT / "train/compare.py"), str(base_dir), str(other_dir),
                             "--out", str(out)], capture_output=True, text=True, check=True)
    last = json.loads(result.stdout.strip().splitlines()[-1])
    assert last == {"lost": ["b/0"], "gained": ["b/1"], "both": 2, "closer": 1, "median_diff_mm": -2.0}
    assert out.read_text().startswith("| | base | other | Δ |")
    missing = subprocess.run([sys.executable, str(ROOT / "train/compare.py"), str(base_dir), str(tmp_path / "none")],
                             capture_output=True, text=True)
    assert missing.returncode != 0 and "cannot compare" in missing.stderr


def test_files_kept_under_a_prefix_read_as_their_directory(tmp_path):
    base_dir, _ = _reports(tmp_path)
    flat = tmp_path / "results"
    flat.mkdir()
    for name in ("summary.json", "clips.csv", "keypoints.csv"):
        (flat / f"test_{name}").write_bytes((base_dir / name).read_bytes())
    from_dir, from_prefix = read_report(base_dir), read_report(flat / "test")
    assert (from_prefix.overall, from_prefix.clips, from_prefix.keypoints) == (
        from_dir.overall, from_dir.clips, from_dir.keypoints)
    assert len(from_prefix.keypoints) == len(robot.KEYPOINT_BODY_NAMES)
