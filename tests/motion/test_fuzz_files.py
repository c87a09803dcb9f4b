"""Fuzzing the readers: random corruptions of a valid npz and a valid CSV (seeded, reproducible).

Every corrupted file must give a ``ValueError`` (the readers raise :class:`MotionFileError`) whose message names the
file, or a clip equal to what the file holds: the original clip when the corruption changes nothing the format
defines, the clip an independent NumPy/SciPy parse of the damaged content describes otherwise. No other exception,
no hang (an alarm stops a case after :data:`_CASE_TIMEOUT`), and no clip that differs from the file.
"""

from __future__ import annotations

import io
import json
import signal

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from unitracker.motion.clip import FRAME_FIELDS
from unitracker.motion.csv_io import csv_sidecar_path
from unitracker.motion.io import FileFormat, load_clip, save_clip

_CASE_COUNT = 220
"""Corruptions per format."""
_CASE_TIMEOUT = 10
"""[s] after which one case counts as a hang."""
_SEED = 20261222
_MUST_FAIL = None
"""Expectation of a corruption that no valid clip can survive."""


class _Hang(BaseException):
    """Raised by the alarm; a ``BaseException`` so that no reader's ``except Exception`` swallows it."""


def _on_alarm(signum, frame):
    raise _Hang()


def _outcome(path, kinematics):
    """The clip read from ``path``, or the exception reading it raised."""
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.alarm(_CASE_TIMEOUT)
    try:
        return load_clip(path, kinematics=kinematics)
    except _Hang:
        return _Hang(f"no answer within {_CASE_TIMEOUT} s")
    except Exception as e:  # noqa: BLE001  (the test reports any type)
        return e
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _judge(label, path, outcome, expected, compare) -> str | None:
    """``None`` when the outcome is acceptable, else what is wrong."""
    if isinstance(outcome, BaseException):
        if not isinstance(outcome, ValueError):
            return f"{label}: {type(outcome).__name__}: {outcome}"
        if path.name not in str(outcome):
            return f"{label}: error without the file name: {outcome}"
        return None
    if expected is _MUST_FAIL:
        return f"{label}: accepted as a clip of {outcome.frame_count} frames"
    problem = compare(outcome, expected)
    return f"{label}: a clip that differs from the file: {problem}" if problem else None


# --- npz -------------------------------------------------------------------------------------------------------------

def _npz_bytes(arrays: dict) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _flip_bytes(rng, data: bytes) -> bytes:
    data = bytearray(data)
    for at in rng.integers(0, len(data), size=int(rng.integers(1, 5))):
        data[at] ^= int(rng.integers(1, 256))
    return bytes(data)


_NPZ_DTYPES = (np.float32, np.float16, np.int32, np.int8, np.uint8, np.bool_, np.complex128, np.str_)
_BAD_FPS = (0, -50.0, np.nan, np.inf, -np.inf, "fifty", [], [50.0, 60.0], 1e-9, 1e9, 25.0, 60.0, 100.0, True)
_SAME_FPS = (50, 50.0, [50.0], np.float32(50.0))


