"""AMASS motion files: SMPL+H G (``*_poses.npz``) and SMPL-X N (``*_stageii.npz``) into G1-sized target points.

Layouts (``AMASS_ROOT/<subset>/<subject>/<sequence>.npz``, z-up world, metres, axis-angle in radians):

* SMPL+H G: ``poses [T, 156]`` (root 0:3, 21 body joints 3:66, hands 66:156), ``trans [T, 3]``, ``betas [16]``,
  ``gender``, ``mocap_framerate``;
* SMPL-X N: ``root_orient [T, 3]``, ``pose_body [T, 63]``, ``trans``, ``betas [16]``, ``gender``,
  ``mocap_frame_rate`` (also ``poses [T, 165]``, hands, jaw, eyes, which are not needed).

Both frame-rate spellings are accepted in either layout. Subject ``shape.npz`` files and anything else without
poses are refused with a message naming the file.

Targets (:func:`amass_targets`): the poses drive SMPL's 24-joint skeleton (hands zero) with the fitted G1-sized
shape β′ and scale ``s`` of stage 1 (:func:`unitracker.retarget.shape_fit.fit_shape`): the limbs are
``s · (J_i(β′, θ) − J_pelvis(β′, θ))`` about a pelvis trajectory that is the human's, scaled by the ratio of leg
lengths ``s·L(β′) / L(β)`` (so that the feet keep pace with the ground instead of sliding). ``β`` is the file's
shape for SMPL+H files (its first 10 entries are SMPL's); SMPL-X shapes live in another basis, so SMPL-X files
use the mean shape for this ratio only (an approximation of a few per cent in stride length). The targets are
resampled to 50 Hz and put on the ground (:func:`unitracker.retarget.optimize.align_ground`).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from unitracker.motion.validate import MotionFileError
from unitracker.retarget.correspondence import SMPL_24, SMPL_JOINT_NAMES

__all__ = ["AmassSequence", "amass_targets", "leg_length", "load_amass", "read_amass"]


@dataclass(frozen=True)
class AmassSequence:
    """The body poses of one AMASS sequence."""

    name: str
    """Sequence name (the file's path below the directory it was found in, without ``.npz``)."""
    fps: float
    """Frame rate [Hz]."""
    root_orient: np.ndarray
    """Root axis-angle [rad], shape [T, 3], z-up world."""
    body_pose: np.ndarray
    """Axis-angle [rad] of the 21 body joints, shape [T, 63] (SMPL's joints 1-21)."""
    trans: np.ndarray
    """Translation [m], shape [T, 3], z-up world."""
    betas: np.ndarray
    """The subject's shape coefficients, shape [≤16]."""
    gender: str
    """``male``, ``female`` or ``neutral``."""
    layout: str
    """``smplh`` (SMPL+H G) or ``smplx`` (SMPL-X N)."""
    source: str
    """The file."""

    @property
    def frame_count(self) -> int:
        """Frames."""
        return int(self.root_orient.shape[0])


def _text(value) -> str:
    value = np.asarray(value)
    item = value.item() if value.ndim == 0 else value.reshape(-1)[0]
    return item.decode() if isinstance(item, bytes) else str(item)


def read_amass(data: bytes, *, origin: str, name: str | None = None) -> AmassSequence:
    """Parse the bytes of an AMASS ``.npz`` (either layout, see the module docstring).

    Raises:
        MotionFileError: naming ``origin`` and the problem (not an npz, no poses, missing frame rate, bad shapes,
            non-finite values).
    """
    def fail(problem: str):
        raise MotionFileError(f"{origin}: {problem}")

    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except Exception as e:  # noqa: BLE001 - every parse failure is the same user-facing problem
        fail(f"not a readable npz file ({type(e).__name__}: {e})")
    if "pose_body" in arrays and "root_orient" in arrays:
        layout, root, body = "smplx", arrays["root_orient"], arrays["pose_body"]
    elif "poses" in arrays:
        poses = np.asarray(arrays["poses"])
        if poses.ndim != 2 or poses.shape[1] not in (156, 165):
            fail(f"poses has shape {poses.shape}, expected [T, 156] (SMPL+H) or [T, 165] (SMPL-X)")
        layout = "smplh" if poses.shape[1] == 156 else "smplx"
        root, body = poses[:, 0:3], poses[:, 3:66]
    else:
        fail("no poses: not an AMASS motion file (a subject's shape.npz holds only betas); expected 'poses' "
             "(SMPL+H G) or 'root_orient' and 'pose_body' (SMPL-X N)")
    rate_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in arrays), None)
    if rate_key is None:
        fail("no frame rate (neither 'mocap_framerate' nor 'mocap_frame_rate')")
    fps = float(np.asarray(arrays[rate_key]).reshape(-1)[0])
    if not np.isfinite(fps) or fps <= 0.0:
        fail(f"{rate_key} is {fps}, expected a positive frame rate")
    if "trans" not in arrays:
        fail("no 'trans' (root translation)")
    root, body, trans = (np.asarray(a, dtype=np.float64) for a in (root, body, arrays["trans"]))
    frame_count = root.shape[0]
    for key, value, width in (("root orientation", root, 3), ("body pose", body, 63), ("trans", trans, 3)):
        if value.shape != (frame_count, width):
            fail(f"{key} has shape {value.shape}, expected [{frame_count}, {width}]")
        if not np.isfinite(value).all():
            fail(f"{key} holds NaN or inf, first at frame {int(np.argmax(~np.isfinite(value).all(axis=1)))}")
    if frame_count < 2:
        fail(f"{frame_count} frame(s); at least 2 are needed")
    betas = np.asarray(arrays.get("betas", np.zeros(10)), dtype=np.float64).reshape(-1)
    gender = _text(arrays["gender"]) if "gender" in arrays else "neutral"
    return AmassSequence(name=name or Path(origin).stem, fps=fps, root_orient=root, body_pose=body, trans=trans,
                         betas=betas, gender=gender, layout=layout, source=origin)


