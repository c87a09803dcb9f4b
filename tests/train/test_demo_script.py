"""The README's main job (train/demo.py) end to end at a tiny size: one clip of each evaluation group."""

from __future__ import annotations

import json
from pathlib import Path

from unitracker.motion.corpus import EvaluationGroup
from unitracker.motion.showcase import ShowcaseConfig

SHIPPED_TEACHER = Path(__file__).resolve().parents[2] / "checkpoints" / "teacher.pt"
TINY = ShowcaseConfig(embedded_per_family=1, corpus_seed_count=1, real=False)
"""A clip of each embedded family and seed 0 of the corpus families whose test split holds it, no real clips (they
depend on the machine's cache)."""
GROUPS = [EvaluationGroup.STATIC, EvaluationGroup.LOCOMOTION, EvaluationGroup.WHOLE_BODY]


def test_demo_tracks_with_the_shipped_policy_and_writes_its_outputs(tmp_path, train_script, capsys, monkeypatch):
    demo = train_script("demo")
    monkeypatch.chdir(SHIPPED_TEACHER.parents[1])  # a run in the checkout records the policy without a machine path
    assert demo.shipped_checkpoint().is_file()
    assert not demo.is_deployable(SHIPPED_TEACHER)
    demo.main(demo.Args(checkpoint=SHIPPED_TEACHER, clip_count=1, env_count=3, usd_robots=1, showcase=TINY,
                        out_dir=tmp_path))
    lines = capsys.readouterr().out.strip().splitlines()
    result = json.loads(lines[-1])
    assert result == json.loads((tmp_path / "summary.json").read_text())
    assert result["policy"] == "checkpoints/teacher.pt" and lines[0].startswith("policy checkpoints/teacher.pt ")
    assert result["newton"]["clips"] == result["pd_replay"]["clips"] == 3
    assert result["mujoco"] is None and any("privileged" in line for line in lines)
    assert list(result["groups"]) == GROUPS and result["real_clips"] is None
    for group in GROUPS:
        row = result["groups"][group]
        assert row["newton"]["clips"] == row["pd_replay"]["clips"] == 1 and row["mujoco"] is row["gap"] is None
    assert any(line.startswith("procedural locomotion") and "|" in line for line in lines), "the per-group table"
    # The shipped teacher tracks the easy embedded clip; plain PD at the real gains cannot balance the G1.
    static = result["groups"][EvaluationGroup.STATIC]
    assert static["newton"]["success_rate"] > static["pd_replay"]["success_rate"]
    assert static["newton"]["mpkpe_mm"] < static["pd_replay"]["mpkpe_mm"]
    for name in ("rollout.usdc", "strip.png", "newton/clips.csv", "newton/summary.json", "newton/summary.png",
                 "pd_replay/summary.json"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_demo_with_the_shipped_student_also_plays_it_in_mujoco(tmp_path, train_script, capsys):
    demo = train_script("demo")
    student = SHIPPED_TEACHER.with_name("student.pt")
    assert demo.is_deployable(student) and demo.shipped_checkpoint() == student
    demo.main(demo.Args(checkpoint=student, clip_count=1, env_count=3, baseline=False, video=False, usd_robots=0,
                        showcase=TINY, out_dir=tmp_path))
    lines = capsys.readouterr().out.strip().splitlines()
    result = json.loads(lines[-1])
    assert result["pd_replay"] is None and result["mujoco"]["clips"] == result["newton"]["clips"] == 3
    static = result["groups"][EvaluationGroup.STATIC]
    assert static["mujoco"]["success_rate"] == static["newton"]["success_rate"] == 1.0
    assert abs(static["gap"]["mpkpe_mm"]) < 10.0 and static["gap"]["success_rate"] == 0.0
    assert any(line.startswith("Newton vs MuJoCo") for line in lines), "the per-group sim-to-sim gap"
    for name in ("policy.onnx", "newton/clips.csv", "mujoco/clips.csv", "mujoco/summary.png"):
        assert (tmp_path / name).stat().st_size > 0, name
