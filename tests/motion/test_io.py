"""Readers and writers: round trips of every format, conversions at the boundary, bad files."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from unitracker import robot
from unitracker.motion.io import (
    FileFormat,
    detect_format,
    load_clip,
    load_motion_files,
    resample_clip,
    resample_coordinates,
    save_clip,
    xyzw_to_wxyz,
)
from unitracker.motion.validate import MotionFileError, ValidationConfig, breadth_first_body_order

_ARRAYS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


def _assert_same(a, b, atol):
    for key in _ARRAYS:
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), atol=atol, err_msg=key)


def _mjlab_arrays(clip, body_order=None):
    """A clip as mjlab's csv_to_npz writes it: float32, wxyz, no names."""
    arrays = {k: np.asarray(getattr(clip, k), dtype=np.float32) for k in _ARRAYS}
    arrays["body_quat_w"] = xyzw_to_wxyz(arrays["body_quat_w"])
    if body_order is not None:
        for k in _ARRAYS[2:]:
            arrays[k] = arrays[k][:, body_order]
    arrays["fps"] = np.array([clip.fps])
    return arrays


def test_unitracker_npz_round_trip(clip, kinematics, tmp_path):
    path = save_clip(dataclasses.replace(clip, name="proc/squat/004", licence="CC0"), tmp_path / "a.npz")
    assert detect_format(path) is FileFormat.UNITRACKER
    with np.load(path) as npz:
        assert set(npz.files) >= {"fps", *_ARRAYS, "joint_names", "body_names", "source", "licence"}
        np.testing.assert_allclose(npz["body_quat_w"][..., 0], clip.body_quat_w[..., 3])  # w first in the file
    loaded = load_clip(path, kinematics=kinematics)
    assert (loaded.name, loaded.licence, loaded.source) == ("proc/squat/004", "CC0", clip.source)
    _assert_same(loaded, clip, atol=0.0)


def test_mjlab_npz_round_trip(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "walk.npz", file_format=FileFormat.MJLAB)
    assert detect_format(path) is FileFormat.MJLAB
    with np.load(path) as npz:
        assert "body_names" not in npz.files and npz["joint_pos"].dtype == np.float32
    loaded = load_clip(path, kinematics=kinematics)
    assert loaded.name == "walk"
    _assert_same(loaded, clip, atol=2e-5)


def test_identity_root_in_wxyz_loads_as_xyzw(clip, kinematics, tmp_path):
    root_quat = np.tile([0.0, 0.0, 0.0, 1.0], (clip.frame_count, 1))
    from unitracker.motion.fk import clip_from_joints

    upright = clip_from_joints("upright", 50.0, clip.root_pos_w, root_quat, clip.joint_pos, source="t", licence="t",
                               kinematics=kinematics)
    arrays = _mjlab_arrays(upright)
    np.testing.assert_array_equal(arrays["body_quat_w"][:, 0], np.tile([1.0, 0.0, 0.0, 0.0], (clip.frame_count, 1)))
    np.savez(tmp_path / "identity.npz", **arrays)
    loaded = load_clip(tmp_path / "identity.npz", kinematics=kinematics)
    np.testing.assert_allclose(loaded.root_quat_w, np.tile([0.0, 0.0, 0.0, 1.0], (clip.frame_count, 1)), atol=1e-7)


def test_mjlab_npz_in_breadth_first_order_rejected(clip, kinematics, tmp_path):
    order = robot.index_of(robot.BODY_NAMES, breadth_first_body_order(kinematics))
    np.savez(tmp_path / "isaac.npz", **_mjlab_arrays(clip, order))
    with pytest.raises(MotionFileError, match=r"isaac\.npz: .*cm from FK.*breadth-first"):
        load_clip(tmp_path / "isaac.npz", kinematics=kinematics)


def test_mjlab_npz_other_order_rejected(clip, kinematics, tmp_path):
    order = np.arange(len(robot.BODY_NAMES))
    order[[3, 20]] = order[[20, 3]]
    np.savez(tmp_path / "swapped.npz", **_mjlab_arrays(clip, order))
    with pytest.raises(MotionFileError, match="swapped.npz: stored position of body .* cm from FK"):
        load_clip(tmp_path / "swapped.npz", kinematics=kinematics)


