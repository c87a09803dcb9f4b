"""The README's main job (train/demo.py) end to end at a tiny size, with the shipped teacher."""

from __future__ import annotations

import json
from pathlib import Path

SHIPPED_TEACHER = Path(__file__).resolve().parents[2] / "checkpoints" / "teacher.pt"


def test_demo_tracks_with_the_shipped_policy_and_writes_its_outputs(tmp_path, train_script, capsys):
    demo = train_script("demo")
    assert demo.shipped_checkpoint().is_file()
    assert not demo.is_deployable(SHIPPED_TEACHER)
    demo.main(demo.Args(checkpoint=SHIPPED_TEACHER, clip_count=2, env_count=2, usd_robots=1, out_dir=tmp_path))
    lines = capsys.readouterr().out.strip().splitlines()
    result = json.loads(lines[-1])
    assert result["newton"]["clips"] == result["pd_replay"]["clips"] == 2
    assert result["mujoco"] is None and any("privileged" in line for line in lines)
    # The shipped teacher tracks the easy embedded clips; plain PD at the real gains cannot balance the G1.
    assert result["newton"]["success_rate"] > result["pd_replay"]["success_rate"]
    assert result["newton"]["mpkpe_mm"] < result["pd_replay"]["mpkpe_mm"]
    for name in ("rollout.usdc", "strip.png", "newton/clips.csv", "newton/summary.json", "newton/summary.png"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_demo_with_the_shipped_student_also_plays_it_in_mujoco(tmp_path, train_script, capsys):
    demo = train_script("demo")
    student = SHIPPED_TEACHER.with_name("student.pt")
    assert demo.is_deployable(student) and demo.shipped_checkpoint() == student
    demo.main(demo.Args(checkpoint=student, clip_count=1, env_count=1, baseline=False, video=False, usd_robots=0,
                        out_dir=tmp_path))
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["pd_replay"] is None and result["mujoco"]["clips"] == result["newton"]["clips"] == 1
    assert result["mujoco"]["success_rate"] == result["newton"]["success_rate"] == 1.0
    assert abs(result["mujoco"]["mpkpe_mm"] - result["newton"]["mpkpe_mm"]) < 10.0
    for name in ("policy.onnx", "newton/clips.csv", "mujoco/clips.csv", "mujoco/summary.png"):
        assert (tmp_path / name).stat().st_size > 0, name