def _npz_case(rng, arrays: dict, original):
    """``(label, bytes, expected clip or _MUST_FAIL, tolerance)`` of one random corruption."""
    kind = rng.choice(["truncate", "flip", "dtype", "shape", "nonfinite", "huge", "shift", "fps"])
    key = str(rng.choice(FRAME_FIELDS))
    data = _npz_bytes(arrays)
    if kind == "truncate":
        return f"truncate to {(n := int(rng.integers(0, len(data))))} bytes", data[:n], _MUST_FAIL, 0.0
    if kind == "flip":  # the zip CRC covers every member's bytes: the content is the original or unreadable
        return "byte flips", _flip_bytes(rng, data), original, 0.0
    if kind == "dtype":
        dtype = _NPZ_DTYPES[int(rng.integers(len(_NPZ_DTYPES)))]
        changed = {**arrays, key: arrays[key].astype(dtype)}
        tolerance = {np.float32: 1e-5, np.float16: 5e-3}.get(dtype, 0.0)
        return f"{key} as {np.dtype(dtype)}", _npz_bytes(changed), original, tolerance
    if kind == "shape":
        value = arrays[key]
        shapes = {"one frame less": value[:-1], "last column dropped": value[..., :-1],
                  "an axis added": value[..., None], "frames and next axis swapped": np.swapaxes(value, 0, 1),
                  "flattened": value.reshape(-1)}
        change = str(rng.choice(list(shapes)))
        return f"{key}: {change}", _npz_bytes({**arrays, key: shapes[change]}), _MUST_FAIL, 0.0
    if kind in ("nonfinite", "huge"):
        value = arrays[key].copy()
        flat = value.reshape(-1)
        at = int(rng.integers(flat.size))
        flat[at] = (rng.choice([np.nan, np.inf, -np.inf]) if kind == "nonfinite"
                    else rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(6.0, 300.0))
        return f"{key}[{at}] = {flat[at]:.3g}", _npz_bytes({**arrays, key: value}), _MUST_FAIL, 0.0
    if kind == "shift":  # the whole clip moved along x: far ones refused, near ones moved exactly
        far = bool(rng.integers(2))
        offset = rng.choice([-1.0, 1.0]) * (10.0 ** rng.uniform(4.1, 12.0) if far else rng.uniform(0.0, 100.0))
        moved = {**arrays, "body_pos_w": arrays["body_pos_w"] + [offset, 0.0, 0.0]}
        expected = _MUST_FAIL if far else _shifted(original, offset)
        return f"shifted by {offset:.4g} m in x", _npz_bytes(moved), expected, 1e-9 * max(1.0, abs(offset))
    same = bool(rng.integers(2))
    choices = _SAME_FPS if same else _BAD_FPS
    fps = choices[int(rng.integers(len(choices)))]
    return f"fps = {fps!r}", _npz_bytes({**arrays, "fps": np.asarray(fps)}), original if same else _MUST_FAIL, 0.0


def _shifted(clip, offset):
    import dataclasses

    return dataclasses.replace(clip, body_pos_w=clip.body_pos_w + [offset, 0.0, 0.0])


def _compare_clips(tolerance):
    def compare(clip, expected):
        if clip.frame_count != expected.frame_count or clip.fps != expected.fps:
            return f"{clip.frame_count} frames at {clip.fps} Hz, expected {expected.frame_count} at {expected.fps}"
        for key in FRAME_FIELDS:
            a, b = getattr(clip, key), getattr(expected, key)
            scale = np.maximum(1.0, np.abs(b))
            if not np.all(np.abs(a - b) <= tolerance * scale + 1e-12):
                return f"{key} off by {np.max(np.abs(a - b)):.3g}"
        return None
    return compare


def test_fuzz_npz(clip, kinematics, tmp_path):
    path = save_clip(clip, tmp_path / "clip.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    original = load_clip(path, kinematics=kinematics)
    rng = np.random.default_rng(_SEED)
    problems, accepted = [], 0
    for case in range(_CASE_COUNT):
        label, data, expected, tolerance = _npz_case(rng, arrays, original)
        target = tmp_path / f"case{case:03d}.npz"
        target.write_bytes(data)
        outcome = _outcome(target, kinematics)
        accepted += not isinstance(outcome, BaseException)
        problem = _judge(f"case {case} ({label})", target, outcome, expected, _compare_clips(tolerance))
        if problem:
            problems.append(problem)
    assert not problems, f"{len(problems)} of {_CASE_COUNT} corruptions mishandled:\n" + "\n".join(problems[:20])
    assert 0 < accepted < _CASE_COUNT  # both outcomes were exercised


def test_npz_fuzz_cases_are_reproducible(clip):
    arrays = {k: np.asarray(getattr(clip, k)) for k in FRAME_FIELDS} | {"fps": np.array([50.0])}
    first = [_npz_case(np.random.default_rng(_SEED), arrays, clip)[0] for _ in range(3)]
    assert first == [_npz_case(np.random.default_rng(_SEED), arrays, clip)[0] for _ in range(3)]


# --- CSV -------------------------------------------------------------------------------------------------------------

def _oracle_table(text: str) -> np.ndarray | None:
    """The frames [T, 36] an independent parser (NumPy's) reads from the text, ``None`` when it cannot."""
    try:
        table = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2)
    except ValueError:
        return None
    return table if table.shape[1:] == (36,) else None