def test_permuted_names_in_file_are_remapped(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "a.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    perm = np.random.default_rng(1).permutation(len(robot.JOINT_NAMES))
    arrays["joint_pos"], arrays["joint_vel"] = arrays["joint_pos"][:, perm], arrays["joint_vel"][:, perm]
    arrays["joint_names"] = arrays["joint_names"][perm]
    np.savez(tmp_path / "b.npz", **arrays)
    _assert_same(load_clip(tmp_path / "b.npz", kinematics=kinematics), clip, atol=0.0)


def test_wrong_joint_count_in_file(clip, kinematics, tmp_path):
    arrays = _mjlab_arrays(clip)
    arrays["joint_pos"], arrays["joint_vel"] = arrays["joint_pos"][:, :23], arrays["joint_vel"][:, :23]
    np.savez(tmp_path / "g1_23dof.npz", **arrays)
    with pytest.raises(MotionFileError, match="g1_23dof.npz: 23 joints, expected the 29"):
        load_clip(tmp_path / "g1_23dof.npz", kinematics=kinematics)


def _holosoma_body_names() -> list[str]:
    names = ["world", "pelvis", "pelvis_contour_link"]
    for side in ("left", "right"):
        names += [f"{side}_{n}_link" for n in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_intermediate_1",
                                               "ankle_pitch", "ankle_roll")]
        names += [f"{side}_ankle_roll_sphere_{i}_link" for i in (3, 4, 5, 1, 2)]
    names += ["waist_yaw_link", "waist_roll_link", "torso_link", "waist_support_link"]
    for side in ("left", "right"):
        names += [f"{side}_{n}_link" for n in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow",
                                               "wrist_roll", "wrist_pitch", "wrist_yaw", "rubber_hand", "thumb",
                                               "pinky")]
    return names


def _holosoma_arrays(clip) -> dict[str, np.ndarray]:
    """holosoma's layout: qpos/qvel, 51 named bodies (ours from FK, extras copied from the pelvis), junk velocities."""
    names = _holosoma_body_names()
    assert len(names) == 51 and set(robot.BODY_NAMES) <= set(names)
    frame_count = clip.frame_count
    body_pos = np.zeros((frame_count, 51, 3))
    body_quat = np.tile([1.0, 0.0, 0.0, 0.0], (frame_count, 51, 1))
    for i, n in enumerate(names):
        source = robot.BODY_NAMES.index(n) if n in robot.BODY_NAMES else (0 if n != "world" else None)
        if source is not None:
            body_pos[:, i] = clip.body_pos_w[:, source]
            body_quat[:, i] = xyzw_to_wxyz(clip.body_quat_w[:, source])
    rng = np.random.default_rng(0)
    qpos = np.concatenate([clip.root_pos_w, xyzw_to_wxyz(clip.root_quat_w), clip.joint_pos], axis=1)
    return {"fps": np.array([50]), "joint_pos": qpos, "joint_vel": rng.normal(size=(frame_count, 35)),
            "body_pos_w": body_pos, "body_quat_w": body_quat, "body_lin_vel_w": rng.normal(size=(frame_count, 51, 3)),
            "body_ang_vel_w": rng.normal(size=(frame_count, 51, 3)), "joint_names": np.array(robot.JOINT_NAMES),
            "body_names": np.array(names)}


def test_holosoma_npz(clip, kinematics, tmp_path):
    np.savez(tmp_path / "holo.npz", **_holosoma_arrays(clip))
    assert detect_format(tmp_path / "holo.npz") is FileFormat.HOLOSOMA
    loaded = load_clip(tmp_path / "holo.npz", kinematics=kinematics)
    # Bodies recomputed on our model, velocities from poses: the stored random velocities are ignored.
    _assert_same(loaded, clip, atol=1e-9)


def test_holosoma_npz_wrong_layout(clip, kinematics, tmp_path):
    arrays = _holosoma_arrays(clip)
    arrays["body_names"] = arrays["body_names"][[0, 1, 2] + list(range(4, 27)) + [3] + list(range(27, 51))]
    np.savez(tmp_path / "holo.npz", **arrays)
    with pytest.raises(MotionFileError, match="cm from FK of the stored qpos"):
        load_clip(tmp_path / "holo.npz", kinematics=kinematics)


