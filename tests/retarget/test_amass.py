"""AMASS files (SMPL+H G and SMPL-X N layouts) into G1-sized targets, and the retarget CLI end to end."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from unitracker.motion.io import load_clip
from unitracker.motion.validate import MotionFileError
from unitracker.retarget.amass import amass_targets, leg_length, load_amass
from unitracker.retarget.correspondence import correspondence_index
from unitracker.retarget.shape_fit import fit_shape

FPS = 60.0


def _poses(frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A standing body (AMASS's root orientation turns SMPL's y-up into z-up) walking along x at 1 m/s, swinging
    its arms; pelvis 0.93 m above the ground."""
    t = np.arange(frames) / FPS
    root = np.tile([math.pi / 2, 0.0, 0.0], (frames, 1))
    body = np.zeros((frames, 63))
    body[:, 3 * 15 + 2] = 0.3 * np.sin(2 * t)  # left shoulder (joint 16 = body joint 15) about z
    trans = np.stack([t, np.zeros_like(t), np.full_like(t, 0.93)], axis=1)
    return root, body, trans


def write_smplh(path: Path, frames: int = 30, *, rate_key: str = "mocap_framerate") -> Path:
    root, body, trans = _poses(frames)
    poses = np.concatenate([root, body, np.zeros((frames, 90))], axis=1)
    np.savez(path, poses=poses, trans=trans, betas=np.zeros(16), gender=np.array("female"), dmpls=np.zeros((frames, 8)),
             **{rate_key: np.array(FPS)})
    return path


def write_smplx(path: Path, frames: int = 30, *, rate_key: str = "mocap_frame_rate") -> Path:
    root, body, trans = _poses(frames)
    np.savez(path, root_orient=root, pose_body=body, pose_hand=np.zeros((frames, 90)), trans=trans,
             betas=np.zeros(16), num_betas=np.array(16), gender=np.array("neutral"),
             surface_model_type=np.array("smplx"), poses=np.zeros((frames, 165)), **{rate_key: np.array(FPS)})
    return path


@pytest.mark.parametrize("writer, layout", [(write_smplh, "smplh"), (write_smplx, "smplx")])
@pytest.mark.parametrize("rate_key", ["mocap_framerate", "mocap_frame_rate"])
def test_both_layouts_and_frame_rate_spellings_load(tmp_path, writer, layout, rate_key):
    sequence = load_amass(writer(tmp_path / "seq.npz", rate_key=rate_key))
    assert sequence.layout == layout and sequence.fps == FPS and sequence.frame_count == 30
    assert sequence.root_orient.shape == (30, 3) and sequence.body_pose.shape == (30, 63)
    np.testing.assert_allclose(sequence.body_pose, _poses(30)[1])


def test_files_that_are_not_motions_are_refused(tmp_path):
    np.savez(tmp_path / "shape.npz", betas=np.zeros(16), gender=np.array("male"))
    with pytest.raises(MotionFileError, match="shape.npz: no poses: not an AMASS motion file"):
        load_amass(tmp_path / "shape.npz")
    root, body, trans = _poses(10)
    np.savez(tmp_path / "norate.npz", poses=np.zeros((10, 156)), trans=trans)
    with pytest.raises(MotionFileError, match="no frame rate"):
        load_amass(tmp_path / "norate.npz")
    np.savez(tmp_path / "bad.npz", poses=np.zeros((10, 100)), trans=trans, mocap_framerate=np.array(FPS))
    with pytest.raises(MotionFileError, match=r"poses has shape \(10, 100\)"):
        load_amass(tmp_path / "bad.npz")
    with pytest.raises(MotionFileError, match="cannot be read"):
        load_amass(tmp_path / "missing.npz")


def test_targets_stand_on_the_ground_at_g1_size_and_pace(smpl, tmp_path):
    shape = fit_shape(smpl)
    targets = amass_targets(load_amass(write_smplh(tmp_path / "walk_poses.npz", frames=61)), smpl, shape)
    assert targets.shape == (51, 16, 3)  # 1 s at 60 Hz -> 50 Hz
    pelvis, head = targets[:, correspondence_index("pelvis")], targets[:, correspondence_index("head")]
    feet = targets[:, [correspondence_index("left_foot"), correspondence_index("right_foot")]]
    assert np.all(head[:, 2] > pelvis[:, 2]) and np.all(pelvis[:, 2] > feet[..., 2].max(axis=1))
    assert 0.6 < pelvis[0, 2] < 0.9 and feet[..., 2].min() < 0.05  # G1-sized, standing on z = 0
    # The human walks 1 m/s; the G1-sized body strides at the leg-length ratio.
    import torch

    ratio = shape.scale * float(leg_length(smpl, torch.as_tensor(shape.betas, dtype=torch.float32)[None])[0]
                                / leg_length(smpl, torch.zeros(1, 10))[0])
    assert (pelvis[-1, 0] - pelvis[0, 0]) == pytest.approx(ratio, rel=1e-4)
    assert 0.6 < ratio < 0.9


def _cli():
    """train/retarget.py as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_retarget", Path(__file__).resolve().parents[2] / "train" /
                                                  "retarget.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their annotations through sys.modules
    spec.loader.exec_module(module)
    return module


def test_retarget_cli_turns_amass_files_into_clips_and_a_report(smpl_arrays, tmp_path):
    cli = _cli()

    np.savez(tmp_path / "SMPL_NEUTRAL.npz", **smpl_arrays)
    data = tmp_path / "amass" / "CMU" / "01"
    data.mkdir(parents=True)
    write_smplh(data / "01_01_poses.npz", frames=40)
    write_smplx(data / "01_02_stageii.npz", frames=40)
    write_smplh(data / "02_box_lift_poses.npz", frames=40)
    np.savez(data / "shape.npz", betas=np.zeros(16))
    out = tmp_path / "out"
    cli.main(cli.Args(input=tmp_path / "amass", smpl_model=tmp_path, out_dir=out, iterations=30, smooth_iterations=10))
    rows = {r["name"]: r for r in json.loads((out / "report.json").read_text())["clips"]}
    assert set(rows) == {"CMU/01/01_01_poses", "CMU/01/01_02_stageii", "CMU/01/02_box_lift_poses", "CMU/01/shape"}
    assert rows["CMU/01/01_01_poses"]["kept"] and rows["CMU/01/01_02_stageii"]["kept"]
    assert "object" in rows["CMU/01/02_box_lift_poses"]["reason"]
    assert rows["CMU/01/shape"]["reason"].startswith("unreadable") and not rows["CMU/01/shape"]["kept"]
    for row in (rows["CMU/01/01_01_poses"], rows["CMU/01/01_02_stageii"]):
        assert row["link_error_mm"] > 0 and row["foot_skating_mm"] >= 0 and row["joint_limit_hits"] >= 0
    clip = load_clip(out / "clips" / "CMU" / "01" / "01_01_poses.npz")
    assert clip.fps == 50.0 and clip.frame_count == 33
    assert not (out / "clips" / "CMU" / "01" / "02_box_lift_poses.npz").exists()
    assert (out / "shape_fit.npz").is_file() and (out / "report.csv").is_file()
