"""Motion file formats: read any supported file into a validated 50 Hz :class:`MotionClip`, write clips atomically.

Formats (detected from the content; only a compressed pickle is told by its ``.pkl`` / ``.pickle`` name):

* ``unitracker`` npz: the mjlab/BeyondMimic keys ``fps``, ``joint_pos [T, 29]``, ``joint_vel [T, 29]``,
  ``body_pos_w [T, 30, 3]``, ``body_quat_w [T, 30, 4]`` (**w, x, y, z** in the file), ``body_lin_vel_w``,
  ``body_ang_vel_w`` (link origin, world frame), plus ``joint_names``, ``body_names``, ``name``, ``source`` and
  ``licence``. mjlab's ``MotionLoader`` reads these files unchanged.
* ``mjlab`` npz: the same arrays without names. Such a file is accepted only after the FK replay of
  :func:`unitracker.motion.validate.validate` reproduces its stored bodies.
* ``holosoma`` npz: ``joint_pos [T, 36]`` is the full MuJoCo qpos (root xyz, root quat w, x, y, z, 29 joints),
  with ``joint_names`` and 51 ``body_names`` of holosoma's own G1 model. Bodies are recomputed by FK on our model
  and velocities from the poses, because the stored velocities are corrupted (COM linear velocity, local/world
  mix-up of the angular one).
* ``csv`` (:mod:`unitracker.motion.csv_io`): Unitree/LAFAN1-retarget style, one frame per row: root xyz [m], root
  quat **x, y, z, w**, 29 joints [rad]. Its frame rate comes from its sidecar ``<file>.csv.json`` (``{"fps": 60}``)
  when it has one, else from the ``csv_fps`` argument (``DatasetConfig.motions_csv_fps``), 30 Hz by default: the
  sidecar wins.
* ``pickle`` (:mod:`unitracker.motion.pickle_io`): PHC/GMT style, plain ``pickle`` or ``joblib``, one clip or a
  dict of them (``root_pos``, ``root_rot`` x, y, z, w, ``dof_pos`` with 23 or 29 joints, ``fps``), read without
  running any code from the file.

This is the only place where file quaternion order (w, x, y, z) is converted to unitracker's (x, y, z, w). Every
reader resamples to 50 Hz (lerp of positions and joints, slerp of the root rotation, bodies by FK).
"""

from __future__ import annotations

import dataclasses
import io
import zipfile
from enum import Enum
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.fileio import write_atomic
from unitracker.motion.clip import FRAME_FIELDS, MotionClip, quat_continuous
from unitracker.motion.validate import (
    MotionFileError,
    ValidationConfig,
    check_root_range,
    default_kinematics,
    file_fps,
    validate,
)

__all__ = [
    "CLIP_FPS",
    "CSV_DEFAULT_FPS",
    "MOTION_FILE_SUFFIXES",
    "FileFormat",
    "clip_from_coordinates",
    "detect_format",
    "load_clip",
    "load_motion_file",
    "load_motion_files",
    "read_clip",
    "read_clips",
    "resample_clip",
    "resample_coordinates",
    "save_clip",
    "write_atomic",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
]

CLIP_FPS = 50.0
"""The frame rate of every clip inside unitracker [Hz]: one frame per control step."""

CSV_DEFAULT_FPS = 30.0
"""Frame rate [Hz] assumed for CSV files without a sidecar (LAFAN1 retargets are 30 Hz)."""

_HOLOSOMA_FK_TOLERANCE = 0.03
"""Distance [m] within which holosoma's stored bodies must match our FK. Its G1 model's link offsets differ from
ours by up to 1 cm (torso), so the exact 1 cm check would reject good files; 3 cm still catches a wrong layout."""



class FileFormat(Enum):
    """Supported motion file formats."""

    UNITRACKER = "unitracker"
    MJLAB = "mjlab"
    HOLOSOMA = "holosoma"
    CSV = "csv"
    PICKLE = "pickle"


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) -> (x, y, z, w), last axis."""
    return np.asarray(q)[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) -> (w, x, y, z), last axis."""
    return np.asarray(q)[..., [3, 0, 1, 2]]


