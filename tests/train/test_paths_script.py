"""train/paths.py: the root paths of ONNX policies in MuJoCo, with the shipped student on a short motion file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

SHIPPED_STUDENT = Path(__file__).resolve().parents[2] / "checkpoints" / "student.pt"


@pytest.fixture(scope="module")
def student_onnx(train_script, tmp_path_factory):
    export = train_script("export")
    path = tmp_path_factory.mktemp("paths") / "student.onnx"
    export.main(export.Args(checkpoint=SHIPPED_STUDENT, out=path))
    return path


@pytest.fixture(scope="module")
def motion_file(env_clips, tmp_path_factory):
    from unitracker.motion.io import save_clip

    return save_clip(env_clips[0].head(80), tmp_path_factory.mktemp("paths") / "clip.npz")


def test_root_path_agrees_with_the_rollout_metrics(train_script, student_onnx, motion_file):
    from unitracker.eval.mujoco_sim import MujocoSimConfig, MujocoTracker
    from unitracker.export.onnx import load_policy_onnx
    from unitracker.motion.io import load_clip

    paths = train_script("paths")
    clip = load_clip(motion_file)
    tracker = MujocoTracker(load_policy_onnx(student_onnx), config=MujocoSimConfig(early_termination=False))
    path = paths.root_path(tracker, clip, "student")
    assert path.robot_xy.shape == path.reference_xy.shape == (clip.frame_count, 2)
    np.testing.assert_allclose(path.reference_xy, clip.body_pos_w[:, 0, :2], atol=1e-9)
    assert path.drift_m[0] < 1e-6, "reference state initialisation starts on the reference's root"
    # The same rollout played again through run_clip: its root drift is the path's last distance.
    metrics = tracker.run_clip(clip).metrics
    assert metrics.frames_tracked == clip.frame_count
    assert path.drift_m[-1] == pytest.approx(metrics.root_drift_m, abs=1e-9)
    assert path.first_failure == metrics.failure
    if not path.first_failure:
        assert path.steps_before_failure == clip.frame_count - 1


def test_script_compares_policies_and_writes_plot_and_json(train_script, student_onnx, motion_file, tmp_path,
                                                           capsys):
    paths = train_script("paths")
    paths.main(paths.Args(onnx=(student_onnx, student_onnx), labels=("a", "b"), motions=(motion_file,),
                          out_dir=tmp_path))
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    a, b = record["paths"]
    assert (a["policy"], b["policy"]) == ("a", "b") and a["clip"] == b["clip"] == "test/0"
    assert {k: v for k, v in a.items() if k != "policy"} == {k: v for k, v in b.items() if k != "policy"}, \
        "one policy played twice gives the same path"
    assert 0.0 <= a["final_drift_m"] <= a["max_drift_m"]
    assert a["robot_travel_m"] >= a["final_drift_m"] - a["reference_travel_m"], "the triangle inequality"
    assert json.loads((tmp_path / "paths.json").read_text()) == record
    assert (tmp_path / "paths.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="need --real"):
        paths.main(paths.Args(onnx=(student_onnx,), clips=("amp/no_such_clip",), seed_count=1, out_dir=tmp_path))
    with pytest.raises(SystemExit, match="2 labels for 1 policies"):
        paths.main(paths.Args(onnx=(student_onnx,), labels=("a", "b"), motions=(motion_file,)))