def test_csv_round_trip_at_50_hz(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "clip.csv", file_format=FileFormat.CSV)
    assert detect_format(path) is FileFormat.CSV
    row = np.loadtxt(path, delimiter=",")[0]
    assert row.shape == (36,)
    np.testing.assert_allclose(row[3:7], clip.root_quat_w[0], atol=1e-8)  # x, y, z, w in the CSV
    loaded = load_clip(path, csv_fps=50.0, kinematics=kinematics)
    _assert_same(loaded, clip, atol=1e-6)


@pytest.mark.parametrize(("frames_30", "frames_50"), [(91, 151), (70, 116)])
def test_csv_resampled_from_30_hz(clip_factory, kinematics, tmp_path, frames_30, frames_50):
    slow = clip_factory(frame_count=frames_30, fps=30.0)
    path = save_clip(slow, tmp_path / "lafan.csv", file_format=FileFormat.CSV)
    loaded = load_clip(path, kinematics=kinematics)
    assert (loaded.fps, loaded.frame_count) == (50.0, frames_50)
    # Frames on the common grid (every 0.1 s) agree; the last input frame is kept when it lands on the grid.
    np.testing.assert_allclose(loaded.joint_pos[::5], slow.joint_pos[::3][:len(loaded.joint_pos[::5])], atol=1e-7)
    if (frames_30 - 1) % 3 == 0:
        np.testing.assert_allclose(loaded.joint_pos[-1], slow.joint_pos[-1], atol=1e-7)


def test_csv_header_is_skipped(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "clip.csv", file_format=FileFormat.CSV)
    path.write_text("x,y,z,qx,qy,qz,qw," + ",".join(robot.JOINT_NAMES) + "\n" + path.read_text())
    assert load_clip(path, csv_fps=50.0, kinematics=kinematics).frame_count == clip.frame_count


def test_resample_any_rate(clip_factory, kinematics):
    fast = clip_factory(frame_count=41, fps=100.0)
    slow = resample_clip(fast, 50.0, kinematics=kinematics)
    assert slow.frame_count == 21
    np.testing.assert_allclose(slow.body_pos_w, fast.body_pos_w[::2], atol=1e-12)
    root_pos, root_quat, joint_pos = resample_coordinates(
        2.0, np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.array([[0, 0, 0, 1.0], [0, 0, 1.0, 0]]), np.zeros((2, 1)), 4.0)
    np.testing.assert_allclose(root_pos[:, 0], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(root_quat[1], [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])  # slerp: 90 deg of 180


def test_non_50_hz_npz_is_resampled(clip_factory, kinematics, tmp_path):
    slow = clip_factory(frame_count=31, fps=25.0)
    path = save_clip(slow, tmp_path / "slow.npz")
    loaded = load_clip(path, kinematics=kinematics)
    assert (loaded.fps, loaded.frame_count) == (50.0, 61)
    np.testing.assert_allclose(loaded.body_pos_w[::2], slow.body_pos_w, atol=1e-9)


def test_truncated_npz(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "a.npz")
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(MotionFileError, match=r"cut\.npz: unreadable npz"):
        load_clip(tmp_path / "cut.npz", kinematics=kinematics)


def test_truncated_csv(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "clip.csv", file_format=FileFormat.CSV)
    text = path.read_text()
    (tmp_path / "cut.csv").write_text(text[: len(text) // 2])
    with pytest.raises(MotionFileError, match=r"cut\.csv: line \d+ has \d+ columns, expected 36"):
        load_clip(tmp_path / "cut.csv", csv_fps=50.0, kinematics=kinematics)


def test_unreadable_and_foreign_files(kinematics, tmp_path):
    with pytest.raises(MotionFileError, match="missing.npz: cannot read"):
        load_clip(tmp_path / "missing.npz", kinematics=kinematics)
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))
    with pytest.raises(MotionFileError, match=r"other\.npz: not a motion npz"):
        load_clip(tmp_path / "other.npz", kinematics=kinematics)
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MotionFileError, match="bin.csv"):
        load_clip(tmp_path / "bin.csv", kinematics=kinematics)


