"""CSV motion files (Unitree/LAFAN1-retarget style) and the sidecar that declares their frame rate.

One frame per row: root xyz [m], root quaternion **x, y, z, w**, the 29 joints [rad] in
:data:`unitracker.robot.JOINT_NAMES` order. A first row without any number is a header and skipped; every row ends
with a line break, so that a file cut inside its last number is refused rather than read with a wrong value.

A CSV does not record its frame rate. Its **sidecar**, the CSV's file name plus ``.json`` (``walk.csv`` ->
``walk.csv.json``), declares it as ``{"fps": 60}``; a CSV without one is taken at the caller's rate
(``csv_fps``, ``DatasetConfig.motions_csv_fps``), 30 Hz by default (:data:`unitracker.motion.io.CSV_DEFAULT_FPS`).
The sidecar wins over the caller's rate for its file.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.motion.clip import MotionClip
from unitracker.motion.io import clip_from_coordinates
from unitracker.motion.validate import MotionFileError, ValidationConfig, file_fps

__all__ = ["CSV_SIDECAR_SUFFIX", "csv_sidecar_path", "read_csv_clip", "read_csv_sidecar"]

CSV_SIDECAR_SUFFIX = ".json"
"""Appended to a CSV file's name to give its sidecar: ``walk.csv`` -> ``walk.csv.json``, holding ``{"fps": <Hz>}``."""

_CSV_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
"""A number in a CSV cell (``float`` alone also takes ``1_000``, which no CSV writer emits)."""


def csv_sidecar_path(path: str | Path) -> Path:
    """The sidecar of a CSV motion file: its name plus :data:`CSV_SIDECAR_SUFFIX` (``walk.csv.json``)."""
    path = Path(path)
    return path.with_name(path.name + CSV_SIDECAR_SUFFIX)


def read_csv_sidecar(path: Path) -> float | None:
    """The frame rate [Hz] the sidecar of the CSV file ``path`` declares, or ``None`` when it has none.

    Raises:
        MotionFileError: naming the sidecar, when it is not JSON, lacks ``fps``, has other keys, or its ``fps`` is
            not a frame rate (:func:`unitracker.motion.validate.file_fps`).
    """
    sidecar = csv_sidecar_path(path)
    if not sidecar.is_file():
        return None
    try:
        declared = json.loads(sidecar.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise MotionFileError(f"{sidecar}: unreadable sidecar of {path.name} (expected JSON such as "
                              f'{{"fps": 60}}): {e}') from e
    if not isinstance(declared, dict) or "fps" not in declared:
        raise MotionFileError(f"{sidecar}: sidecar of {path.name} without an \"fps\" key (expected JSON such as "
                              f'{{"fps": 60}})')
    unknown = sorted(set(declared) - {"fps"})
    if unknown:
        raise MotionFileError(f"{sidecar}: unknown keys {unknown} in the sidecar of {path.name} (it holds "
                              '"fps" only)')
    return file_fps(declared["fps"], origin=str(sidecar))


def _csv_table(text: str, origin: str) -> np.ndarray:
    """The rows of a CSV as a float64 table [T, 36]."""
    width = 7 + len(robot.JOINT_NAMES)
    rows = []
    lines = text.splitlines()
    for line_no, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(",")]
        numeric = [bool(_CSV_NUMBER.fullmatch(c)) for c in cells]
        if not all(numeric):
            if not rows and line_no == 1 and not any(numeric):
                continue  # a header row
            raise MotionFileError(f"{origin}: line {line_no} is not numeric (cell {numeric.index(False) + 1}: "
                                  f"{cells[numeric.index(False)][:20]!r})")
        if len(cells) != width:
            raise MotionFileError(f"{origin}: line {line_no} has {len(cells)} columns, expected {width} (root xyz, "
                                  f"root quat xyzw, {len(robot.JOINT_NAMES)} joints); truncated file?")
        rows.append([float(c) for c in cells])
    if not rows:
        raise MotionFileError(f"{origin}: no frames")
    if not text.rstrip(" \t").endswith(("\n", "\r")):
        # A cut inside the last number would leave a row of full width and a wrong value.
        raise MotionFileError(f"{origin}: the last line has no line break: truncated file? (end a complete file "
                              "with a newline)")
    return np.asarray(rows, dtype=np.float64)


def read_csv_clip(data: bytes, *, origin: str, name: str, fps: float, source: str, licence: str, kinematics=None,
                  config: ValidationConfig = ValidationConfig()) -> MotionClip:
    """A CSV file's bytes as a validated 50 Hz clip (bodies by FK, velocities from the poses).

    Args:
        data: The file's content: one frame per row, root xyz [m], root quat (x, y, z, w), 29 joints [rad].
        origin: The file, named in error messages.
        name: Clip name.
        fps: The file's frame rate [Hz] (its sidecar's, else the caller's flag, else
            :data:`unitracker.motion.io.CSV_DEFAULT_FPS`).
        source: Source tag.
        licence: Licence tag.
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).
        config: Validation bounds.

    Raises:
        MotionFileError: naming ``origin`` and the line or value at fault.
    """
    try:
        text = data.decode("utf-8-sig")  # a byte-order mark, as spreadsheet programs write, is not a cell
    except UnicodeDecodeError as e:
        raise MotionFileError(f"{origin}: neither an npz nor a text CSV: {e}") from e
    table = _csv_table(text, origin)
    return clip_from_coordinates(file_fps(fps, origin=origin, what="the CSV frame rate"), table[:, :3],
                                 table[:, 3:7], table[:, 7:], origin=origin, name=name, source=source,
                                 licence=licence, kinematics=kinematics, config=config)