def _slerp(q0: np.ndarray, q1: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Shortest-arc slerp of (x, y, z, w) quaternions, shape [N, 4], ``alpha`` shape [N]."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-8
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - alpha, np.sin((1.0 - alpha) * theta) / safe)
    w1 = np.where(near, alpha, np.sin(alpha * theta) / safe)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def resample_coordinates(
    fps_in: float, root_pos: np.ndarray, root_quat_xyzw: np.ndarray, joint_pos: np.ndarray,
    fps_out: float = CLIP_FPS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample generalised coordinates to another frame rate.

    Output frames are at ``k / fps_out`` for every ``k`` with ``k / fps_out`` within the input's duration, so the
    last input frame is kept whenever the duration is a multiple of the output period (91 frames at 30 Hz ->
    151 at 50 Hz; 70 -> 116). Positions and joints are lerped, the root rotation slerped.

    Args:
        fps_in: Input rate [Hz].
        root_pos: Pelvis positions [m], shape [T, 3], world frame.
        root_quat_xyzw: Pelvis orientations (x, y, z, w), shape [T, 4], world frame.
        joint_pos: Joint positions [rad], shape [T, J].
        fps_out: Output rate [Hz].

    Returns:
        ``(root_pos [T', 3], root_quat_xyzw [T', 4], joint_pos [T', J])``.
    """
    frame_count = root_pos.shape[0]
    duration = (frame_count - 1) / fps_in
    out_count = int(np.floor(duration * fps_out + 1e-6)) + 1
    position = np.arange(out_count) / fps_out * fps_in  # fractional input frame of each output frame
    i0 = np.clip(np.floor(position + 1e-9).astype(int), 0, frame_count - 1)
    i1 = np.minimum(i0 + 1, frame_count - 1)
    alpha = np.clip(position - i0, 0.0, 1.0)
    lerp = lambda a: a[i0] + alpha.reshape(-1, *([1] * (a.ndim - 1))) * (a[i1] - a[i0])  # noqa: E731
    quat = quat_continuous(np.asarray(root_quat_xyzw, dtype=np.float64))
    return lerp(np.asarray(root_pos, np.float64)), _slerp(quat[i0], quat[i1], alpha), lerp(
        np.asarray(joint_pos, np.float64))


def resample_clip(clip: MotionClip, fps: float = CLIP_FPS, *, kinematics=None) -> MotionClip:
    """The clip at another frame rate: root and joints resampled, bodies by FK, velocities from the poses."""
    from unitracker.motion.fk import clip_from_joints

    if abs(clip.fps - fps) < 1e-9:
        return clip
    root_pos, root_quat, joint_pos = resample_coordinates(clip.fps, clip.root_pos_w, clip.root_quat_w,
                                                          clip.joint_pos, fps)
    return clip_from_joints(clip.name, fps, root_pos, root_quat, joint_pos, source=clip.source,
                            licence=clip.licence, kinematics=kinematics or default_kinematics())


def _text(value, default: str) -> str:
    if value is None:
        return default
    return str(np.asarray(value).reshape(-1)[0]) if np.asarray(value).size else default


def _names(value) -> tuple[str, ...]:
    return tuple(str(n) for n in np.asarray(value).reshape(-1))


def _read_npz(data: bytes, origin: str) -> dict[str, np.ndarray]:
    # Any exception of the zip and npy parsers on these bytes means a damaged file, whatever its type. The CRC check
    # comes first: numpy stops reading a member where its (possibly damaged) header says, before zipfile would.
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            damaged = archive.testzip()
        if damaged is not None:
            raise MotionFileError(f"{origin}: unreadable npz: member {damaged!r} fails its CRC check (corrupt file)")
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except MotionFileError:
        raise
    except Exception as e:  # noqa: BLE001
        raise MotionFileError(f"{origin}: unreadable npz (truncated or corrupt?): {type(e).__name__}: {e}") from e


def _npz_format(arrays: dict[str, np.ndarray], origin: str) -> FileFormat:
    missing = [k for k in ("fps", "joint_pos") if k not in arrays]
    if missing:
        raise MotionFileError(f"{origin}: not a motion npz, missing keys {missing} (has {sorted(arrays)})")
    width = np.shape(arrays["joint_pos"])[-1] if np.ndim(arrays["joint_pos"]) == 2 else None
    if "joint_names" in arrays and width == len(np.asarray(arrays["joint_names"]).reshape(-1)) + 7:
        return FileFormat.HOLOSOMA
    if "joint_names" in arrays or "body_names" in arrays:
        return FileFormat.UNITRACKER
    return FileFormat.MJLAB


def detect_format(path: str | Path) -> FileFormat:
    """The format of a motion file, from its content (and, for compressed pickles, its ``.pkl`` name)."""
    from unitracker.motion.pickle_io import is_pickle

    path = Path(path)
    data = _read_bytes(path)
    if data[:4] == b"PK\x03\x04":
        return _npz_format(_read_npz(data, str(path)), str(path))
    return FileFormat.PICKLE if is_pickle(data, str(path)) else FileFormat.CSV


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as e:
        raise MotionFileError(f"{path}: cannot read: {e}") from e


def _fps(arrays: dict[str, np.ndarray], origin: str) -> float:
    fps = np.asarray(arrays["fps"])
    if fps.dtype.kind in "iuf" and fps.size > 1 and np.all(fps == fps.reshape(-1)[0]):
        fps = fps.reshape(-1)[:1]  # one rate repeated per frame
    return file_fps(fps, origin=origin)


def _real_array(value, origin: str, key: str) -> np.ndarray:
    """``value`` as float64; refuses text, booleans, complex and object arrays, which ``np.asarray`` would parse,
    cast or truncate without a word."""
    array = np.asarray(value)
    if array.dtype.kind not in "iuf":
        raise MotionFileError(f"{origin}: {key} has dtype {array.dtype}, expected real numbers")
    return array.astype(np.float64)


def _clip_from_arrays(arrays, fmt: FileFormat, origin: str, name: str, **tags) -> MotionClip:
    missing = [k for k in FRAME_FIELDS if k not in arrays]
    if missing:
        raise MotionFileError(f"{origin}: {fmt.value} npz without keys {missing}")
    values = {k: _real_array(arrays[k], origin, k) for k in FRAME_FIELDS}
    if values["body_quat_w"].ndim != 3 or values["body_quat_w"].shape[-1] != 4:
        raise MotionFileError(f"{origin}: body_quat_w has shape {values['body_quat_w'].shape}, expected "
                              "[frame_count, body_count, 4] (w, x, y, z)")
    values["body_quat_w"] = wxyz_to_xyzw(values["body_quat_w"])
    names = {}
    if fmt is FileFormat.UNITRACKER:
        names = {"joint_names": _names(arrays["joint_names"]) if "joint_names" in arrays else robot.JOINT_NAMES,
                 "body_names": _names(arrays["body_names"]) if "body_names" in arrays else robot.BODY_NAMES}
    else:
        # No names: the axes are taken as unitracker's, and only the FK replay can confirm the body order.
        if np.ndim(values["joint_pos"]) == 2:
            names["joint_names"] = tuple(robot.JOINT_NAMES[:values["joint_pos"].shape[1]]) + tuple(
                f"joint_{i}" for i in range(len(robot.JOINT_NAMES), values["joint_pos"].shape[1]))
        if np.ndim(values["body_pos_w"]) == 3:
            names["body_names"] = tuple(robot.BODY_NAMES[:values["body_pos_w"].shape[1]]) + tuple(
                f"body_{i}" for i in range(len(robot.BODY_NAMES), values["body_pos_w"].shape[1]))
    return MotionClip(name=name, fps=_fps(arrays, origin), **values, **names, **tags)


def _check_length(frame_count: int, config: ValidationConfig, origin: str) -> None:
    """The minimum length applies to the file's own frames, before resampling (and FK needs two frames); the clip
    resampled to the control rate is validated again, so a short high-rate file can fail there."""
    if frame_count < max(2, config.min_frame_count):
        raise MotionFileError(f"{origin}: {frame_count} frames, shorter than the minimum of "
                              f"{max(2, config.min_frame_count)}")


def _holosoma_clip(arrays, origin: str, name: str, kinematics, config: ValidationConfig, **tags) -> MotionClip:
    from unitracker.motion.fk import clip_from_joints

    qpos = _real_array(arrays["joint_pos"], origin, "joint_pos")
    joint_names = _names(arrays["joint_names"])
    if qpos.ndim != 2 or qpos.shape[1] != 7 + len(joint_names):
        raise MotionFileError(f"{origin}: holosoma joint_pos has shape {qpos.shape}, expected [T, 7 + joints]")
    if not np.isfinite(qpos).all():
        raise MotionFileError(f"{origin}: joint_pos holds NaN or inf, first at frame "
                              f"{int(np.argmax(~np.isfinite(qpos).all(axis=1)))}")
    _check_length(qpos.shape[0], config, origin)
    fps = _fps(arrays, origin)
    root_quat = wxyz_to_xyzw(qpos[:, 3:7])
    norm = np.linalg.norm(root_quat, axis=-1)
    if np.any(np.abs(norm - 1.0) > config.quat_norm_tolerance):
        frame = int(np.argmax(np.abs(norm - 1.0) > config.quat_norm_tolerance))
        raise MotionFileError(f"{origin}: root quaternion has norm {norm[frame]:.6f} at frame {frame}")
    if joint_names != robot.JOINT_NAMES:
        unknown = [n for n in joint_names if n not in robot.JOINT_NAMES]
        if unknown or len(joint_names) != len(robot.JOINT_NAMES):
            raise MotionFileError(f"{origin}: joint names {unknown or joint_names} do not match the 29 G1 joints")
    joint_pos = qpos[:, 7:][:, [joint_names.index(n) for n in robot.JOINT_NAMES]]
    clip = clip_from_joints(name, fps, qpos[:, :3], root_quat / norm[:, None], joint_pos, kinematics=kinematics,
                            **tags)
    body_names = _names(arrays.get("body_names", []))
    missing = [n for n in robot.BODY_NAMES if n not in body_names]
    if missing:
        raise MotionFileError(f"{origin}: holosoma body_names lack the G1 bodies {missing[:5]}")
    if "body_pos_w" in arrays:
        stored = _real_array(arrays["body_pos_w"], origin, "body_pos_w")
        if stored.shape != (qpos.shape[0], len(body_names), 3):
            raise MotionFileError(f"{origin}: holosoma body_pos_w has shape {stored.shape}, expected "
                                  f"{(qpos.shape[0], len(body_names), 3)}")
        stored = stored[:, [body_names.index(n) for n in robot.BODY_NAMES]]
        error = np.linalg.norm(stored - clip.body_pos_w, axis=-1)
        if error.max() > _HOLOSOMA_FK_TOLERANCE:
            frame, body = np.unravel_index(int(np.argmax(error)), error.shape)
            raise MotionFileError(
                f"{origin}: stored position of body {robot.BODY_NAMES[body]!r} is {error[frame, body] * 100:.1f} cm "
                f"from FK of the stored qpos at frame {frame} (tolerance {_HOLOSOMA_FK_TOLERANCE * 100:g} cm)")
    return clip


def clip_from_coordinates(
    fps: float,
    root_pos: np.ndarray,
    root_quat_xyzw: np.ndarray,
    joint_pos: np.ndarray,
    *,
    origin: str,
    name: str,
    source: str,
    licence: str,
    kinematics=None,
    config: ValidationConfig = ValidationConfig(),
) -> MotionClip:
    """A validated 50 Hz clip from a file's generalised coordinates: checked, resampled, bodies by FK.

    Args:
        fps: The file's frame rate [Hz] (from :func:`unitracker.motion.validate.file_fps`).
        root_pos: Pelvis positions [m], shape [T, 3], world frame.
        root_quat_xyzw: Pelvis orientations (x, y, z, w), shape [T, 4], unit within the validation tolerance.
        joint_pos: Joint positions [rad], shape [T, 29], :data:`unitracker.robot.JOINT_NAMES` order.
        origin: The file, named in error messages.
        name: Clip name.
        source: Source tag.
        licence: Licence tag.
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).
        config: Validation bounds; its ``fps`` applies after resampling.

    Raises:
        MotionFileError: naming ``origin``: NaN or inf, root out of bounds, non-unit quaternion, too few frames.
    """
    from unitracker.motion.fk import clip_from_joints

    def fail(problem: str):
        raise MotionFileError(f"{origin}: {problem}")

    frame_count = np.shape(root_pos)[0] if np.ndim(root_pos) else 0
    for key, values, width in (("root position", root_pos, 3), ("root quaternion", root_quat_xyzw, 4),
                               ("joint angles", joint_pos, len(robot.JOINT_NAMES))):
        if np.shape(values) != (frame_count, width):
            fail(f"{key} has shape {np.shape(values)}, expected ({frame_count}, {width})")
    for key, values in (("root position", root_pos), ("root quaternion", root_quat_xyzw), ("joint angles", joint_pos)):
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            fail(f"{key} holds NaN or inf, first at frame {int(np.argmax(bad))}")
    # Before FK and resampling: huge values would overflow there rather than be named.
    check_root_range(root_pos, config, fail)
    with np.errstate(over="ignore"):  # a huge component is reported as a norm of inf
        norm = np.linalg.norm(root_quat_xyzw, axis=-1)
    if np.any(np.abs(norm - 1.0) > config.quat_norm_tolerance):
        frame = int(np.argmax(np.abs(norm - 1.0) > config.quat_norm_tolerance))
        fail(f"root quaternion has norm {norm[frame]:.6f} at frame {frame}")
    _check_length(root_pos.shape[0], config, origin)
    root_pos, root_quat, joint_pos = resample_coordinates(fps, root_pos, root_quat_xyzw / norm[:, None], joint_pos)
    if root_pos.shape[0] < max(2, config.min_frame_count):
        fail(f"{root_pos.shape[0]} frames at {CLIP_FPS:g} Hz after resampling from {fps:g} Hz, shorter than the "
             f"minimum of {max(2, config.min_frame_count)}")
    kinematics = kinematics or default_kinematics()
    clip = clip_from_joints(name, CLIP_FPS, root_pos, root_quat, joint_pos, source=source, licence=licence,
                            kinematics=kinematics)
    # Bodies come from our FK by construction; the replay would only repeat it.
    return validate(clip, path=origin, kinematics=kinematics, config=dataclasses.replace(config, check_fk=False))


def read_clips(
    data: bytes,
    *,
    origin: str,
    name: str | None = None,
    source: str | None = None,
    licence: str | None = None,
    csv_fps: float = CSV_DEFAULT_FPS,
    kinematics=None,
    config: ValidationConfig = ValidationConfig(),
) -> list[MotionClip]:
    """Read a motion file's bytes into validated clips at 50 Hz: one, or those of a multi-clip pickle.

    Args:
        data: The file's content.
        origin: Where the bytes come from (a path, a wheel member), named in error messages; its suffix tells a
            compressed pickle (``.pkl``, ``.pickle``) from a CSV.
        name: Clip name (default: the one a unitracker npz stores, else the stem of ``origin``; a pickle of several
            clips names them ``<name>/<key>``).
        source: Source tag (default: the file's own, else ``origin``).
        licence: Licence tag (default: the file's own, else ``unknown``).
        csv_fps: Frame rate [Hz] of a CSV file.
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).
        config: Validation bounds; its ``fps`` applies after resampling.

    Raises:
        MotionFileError: naming ``origin`` and the problem.
    """
    from unitracker.motion.csv_io import read_csv_clip
    from unitracker.motion.pickle_io import is_pickle, read_pickle_clips

    kinematics = kinematics or default_kinematics()
    fallback_name = name or Path(origin).stem
    if data[:4] != b"PK\x03\x04":
        if is_pickle(data, origin):
            return read_pickle_clips(data, origin=origin, name=fallback_name, source=source or origin,
                                     licence=licence or "unknown", kinematics=kinematics, config=config)
        return [read_csv_clip(data, origin=origin, name=fallback_name, fps=csv_fps, source=source or origin,
                              licence=licence or "unknown", kinematics=kinematics, config=config)]
    arrays = _read_npz(data, origin)
    fmt = _npz_format(arrays, origin)
    tags = {"source": source or _text(arrays.get("source"), origin),
            "licence": licence or _text(arrays.get("licence"), "unknown")}
    if name is None:
        name = _text(arrays.get("name"), fallback_name) if fmt is FileFormat.UNITRACKER else fallback_name
    if fmt is FileFormat.HOLOSOMA:
        clip = _holosoma_clip(arrays, origin, name, kinematics, config, **tags)
        # Bodies come from our FK by construction; the replay would only repeat it.
        clip = validate(clip, path=origin, kinematics=kinematics,
                        config=dataclasses.replace(config, fps=None, check_fk=False))
    else:
        # A file without names is accepted only if the FK replay confirms its layout.
        check_fk = config.check_fk or fmt is FileFormat.MJLAB or "body_names" not in arrays
        clip = validate(_clip_from_arrays(arrays, fmt, origin, name, **tags), path=origin, kinematics=kinematics,
                        config=dataclasses.replace(config, fps=None, check_fk=check_fk))
    if abs(clip.fps - CLIP_FPS) > 1e-9:
        if int(np.floor((clip.frame_count - 1) / clip.fps * CLIP_FPS + 1e-6)) + 1 < max(2, config.min_frame_count):
            raise MotionFileError(f"{origin}: {clip.frame_count} frames at {clip.fps:g} Hz make fewer than "
                                  f"{max(2, config.min_frame_count)} at {CLIP_FPS:g} Hz")
        clip = resample_clip(clip, CLIP_FPS, kinematics=kinematics)
    return [validate(clip, path=origin, kinematics=kinematics, config=dataclasses.replace(config, check_fk=False))]


def read_clip(data: bytes, *, origin: str, **options) -> MotionClip:
    """The one clip of a motion file's bytes: :func:`read_clips` with the same arguments.

    Raises:
        MotionFileError: naming ``origin``, also when the file holds several clips.
    """
    clips = read_clips(data, origin=origin, **options)
    if len(clips) != 1:
        raise MotionFileError(f"{origin}: holds {len(clips)} clips, expected one (load_motion_file reads them all)")
    return clips[0]


def load_motion_file(
    path: str | Path,
    *,
    name: str | None = None,
    source: str | None = None,
    licence: str | None = None,
    csv_fps: float = CSV_DEFAULT_FPS,
    kinematics=None,
    config: ValidationConfig = ValidationConfig(),
) -> list[MotionClip]:
    """The validated 50 Hz clips of a motion file of any supported format (see the module docstring).

    A CSV's frame rate is its sidecar's (:func:`unitracker.motion.csv_io.csv_sidecar_path`) when it has one, else
    ``csv_fps``: the sidecar wins.

    Raises:
        MotionFileError: naming the file and the problem (unreadable or truncated file, wrong layout, bad values).
    """
    from unitracker.motion.csv_io import read_csv_sidecar
    from unitracker.motion.pickle_io import is_pickle

    path = Path(path)
    data = _read_bytes(path)
    if data[:4] != b"PK\x03\x04" and not is_pickle(data, str(path)):
        csv_fps = read_csv_sidecar(path) or csv_fps
    return read_clips(data, origin=str(path), name=name, source=source, licence=licence, csv_fps=csv_fps,
                      kinematics=kinematics, config=config)


def load_clip(path: str | Path, **options) -> MotionClip:
    """The one clip of a motion file: :func:`load_motion_file` with the same arguments.

    The clip's name is ``name``, else the one stored in a unitracker npz, else the file stem.

    Raises:
        MotionFileError: naming the file and the problem, also when it holds several clips.
    """
    clips = load_motion_file(path, **options)
    if len(clips) != 1:
        raise MotionFileError(f"{path}: holds {len(clips)} clips, expected one (load_motion_file reads them all)")
    return clips[0]


MOTION_FILE_SUFFIXES = (".npz", ".csv", ".pkl", ".pickle")
"""What :func:`load_motion_files` looks for in a directory."""


def load_motion_files(paths, *, csv_fps: float = CSV_DEFAULT_FPS, kinematics=None) -> list[MotionClip]:
    """The clips of motion files, and of every motion file (:data:`MOTION_FILE_SUFFIXES`) below directories, in
    path order.

    Args:
        paths: Files and directories (searched recursively).
        csv_fps: Frame rate [Hz] of the CSV files without a sidecar (a sidecar wins for its file).
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).

    Raises:
        MotionFileError: for a path that does not exist, a directory without motion files, the first file that
            cannot be read (its error names it), or two clips of one name (naming both files).
    """
    files = []
    for path in map(Path, paths):
        if path.is_dir():
            found = sorted(p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in MOTION_FILE_SUFFIXES)
            if not found:
                raise MotionFileError(f"{path}: a directory without motion files ({', '.join(MOTION_FILE_SUFFIXES)})")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise MotionFileError(f"{path}: no such motion file or directory")
    clips, file_of = [], {}
    for file in files:
        for clip in load_motion_file(file, csv_fps=csv_fps, kinematics=kinematics):
            if clip.name in file_of:
                raise MotionFileError(f"duplicate clip name {clip.name!r}: in {file_of[clip.name]} and in {file} "
                                      "(rename one of the files)")
            file_of[clip.name] = file
            clips.append(clip)
    return clips


def save_clip(clip: MotionClip, path: str | Path, *, file_format: FileFormat = FileFormat.UNITRACKER) -> Path:
    """Write a clip atomically (temporary file + rename: an existing file is replaced whole or not at all).

    The clip is validated first (without the FK replay), so a bad clip never reaches the disk.

    Args:
        clip: The clip, in unitracker's conventions.
        path: Destination; written exactly there (no extension is added).
        file_format: ``UNITRACKER`` (float64, with names and tags), ``MJLAB`` (float32, no names, as mjlab's
            ``csv_to_npz`` writes) or ``CSV`` (root xyz, root quat xyzw, joints; at the clip's rate, which the file
            does not record: read it back with ``csv_fps`` set to it, or it is taken as 30 Hz).

    Returns:
        The path written.
    """
    path = Path(path)
    clip = validate(clip, path=path, config=ValidationConfig(fps=None, check_fk=False, min_frame_count=1))
    if file_format is FileFormat.CSV:
        table = np.concatenate([clip.root_pos_w, clip.root_quat_w, clip.joint_pos], axis=1)
        buffer = io.StringIO()
        np.savetxt(buffer, table, delimiter=",", fmt="%.9g")
        write_atomic(path, lambda f: f.write(buffer.getvalue().encode()))
        return path
    if file_format not in (FileFormat.UNITRACKER, FileFormat.MJLAB):
        raise ValueError(f"cannot write {file_format.value} files")
    dtype = np.float64 if file_format is FileFormat.UNITRACKER else np.float32
    arrays = {k: np.asarray(getattr(clip, k), dtype=dtype) for k in FRAME_FIELDS}
    arrays["body_quat_w"] = xyzw_to_wxyz(arrays["body_quat_w"])
    arrays["fps"] = np.array([clip.fps], dtype=np.float64)
    if file_format is FileFormat.UNITRACKER:
        arrays.update(joint_names=np.array(clip.joint_names), body_names=np.array(clip.body_names),
                      name=np.array(clip.name), source=np.array(clip.source), licence=np.array(clip.licence))
    write_atomic(path, lambda f: np.savez(f, **arrays))
    return path