def test_too_short_file(clip_factory, kinematics, tmp_path):
    path = save_clip(clip_factory(frame_count=8), tmp_path / "short.npz")
    with pytest.raises(MotionFileError, match="short.npz: 8 frames, shorter than the minimum of 10"):
        load_clip(path, kinematics=kinematics)
    assert load_clip(path, kinematics=kinematics, config=ValidationConfig(min_frame_count=2)).frame_count == 8


def test_save_is_atomic(clip, kinematics, tmp_path, monkeypatch):
    path = save_clip(clip, tmp_path / "a.npz")
    before = path.read_bytes()
    with pytest.raises(MotionFileError):
        save_clip(dataclasses.replace(clip, joint_pos=np.full_like(clip.joint_pos, np.nan)), path)

    def failing_savez(file, **arrays):
        file.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", failing_savez)
    with pytest.raises(OSError, match="disk full"):
        save_clip(clip, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]  # no temporary file left


def test_short_csv_is_rejected_before_resampling(clip_factory, kinematics, tmp_path):
    path = save_clip(clip_factory(frame_count=7, fps=30.0), tmp_path / "short.csv", file_format=FileFormat.CSV)
    with pytest.raises(MotionFileError, match="short.csv: 7 frames, shorter than the minimum of 10"):
        load_clip(path, kinematics=kinematics)


@pytest.mark.parametrize(("fps", "message"), [
    (np.array("fifty"), r"fps is 'fifty', expected one frame rate in Hz"),
    (np.array([]), r"fps is \[\], expected one frame rate"),
    (np.array([50.0, 60.0]), r"fps is \[50.0, 60.0\], expected one frame rate"),
    (np.array(0.0), "fps is 0, expected a positive frame rate"),
    (np.array(np.inf), "fps is inf, expected a positive frame rate"),
    (np.array(1e-4), r"fps is 0.0001 Hz, outside the accepted \[1, 1000\] Hz"),
])
def test_npz_fps_that_is_not_a_rate(clip, kinematics, tmp_path, fps, message):
    path = save_clip(clip, tmp_path / "a.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    np.savez(tmp_path / "b.npz", **{**arrays, "fps": fps})
    with pytest.raises(MotionFileError, match=rf"b\.npz: {message}"):
        load_clip(tmp_path / "b.npz", kinematics=kinematics)


def test_npz_fps_repeated_per_frame(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "a.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    np.savez(tmp_path / "b.npz", **{**arrays, "fps": np.full(clip.frame_count, 50)})
    assert load_clip(tmp_path / "b.npz", kinematics=kinematics).fps == 50.0


def test_npz_text_array_refused(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "a.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    np.savez(tmp_path / "b.npz", **{**arrays, "joint_vel": arrays["joint_vel"].astype(str)})
    with pytest.raises(MotionFileError, match=r"b\.npz: joint_vel has dtype <U\d+, expected real numbers"):
        load_clip(tmp_path / "b.npz", kinematics=kinematics)


def test_npz_damaged_inside_a_member_fails_its_crc(clip, kinematics, tmp_path):
    data = bytearray(save_clip(clip, tmp_path / "a.npz").read_bytes())
    at = data.index(b"'shape': (") + len(b"'shape': (")  # the npy header of the first member
    data[at] = ord("1") if data[at] != ord("1") else ord("2")
    (tmp_path / "b.npz").write_bytes(bytes(data))
    with pytest.raises(MotionFileError, match=r"b\.npz: unreadable npz: member '.*' fails its CRC check"):
        load_clip(tmp_path / "b.npz", kinematics=kinematics)


def test_duplicate_clip_names_list_both_files(clip, kinematics, tmp_path):
    first = save_clip(clip, tmp_path / "a" / "walk.csv", file_format=FileFormat.CSV)
    second = save_clip(clip, tmp_path / "b" / "walk.csv", file_format=FileFormat.CSV)
    with pytest.raises(MotionFileError, match=rf"duplicate clip name 'walk': in {re.escape(str(first))} and in "
                                              rf"{re.escape(str(second))}"):
        load_motion_files([tmp_path / "a", tmp_path / "b"], csv_fps=50.0, kinematics=kinematics)
