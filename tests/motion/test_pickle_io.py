"""PHC/GMT-style pickles: round trips (plain pickle, joblib's layout, compressed), 23-DoF files, refusals."""

from __future__ import annotations

import io
import pickle
import re
import sys
import types
import zlib

import numpy as np
import pytest

from unitracker import robot
from unitracker.motion.fk import clip_from_joints
from unitracker.motion.io import (
    FileFormat,
    detect_format,
    load_clip,
    load_motion_file,
    load_motion_files,
    resample_clip,
)
from unitracker.motion.pickle_io import load_pickle
from unitracker.motion.validate import MotionFileError

_WRISTS = robot.index_of(robot.JOINT_NAMES, robot.LOCKED_JOINT_NAMES)
_ACTUATED = robot.actuated_indices()


def _record(clip, *, joint_index=None, fps=None) -> dict:
    """A clip as GMT stores it: root_pos, root_rot (x, y, z, w), dof_pos, fps, plus a key the reader ignores."""
    joints = clip.joint_pos if joint_index is None else clip.joint_pos[:, joint_index]
    return {"root_pos": clip.root_pos_w.copy(), "root_rot": clip.root_quat_w.copy(), "dof_pos": joints.copy(),
            "fps": clip.fps if fps is None else fps, "link_body_list": ["pelvis", "torso_link"]}


def _assert_same(a, b, atol):
    for key in ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), atol=atol, err_msg=key)


def _without_wrists(clip, kinematics, fps):
    """The clip with the wrists at 0, relabelled to ``fps`` (bodies by FK)."""
    joint_pos = clip.joint_pos.copy()
    joint_pos[:, _WRISTS] = 0.0
    return clip_from_joints(clip.name, fps, clip.root_pos_w, clip.root_quat_w, joint_pos, source=clip.source,
                            licence=clip.licence, kinematics=kinematics)


def test_single_clip_round_trip(procedural, kinematics, tmp_path):
    clip = procedural("arms", 0)
    path = tmp_path / "gmt_arms.pkl"
    path.write_bytes(pickle.dumps(_record(clip), protocol=pickle.HIGHEST_PROTOCOL))
    assert detect_format(path) is FileFormat.PICKLE
    loaded = load_clip(path, licence="CC0", kinematics=kinematics)
    assert (loaded.name, loaded.source, loaded.licence, loaded.fps) == ("gmt_arms", str(path), "CC0", 50.0)
    _assert_same(loaded, clip, atol=1e-12)


def test_dict_of_23_dof_clips_at_30_hz(procedural, kinematics, tmp_path):
    """PHC's layout: a dict of clips, 23 joints without the wrists, 30 Hz: resampled to 50 Hz, wrists at 0."""
    slow = {key: _without_wrists(procedural(family, 1), kinematics, 30.0) for key, family in
            (("walk_01", "march"), ("turn_02", "turn"))}
    path = tmp_path / "phc_set.pickle"
    path.write_bytes(pickle.dumps({key: _record(c, joint_index=_ACTUATED) for key, c in slow.items()}, protocol=2))
    clips = load_motion_file(path, kinematics=kinematics)
    assert [c.name for c in clips] == ["phc_set/walk_01", "phc_set/turn_02"]
    assert [c.source for c in clips] == [f"{path}:walk_01", f"{path}:turn_02"]
    for loaded, original in zip(clips, slow.values()):
        assert loaded.fps == 50.0
        np.testing.assert_array_equal(loaded.joint_pos[:, _WRISTS], 0.0)
        _assert_same(loaded, resample_clip(original, 50.0, kinematics=kinematics), atol=1e-9)
    with pytest.raises(MotionFileError, match=r"phc_set\.pickle: holds 2 clips, expected one"):
        load_clip(path, kinematics=kinematics)
    assert [c.name for c in load_motion_files([tmp_path], kinematics=kinematics)] == [c.name for c in clips]


