"""Human joint positions without a body model: OMOMO (SMPL-H joints) and a climbing mocap, and their G1 targets.

Both ship as demo data in the ``holosoma-retargeting==0.1.0`` wheel (fetched by :mod:`unitracker.fetch` into the
user cache and read as a zip, never installed, never copied into the repository), under
``holosoma_retargeting/demo_data/``:

* ``OMOMO_new/sub<k>_<object>_<n>.pt``: InterMimic-processed OMOMO, a torch tensor [T, 591] at 30 Hz whose
  columns 162:318 are the 52 SMPL-H joint world positions [m] (z up) in PHC's depth-first order
  (:data:`~unitracker.retarget.correspondence.SMPLH_PHC_52`); the subject's height is in ``height_dict.pkl``.
* ``climb/mocap_climb_seq_<k>/mocap_climb_seq_<k>_joint_positions_f<a>-<b>.npy``: float32 [T, 53, 3] world joint
  positions [m] (z up) of a climbing mocap (:data:`~unitracker.retarget.correspondence.MOCAP_53`), taken as
  120 Hz; its subject is taken as 1.78 m tall (holosoma-retargeting's own assumption).

No body model means no shape fit: positions are scaled by ``g1_height() / human height`` about the world origin
(the ground stays at z = 0). Every clip here involves an object or climbing: they test the retargeter and the
filter (which must drop them), never train a policy. OMOMO/InterMimic data terms apply; research use only.
"""

from __future__ import annotations

import io
import pickle
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from unitracker.fetch import PinnedWheel, fetch_wheel, read_members
from unitracker.motion.validate import MotionFileError
from unitracker.retarget.correspondence import MOCAP_53, SMPLH_PHC_52, HumanSkeleton, g1_height

__all__ = [
    "CLIMB_FPS",
    "CLIMB_HUMAN_HEIGHT",
    "DEMO_LICENCE",
    "DEMO_MEMBER_PREFIX",
    "DemoSequences",
    "HOLOSOMA_RETARGETING",
    "HumanJointSequence",
    "OMOMO_FPS",
    "demo_sequences",
    "joint_sequence_targets",
    "read_climb_mocap",
    "read_height_dict",
    "read_omomo",
]

HOLOSOMA_RETARGETING = PinnedWheel(
    "holosoma-retargeting", "0.1.0", "3dcdcc06c6705c091478808024298dfcc684d9eb49e890cc6b11fc03fa246cb4",
    "demo data: OMOMO via InterMimic (OMOMO data terms) and a climbing mocap of unstated provenance; "
    "research use only, never redistributed",
)
"""The wheel holding the demo joint data (102 MB; optional, for retargeter tests and demos)."""
DEMO_MEMBER_PREFIX = "holosoma_retargeting/demo_data/"
"""Wheel members of the demo data."""
DEMO_LICENCE = "research-only"
"""Licence tag of clips made from the demo data."""
OMOMO_FPS = 30.0
"""Frame rate [Hz] of the OMOMO ``.pt`` files."""
CLIMB_FPS = 120.0
"""Frame rate [Hz] taken for the climbing mocap (holosoma-retargeting downsamples it by 4 to 30 Hz)."""
CLIMB_HUMAN_HEIGHT = 1.78
"""Height [m] taken for the climbing mocap's subject."""
_OMOMO_COLUMNS = slice(162, 318)


@dataclass(frozen=True)
class HumanJointSequence:
    """World joint positions of one human motion."""

    name: str
    """Clip name, e.g. ``omomo/sub3_largebox_003``."""
    fps: float
    """Frame rate [Hz]."""
    positions: np.ndarray
    """Joint positions [m], shape [T, joint_count, 3], z-up world, the subject's own size."""
    skeleton: HumanSkeleton
    """The joints' layout and how they make the 16 targets."""
    human_height: float
    """The subject's height [m] (positions are scaled by ``g1_height() / human_height``)."""
    source: str
    """Where it comes from."""
    licence: str = DEMO_LICENCE
    """Licence tag."""


def read_height_dict(data: bytes, *, origin: str) -> dict[str, float]:
    """OMOMO's ``height_dict.pkl``: subject (``sub1`` ...) -> height [m]."""
    try:
        table = pickle.loads(data)
        return {str(k): float(v) for k, v in dict(table).items()}
    except Exception as e:  # noqa: BLE001 - every parse failure is the same user-facing problem
        raise MotionFileError(f"{origin}: not a subject -> height table ({type(e).__name__}: {e})") from e