def _oracle_resample(table: np.ndarray, fps: float) -> np.ndarray:
    """``table`` at 50 Hz: positions and joints by ``np.interp``, the root rotation by SciPy's slerp."""
    times = np.arange(table.shape[0]) / fps
    out_times = np.arange(int(np.floor(times[-1] * 50.0 + 1e-6)) + 1) / 50.0
    out = np.stack([np.interp(out_times, times, table[:, c]) for c in range(table.shape[1])], axis=1)
    out[:, 3:7] = Slerp(times, Rotation.from_quat(table[:, 3:7]))(np.minimum(out_times, times[-1])).as_quat()
    return out


def _compare_csv(clip, expected_table) -> str | None:
    if clip.frame_count != expected_table.shape[0]:
        return f"{clip.frame_count} frames, the file has {expected_table.shape[0]} at 50 Hz"
    if not np.allclose(clip.root_pos_w, expected_table[:, :3], atol=1e-7, rtol=1e-9):
        return f"root position off by {np.max(np.abs(clip.root_pos_w - expected_table[:, :3])):.3g} m"
    if not np.allclose(clip.joint_pos, expected_table[:, 7:], atol=1e-7):
        return f"joints off by {np.max(np.abs(clip.joint_pos - expected_table[:, 7:])):.3g} rad"
    quat = expected_table[:, 3:7] / np.linalg.norm(expected_table[:, 3:7], axis=1, keepdims=True)
    if not np.all(np.abs(np.sum(clip.root_quat_w * quat, axis=1)) > 1.0 - 1e-9):
        return "root rotation differs"
    return None


def _csv_case(rng, text: str):
    """``(label, text, sidecar text or None, expected table at 50 Hz or _MUST_FAIL)`` of one random corruption."""
    kind = rng.choice(["truncate", "flip", "nonfinite", "huge", "shift", "shape", "format", "fps"])
    lines = text.splitlines(keepends=True)
    rows = [line.rstrip("\n").split(",") for line in lines]
    declared = json.dumps({"fps": 50})

    def faithful(new_text: str):
        table = _oracle_table(new_text)
        return _MUST_FAIL if table is None else table

    if kind == "truncate":  # anywhere, or (half of the cases) at the end of a line: a shorter, valid file
        ends = [i + 1 for i, c in enumerate(text) if c == "\n"]
        n = int(rng.choice(ends[:-1])) if rng.integers(2) else int(rng.integers(0, len(text)))
        cut = text[:n]
        at_line_end = cut.endswith("\n") and cut.count("\n") >= 10
        return f"truncate to {n} chars", cut, declared, faithful(cut) if at_line_end else _MUST_FAIL
    if kind == "flip":
        data = bytearray(text.encode())
        for at in rng.integers(0, len(data), size=int(rng.integers(1, 5))):
            data[at] ^= int(rng.integers(1, 128))  # stays ASCII: the text decodes, its numbers may not parse
        new_text = data.decode()
        return "byte flips", new_text, declared, faithful(new_text) if new_text.endswith("\n") else _MUST_FAIL
    if kind in ("nonfinite", "huge", "shift"):
        row, cell = int(rng.integers(len(rows))), int(rng.integers(36))
        if kind == "nonfinite":
            rows[row][cell] = str(rng.choice(["nan", "inf", "-inf", "NaN"]))
        elif kind == "huge":
            rows[row][cell] = f"{rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(6.0, 300.0):.6e}"
        else:
            far = bool(rng.integers(2))
            offset = rng.choice([-1.0, 1.0]) * (10.0 ** rng.uniform(4.1, 12.0) if far else rng.uniform(0.0, 100.0))
            for r in rows:
                r[0] = f"{float(r[0]) + offset:.17g}"
        new_text = "".join(",".join(r) + "\n" for r in rows)
        far_shift = kind == "shift" and far
        expected = faithful(new_text) if kind == "shift" and not far_shift else _MUST_FAIL
        return f"{kind} at row {row} cell {cell}", new_text, declared, expected
    if kind == "shape":
        change = str(rng.choice(["drop a column", "add a column", "drop a cell of one row", "join two rows"]))
        row = int(rng.integers(len(rows) - 1))
        if change == "drop a column":
            rows = [r[:-1] for r in rows]
        elif change == "add a column":
            rows = [r + ["0.0"] for r in rows]
        elif change == "drop a cell of one row":
            rows[row] = rows[row][:-1]
        else:
            rows[row:row + 2] = [rows[row] + rows[row + 1]]
        return change, "".join(",".join(r) + "\n" for r in rows), declared, _MUST_FAIL
    if kind == "format":  # the same frames written another way: fewer digits, exponents, padding, CRLF
        style = str(rng.choice(["%.3g", "%.6e", " %.9g", "crlf"]))
        table = _oracle_table(text)
        if style == "crlf":
            new_text = text.replace("\n", "\r\n")
        else:
            new_text = "".join(",".join(style % v for v in row) + "\n" for row in table)
        return f"written as {style}", new_text, declared, faithful(new_text)
    fps = rng.choice(np.array([0, -1, "NaN", '"fifty"', "true", "null", "[]", "[50, 60]", "{}", "1e-9", "1e9",
                               25, 30, 60, 100, None], dtype=object))
    sidecar = None if fps is None else f'{{"fps": {fps}}}'
    rate = 30.0 if fps is None else float(fps) if str(fps).lstrip("-").isdigit() else None
    expected = _oracle_resample(_oracle_table(text), rate) if rate is not None and rate > 0 else _MUST_FAIL
    return f"sidecar {sidecar}", text, sidecar, expected