class _JoblibStylePickler(pickle._Pickler):
    """Writes arrays as joblib does: a ``joblib.numpy_pickle.NumpyArrayWrapper`` header, then (after one padding
    length byte and that much padding, for 16-byte alignment) the raw bytes of the array, in C order."""

    def __init__(self, file, wrapper_class):
        super().__init__(file, protocol=2)
        self._out, self._wrapper_class = file, wrapper_class

    def save(self, obj, save_persistent_id=True):
        if not isinstance(obj, np.ndarray) or obj.dtype.hasobject:
            return super().save(obj, save_persistent_id)
        header = self._wrapper_class()
        header.__dict__.update(subclass=np.ndarray, shape=obj.shape, order="C", dtype=obj.dtype, allow_mmap=False,
                               numpy_array_alignment_bytes=16)
        super().save(header)
        padding = 16 - (self._out.tell() + 1) % 16
        self._out.write(bytes([padding]) + b"\xff" * padding + np.ascontiguousarray(obj).tobytes())


def _joblib_style_bytes(obj, monkeypatch) -> bytes:
    module = types.ModuleType("joblib.numpy_pickle")
    wrapper = type("NumpyArrayWrapper", (), {"__module__": "joblib.numpy_pickle"})
    module.NumpyArrayWrapper = wrapper
    monkeypatch.setitem(sys.modules, "joblib", types.ModuleType("joblib"))
    monkeypatch.setitem(sys.modules, "joblib.numpy_pickle", module)
    buffer = io.BytesIO()
    _JoblibStylePickler(buffer, wrapper).dump(obj)
    return buffer.getvalue()


