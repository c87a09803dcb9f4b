"""CSV files with a declared frame rate: the sidecar round trip, which rate wins, refusals naming the file."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from unitracker.motion.csv_io import csv_sidecar_path
from unitracker.motion.dataset import DatasetConfig, default_dataset
from unitracker.motion.io import FileFormat, load_clip, load_motion_files, resample_clip, save_clip
from unitracker.motion.validate import MotionFileError


def _assert_same(a, b, atol):
    for key in ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), atol=atol, err_msg=key)


def _csv_with_sidecar(clip, path, fps):
    save_clip(clip, path, file_format=FileFormat.CSV)
    csv_sidecar_path(path).write_text(json.dumps({"fps": fps}))
    return path


def test_sidecar_path():
    assert csv_sidecar_path("/data/walk.csv").as_posix() == "/data/walk.csv.json"


def test_sidecar_round_trip_at_60_hz(procedural, kinematics, tmp_path):
    """A procedural clip relabelled as 60 Hz, written as CSV + sidecar: read back at 50 Hz, equal to resampling."""
    from unitracker.motion.fk import clip_from_joints

    source = procedural("squat", 0)
    fast = clip_from_joints("squat60", 60.0, source.root_pos_w, source.root_quat_w, source.joint_pos,
                            source="t", licence="t", kinematics=kinematics)
    path = _csv_with_sidecar(fast, tmp_path / "squat60.csv", 60)
    loaded = load_clip(path, kinematics=kinematics)  # the default 30 Hz is overruled by the sidecar
    assert (loaded.fps, loaded.name) == (50.0, "squat60")
    assert loaded.duration == pytest.approx(fast.duration, abs=1.0 / 50.0)
    _assert_same(loaded, resample_clip(fast, 50.0, kinematics=kinematics), atol=1e-6)


def test_sidecar_wins_over_the_flag(clip_factory, kinematics, tmp_path):
    clip = clip_factory(frame_count=41, fps=50.0)
    with_sidecar = _csv_with_sidecar(clip, tmp_path / "a" / "declared.csv", 50)
    save_clip(clip, tmp_path / "b" / "bare.csv", file_format=FileFormat.CSV)
    for csv_fps in (30.0, 100.0):
        declared, bare = load_motion_files([tmp_path / "a", tmp_path / "b"], csv_fps=csv_fps, kinematics=kinematics)
        assert declared.frame_count == 41  # 50 Hz, from the sidecar
        assert bare.frame_count == int(40 / csv_fps * 50) + 1  # the flag's rate (whole 50 Hz frames)
    assert load_clip(with_sidecar, csv_fps=30.0, kinematics=kinematics).frame_count == 41


def test_dataset_flag_and_sidecar(clip_factory, tmp_path):
    clip = clip_factory(frame_count=41, fps=50.0)
    _csv_with_sidecar(clip, tmp_path / "declared.csv", 25)
    save_clip(clip, tmp_path / "bare.csv", file_format=FileFormat.CSV)
    dataset = default_dataset(DatasetConfig(seed_count=0, real=False, motions=(tmp_path,), motions_csv_fps=100.0))
    lengths = {c.name: c.frame_count for c in dataset.clips}
    assert lengths == {"bare": 21, "declared": 81}  # 40 intervals at 100 Hz and at 25 Hz, at 50 Hz


@pytest.mark.parametrize(("sidecar", "message"), [
    ('{"fps": "fifty"}', r"fps is 'fifty', expected one frame rate in Hz"),
    ('{"fps": 0}', "fps is 0, expected a positive frame rate"),
    ('{"fps": -25}', "fps is -25, expected a positive frame rate"),
    ('{"fps": true}', "fps is True, expected one frame rate"),
    ('{"fps": null}', "fps is None, expected one frame rate"),
    ('{"fps": [50]}', None),
    ('{"fps": [[50], [50, 60]]}', r"fps is \[\[50\], \[50, 60\]\], expected one frame rate"),
    ('{"fps": 1e-6}', r"fps is 1e-06 Hz, outside the accepted \[1, 1000\] Hz"),
    ('{"rate": 60}', r"sidecar of x\.csv without an \"fps\" key"),
    ('{"fps": 60, "fsp": 1}', r"unknown keys \['fsp'\] in the sidecar of x\.csv"),
    ("[60]", r"sidecar of x\.csv without an \"fps\" key"),
    ("fps: 60", r"unreadable sidecar of x\.csv \(expected JSON"),
])
def test_bad_sidecar_names_it(clip, kinematics, tmp_path, sidecar, message):
    path = save_clip(clip, tmp_path / "x.csv", file_format=FileFormat.CSV)
    csv_sidecar_path(path).write_text(sidecar)
    if message is None:  # one frame rate in a list is still one frame rate
        assert load_clip(path, kinematics=kinematics).frame_count == clip.frame_count
        return
    with pytest.raises(MotionFileError, match=rf"^{re.escape(str(path))}\.json: {message}"):
        load_clip(path, kinematics=kinematics)


@pytest.mark.parametrize("csv_fps", [0.0, float("nan"), -30.0, 1e6])
def test_bad_flag_names_the_csv(clip, kinematics, tmp_path, csv_fps):
    path = save_clip(clip, tmp_path / "x.csv", file_format=FileFormat.CSV)
    with pytest.raises(MotionFileError, match=rf"^{re.escape(str(path))}: the CSV frame rate is"):
        load_clip(path, csv_fps=csv_fps, kinematics=kinematics)


def test_cut_inside_the_last_number_is_refused(clip, kinematics, tmp_path):
    """A file cut inside its last cell still has full rows; only the missing line break tells."""
    path = save_clip(clip, tmp_path / "x.csv", file_format=FileFormat.CSV)
    text = path.read_text()
    assert text.endswith("\n")
    path.write_text(text[:-3])
    with pytest.raises(MotionFileError, match=r"x\.csv: the last line has no line break: truncated file\?"):
        load_clip(path, csv_fps=50.0, kinematics=kinematics)
    for complete in (text[:-1] + "\r\n", text + "  \n\t", "\ufeff" + text):  # CRLF, trailing blanks, a BOM
        path.write_text(complete, newline="")
        assert load_clip(path, csv_fps=50.0, kinematics=kinematics).frame_count == clip.frame_count


def test_damaged_first_row_is_not_a_header(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "x.csv", file_format=FileFormat.CSV)
    lines = path.read_text().splitlines(keepends=True)
    cells = lines[0].split(",")
    cells[5] = "0.3x"
    path.write_text(",".join(cells) + "".join(lines[1:]))
    with pytest.raises(MotionFileError, match=r"x\.csv: line 1 is not numeric \(cell 6: '0\.3x'\)"):
        load_clip(path, csv_fps=50.0, kinematics=kinematics)
    cells[5] = "1_000"  # float() takes it; no CSV writer writes it
    path.write_text(",".join(cells) + "".join(lines[1:]))
    with pytest.raises(MotionFileError, match="line 1 is not numeric"):
        load_clip(path, csv_fps=50.0, kinematics=kinematics)


def test_huge_coordinates_in_csv(clip, kinematics, tmp_path):
    table = np.concatenate([clip.root_pos_w + [1e9, 0.0, 0.0], clip.root_quat_w, clip.joint_pos], axis=1)
    np.savetxt(tmp_path / "far.csv", table, delimiter=",")
    with pytest.raises(MotionFileError, match=r"far\.csv: root x is 1e\+09 m at frame 0, beyond the horizontal bound"):
        load_clip(tmp_path / "far.csv", csv_fps=50.0, kinematics=kinematics)