def load_amass(path: str | Path, *, name: str | None = None) -> AmassSequence:
    """Read an AMASS ``.npz`` file (see :func:`read_amass`)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise MotionFileError(f"{path}: cannot be read ({e.strerror or e})") from e
    return read_amass(data, origin=str(path), name=name)


def leg_length(layer, betas: torch.Tensor) -> torch.Tensor:
    """Rest-pose pelvis height above the mean of the ankles [m] of shapes ``betas`` [B, ≤10], shape [B]."""
    from unitracker.retarget.body_model import smpl_rest_joints

    joints = smpl_rest_joints(layer, betas)
    ankles = [SMPL_JOINT_NAMES.index("left_ankle"), SMPL_JOINT_NAMES.index("right_ankle")]
    return joints[:, 0, 1] - joints[:, ankles, 1].mean(-1)  # SMPL's canonical frame is y-up


def amass_targets(sequence: AmassSequence, layer, shape, *, fps: float = 50.0) -> np.ndarray:
    """The 16 targets of a sequence for the G1 (see the module docstring).

    Args:
        sequence: From :func:`load_amass`.
        layer: An SMPL layer (:func:`unitracker.retarget.body_model.smpl_layer`).
        shape: The stage-1 fit (:class:`unitracker.retarget.shape_fit.ShapeFit`).
        fps: Output rate [Hz].

    Returns:
        Targets [T', 16, 3] [m] at ``fps``, z-up world, lowest foot on z = 0.
    """
    from unitracker.retarget.body_model import smpl_joints, smpl_rest_joints
    from unitracker.retarget.optimize import align_ground, resample_positions

    dtype = layer.v_template.dtype
    device = layer.v_template.device
    as_tensor = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)  # noqa: E731
    with torch.no_grad():
        fitted = as_tensor(shape.betas)[None]
        subject = as_tensor(sequence.betas[:10] if sequence.layout == "smplh" else np.zeros(10))[None]
        joints = smpl_joints(layer, fitted, as_tensor(sequence.root_orient), as_tensor(sequence.body_pose),
                             torch.zeros(sequence.frame_count, 3, dtype=dtype, device=device))
        # SMPL rotates about the root joint, so the human's pelvis is its rest root joint plus the translation.
        pelvis = smpl_rest_joints(layer, subject)[0, 0] + as_tensor(sequence.trans)
        stride = shape.scale * leg_length(layer, fitted)[0] / leg_length(layer, subject)[0]
        joints = stride * pelvis[:, None] + shape.scale * (joints - joints[:, :1])
    targets = SMPL_24.targets(joints.cpu().numpy().astype(np.float64))
    return align_ground(resample_positions(targets, sequence.fps, fps))