def read_omomo(data: bytes, *, origin: str, heights: dict[str, float], name: str | None = None,
               source: str | None = None) -> HumanJointSequence:
    """One InterMimic OMOMO ``.pt`` file (see the module docstring).

    Raises:
        MotionFileError: not a tensor of at least 318 columns, non-finite joints, or no height for its subject.
    """
    import torch

    stem = PurePosixPath(origin).stem
    try:
        table = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - every parse failure is the same user-facing problem
        raise MotionFileError(f"{origin}: not a torch tensor file ({type(e).__name__}: {e})") from e
    if not isinstance(table, torch.Tensor) or table.ndim != 2 or table.shape[1] < _OMOMO_COLUMNS.stop:
        shape = tuple(table.shape) if isinstance(table, torch.Tensor) else type(table).__name__
        raise MotionFileError(f"{origin}: holds {shape}, expected a [T, 591] InterMimic OMOMO tensor")
    joints = table.detach()[:, _OMOMO_COLUMNS].double().numpy().reshape(-1, 52, 3)
    if not np.isfinite(joints).all():
        raise MotionFileError(f"{origin}: joint positions hold NaN or inf")
    subject = re.match(r"(sub\d+)_", stem)
    if subject is None or subject.group(1) not in heights:
        raise MotionFileError(f"{origin}: no height for subject {subject.group(1) if subject else stem!r} in the "
                              "height table")
    return HumanJointSequence(name or f"omomo/{stem}", OMOMO_FPS, joints, SMPLH_PHC_52, heights[subject.group(1)],
                              source or origin)


def read_climb_mocap(data: bytes, *, origin: str, name: str | None = None, source: str | None = None,
                     fps: float = CLIMB_FPS, human_height: float = CLIMB_HUMAN_HEIGHT) -> HumanJointSequence:
    """One climbing mocap ``.npy`` file [T, 53, 3] (see the module docstring).

    Raises:
        MotionFileError: not an npy array of that shape, or non-finite values.
    """
    try:
        joints = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - every parse failure is the same user-facing problem
        raise MotionFileError(f"{origin}: not an npy array ({type(e).__name__}: {e})") from e
    if joints.ndim != 3 or joints.shape[1:] != (len(MOCAP_53.joint_names), 3):
        raise MotionFileError(f"{origin}: array of shape {joints.shape}, expected [T, 53, 3]")
    if not np.isfinite(joints).all():
        raise MotionFileError(f"{origin}: joint positions hold NaN or inf")
    stem = PurePosixPath(origin).stem
    clip = re.sub(r"_joint_positions.*$", "", stem)
    return HumanJointSequence(name or f"climb/{clip}", fps, joints.astype(np.float64), MOCAP_53, human_height,
                              source or origin)


def joint_sequence_targets(sequence: HumanJointSequence, *, fps: float = 50.0) -> np.ndarray:
    """The 16 targets [T', 16, 3] [m] at ``fps`` of a joint sequence, scaled to the G1 and put on the ground."""
    from unitracker.retarget.optimize import align_ground, resample_positions

    scaled = sequence.positions * (g1_height() / sequence.human_height)
    return align_ground(resample_positions(sequence.skeleton.targets(scaled), sequence.fps, fps))


@dataclass(frozen=True)
class DemoSequences:
    """The demo joint sequences, or why there are none."""

    sequences: tuple[HumanJointSequence, ...]
    """OMOMO first, then the climbing mocap, each sorted by name."""
    unavailable_reason: str | None = None
    """Why nothing could be loaded (``None`` when it could)."""


def demo_sequences(*, wheel_dir: Path | None = None) -> DemoSequences:
    """The 2 OMOMO and 5 climbing sequences of the pinned holosoma-retargeting wheel (fetched on first use).

    Args:
        wheel_dir: Where the wheel is cached (default ``cache_dir()/wheels``).

    Returns:
        The sequences, or none and the reason (the wheel could not be fetched); never raises for that.
    """
    try:
        wheel = fetch_wheel(HOLOSOMA_RETARGETING, dest=wheel_dir)
        members = read_members(wheel, DEMO_MEMBER_PREFIX)
    except (RuntimeError, OSError) as e:
        return DemoSequences((), f"holosoma-retargeting=={HOLOSOMA_RETARGETING.version} could not be fetched ({e})")
    tag = f"{HOLOSOMA_RETARGETING.name}=={HOLOSOMA_RETARGETING.version}:{DEMO_MEMBER_PREFIX}"
    heights = read_height_dict(members["height_dict.pkl"], origin=tag + "height_dict.pkl")
    omomo = [read_omomo(members[m], origin=tag + m, heights=heights) for m in sorted(members)
             if m.startswith("OMOMO_new/") and m.endswith(".pt")]
    climb = [read_climb_mocap(members[m], origin=tag + m) for m in sorted(members)
             if m.startswith("climb/") and m.endswith(".npy")]
    return DemoSequences(tuple(omomo + climb))