def test_fuzz_csv(clip, kinematics, tmp_path):
    text = save_clip(clip, tmp_path / "clip.csv", file_format=FileFormat.CSV).read_text()
    rng = np.random.default_rng(_SEED + 1)
    problems, accepted = [], 0
    for case in range(_CASE_COUNT):
        label, new_text, sidecar, expected = _csv_case(rng, text)
        target = tmp_path / f"case{case:03d}.csv"
        target.write_text(new_text, newline="")
        if sidecar is not None:
            csv_sidecar_path(target).write_text(sidecar)
        outcome = _outcome(target, kinematics)
        accepted += not isinstance(outcome, BaseException)
        problem = _judge(f"case {case} ({label})", target, outcome, expected, _compare_csv)
        if problem:
            problems.append(problem)
    assert not problems, f"{len(problems)} of {_CASE_COUNT} corruptions mishandled:\n" + "\n".join(problems[:20])
    assert 0 < accepted < _CASE_COUNT


@pytest.mark.parametrize("offset", [1e9, -1e9])
def test_clip_shifted_by_1e9_m_is_refused(clip, kinematics, tmp_path, offset):
    """The probe of issue #40: a clip shifted by 1e9 m in x used to pass and then collapse in float32."""
    path = save_clip(clip, tmp_path / "clip.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    np.savez(tmp_path / "far.npz", **{**arrays, "body_pos_w": arrays["body_pos_w"] + [offset, 0.0, 0.0]})
    outcome = _outcome(tmp_path / "far.npz", kinematics)
    assert isinstance(outcome, ValueError) and "far.npz: root x is" in str(outcome), outcome
    assert "beyond the horizontal bound of ±10000 m" in str(outcome)


def test_fuzz_pickle(clip, kinematics, tmp_path):
    """Truncated and bit-flipped pickles, plain and zlib-compressed: a clip or a ValueError naming the file. (A
    pickle has no checksum, so a flip inside a float is a different motion, not a detectable corruption; the zlib
    stream's Adler-32 catches every flip of the compressed file.)"""
    import pickle
    import zlib

    record = {"root_pos": clip.root_pos_w, "root_rot": clip.root_quat_w, "dof_pos": clip.joint_pos, "fps": 50}
    plain = pickle.dumps(record, protocol=4)
    rng = np.random.default_rng(_SEED + 2)
    problems, accepted = [], 0
    for case in range(100):
        compressed = bool(rng.integers(2))
        data = zlib.compress(plain) if compressed else plain
        data = data[:int(rng.integers(len(data)))] if rng.integers(2) else _flip_bytes(rng, data)
        target = tmp_path / f"case{case:03d}.pkl"
        target.write_bytes(data)
        outcome = _outcome(target, kinematics)
        accepted += not isinstance(outcome, BaseException)
        if compressed and not isinstance(outcome, BaseException):
            problems.append(f"case {case}: a damaged zlib stream was read")
        problem = _judge(f"case {case}", target, outcome, None, None) if isinstance(outcome, BaseException) else None
        if problem:
            problems.append(problem)
    assert not problems, "\n".join(problems[:20])
    assert 0 < accepted < 100