def test_joblib_layout_and_compression(procedural, kinematics, tmp_path, monkeypatch):
    clip = procedural("torso", 0)
    data = _joblib_style_bytes({"torso": _record(clip)}, monkeypatch)
    assert b"NumpyArrayWrapper" in data
    np.testing.assert_array_equal(load_pickle(data, origin="t.pkl")["torso"]["dof_pos"], clip.joint_pos)
    # joblib.dump(..., compress=3) is a zlib stream of the same bytes, told apart by the file name.
    (tmp_path / "torso.pkl").write_bytes(zlib.compress(data, 3))
    loaded = load_motion_file(tmp_path / "torso.pkl", kinematics=kinematics)
    assert [c.name for c in loaded] == ["torso/torso"]
    _assert_same(loaded[0], clip, atol=1e-12)
    (tmp_path / "cut.pkl").write_bytes(zlib.compress(data, 3)[:-20])
    with pytest.raises(MotionFileError, match=r"cut\.pkl: zlib-compressed pickle ends early"):
        load_motion_file(tmp_path / "cut.pkl", kinematics=kinematics)
    (tmp_path / "cut_raw.pkl").write_bytes(data[: len(data) // 2])
    with pytest.raises(MotionFileError, match=r"cut_raw\.pkl: unreadable pickle"):
        load_motion_file(tmp_path / "cut_raw.pkl", kinematics=kinematics)


def test_real_joblib_file(procedural, kinematics, tmp_path):
    joblib = pytest.importorskip("joblib")
    clip = procedural("torso", 0)
    joblib.dump({"a": _record(clip)}, tmp_path / "j.pkl", compress=3)
    _assert_same(load_motion_file(tmp_path / "j.pkl", kinematics=kinematics)[0], clip, atol=1e-12)


class _Code:
    """Unpickles by calling a function, as a torch tensor or a hostile file does: the reader must not call it."""

    def __reduce__(self):
        return (print, ("code ran",))


def _bad_records(clip):
    good = _record(clip)
    frames = clip.frame_count
    nan_pos = good["root_pos"].copy()
    nan_pos[7, 1] = np.nan
    return {
        "wrong_dof_count": ({**good, "dof_pos": good["dof_pos"][:, :27]},
                            rf"dof_pos has shape \({frames}, 27\), expected \[frames, 29 or 23\]"),
        "missing_key": ({k: v for k, v in good.items() if k != "root_rot"}, r"clip without 'root_rot'"),
        "nan_root": ({**good, "root_pos": nan_pos}, "root position holds NaN or inf, first at frame 7"),
        "fps_text": ({**good, "fps": "fifty"}, r"fps is 'fifty', expected one frame rate in Hz"),
        "fps_zero": ({**good, "fps": 0}, "fps is 0, expected a positive frame rate"),
        "fps_negative": ({**good, "fps": -30.0}, "fps is -30, expected a positive frame rate"),
        "fps_list": ({**good, "fps": [30, 60]}, r"fps is \[30, 60\], expected one frame rate"),
        "fps_huge": ({**good, "fps": 1e9}, r"fps is 1e\+09 Hz, outside the accepted \[1, 1000\] Hz"),
        "lengths": ({**good, "root_pos": good["root_pos"][:-1]}, "fields of different lengths"),
        "not_unit": ({**good, "root_rot": 2.0 * good["root_rot"]}, "root quaternion has norm 2.000000 at frame 0"),
        "text_dof": ({**good, "dof_pos": good["dof_pos"].astype(str)}, "dof_pos has dtype <U.*expected real numbers"),
        "shifted": ({**good, "root_pos": good["root_pos"] + [1e9, 0.0, 0.0]}, r"root x is 1e\+09 m at frame 0, beyond"),
        "other_class": ({**good, "extra": _Code()}, r"the pickle names builtins\.print; only numpy arrays"),
        "list": ([good], "the pickle holds a list, expected a dict"),
        "empty": ({}, "the pickle holds an empty dict"),
        "neither": ({"a": good, "b": 3}, r"the pickle.s dict has keys \[.a., .b.\]: neither a clip"),
    }


_BAD_CASES = ("wrong_dof_count", "missing_key", "nan_root", "fps_text", "fps_zero", "fps_negative", "fps_list",
              "fps_huge", "lengths", "not_unit", "text_dof", "shifted", "other_class", "list", "empty", "neither")


@pytest.mark.parametrize("case", _BAD_CASES)
def test_bad_pickles_refused_naming_the_file(procedural, kinematics, tmp_path, capsys, case):
    obj, message = _bad_records(procedural("arms", 0))[case]
    path = tmp_path / f"{case}.pkl"
    path.write_bytes(pickle.dumps(obj))
    with pytest.raises(MotionFileError, match=rf"^{re.escape(str(path))}: {message}"):
        load_motion_file(path, kinematics=kinematics)
    assert "code ran" not in capsys.readouterr().out


def test_error_in_a_dict_of_clips_names_the_key(procedural, kinematics, tmp_path):
    good = _record(procedural("arms", 0))
    path = tmp_path / "set.pkl"
    path.write_bytes(pickle.dumps({"ok": good, "bad": {**good, "fps": "fifty"}}))
    with pytest.raises(MotionFileError, match=rf"^{re.escape(str(path))}:bad: fps is 'fifty'"):
        load_motion_file(path, kinematics=kinematics)


class _Bomb:
    """Unpickles as ``bytearray(10**11)``: 100 GB of zeros, allowed names put to a hostile use."""

    def __reduce__(self):
        return (bytearray, (10**11,))


class _ArrayBomb:
    """Unpickles as ``numpy.ndarray((10**10,), object)``: 80 GB of references, filled in."""

    def __reduce__(self):
        return (np.ndarray, ((10**10,), np.dtype(object)))


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_every_protocol_and_its_containers(protocol):
    obj = {"a": np.arange(6.0).reshape(2, 3), "o": np.array(["x", 1], dtype=object), "s": {1, 2},
           "f": frozenset({3}), "b": bytearray(b"xy"), "y": b"\x00\xff", "n": np.float32(3.0), "t": (1, "z")}
    loaded = load_pickle(pickle.dumps(obj, protocol=protocol), origin="x.pkl")
    np.testing.assert_array_equal(loaded["a"], obj["a"])
    assert list(loaded["o"]) == ["x", 1] and loaded["n"] == np.float32(3.0) and loaded["n"].dtype == np.float32
    assert {k: loaded[k] for k in "sfbyt"} == {k: obj[k] for k in "sfbyt"}
    with pytest.raises(MotionFileError, match=r"bomb\.pkl: unreadable pickle .*bytearray of a int"):
        load_pickle(pickle.dumps(_Bomb(), protocol=protocol), origin="bomb.pkl")
    with pytest.raises(MotionFileError, match=r"bomb\.pkl: unreadable pickle .*numpy\.ndarray called directly"):
        load_pickle(pickle.dumps(_ArrayBomb(), protocol=protocol), origin="bomb.pkl")
