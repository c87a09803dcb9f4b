"""The SMPL body model: reading the user's model file without chumpy, the ``smplx`` layer, joints from poses.

unitracker ships no body model (the SMPL files are licence-gated). The user points at their own SMPL file:

* the official pickle (``basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl``, or renamed ``SMPL_NEUTRAL.pkl``), a
  Python-2 pickle holding ``chumpy`` arrays. It is read by an unpickler that maps every ``chumpy`` class to a
  small shim keeping the pickled array (chumpy is reported to break on numpy ≥ 1.24 and is not needed);
* or an ``.npz`` with the same arrays (:func:`save_smpl_npz` writes one from a pickle, once).

Only SMPL (6890 vertices, 24 joints) is accepted: SMPL+H, SMPL-X and MANO files are refused with a message that
says which model the file is. The poses of AMASS SMPL+H and SMPL-X files drive SMPL's 24-joint skeleton with
their 21 body joints (SMPL's two hand joints stay zero); the retargeter needs only joint positions, so joints are
computed by forward kinematics of the skeleton alone (``smplx.lbs``), without skinning the mesh.
"""

from __future__ import annotations

import contextlib
import io
import pickle
from pathlib import Path

import numpy as np
import torch

__all__ = [
    "BodyModelError",
    "SMPL_JOINT_COUNT",
    "SMPL_VERTEX_COUNT",
    "load_smpl_arrays",
    "save_smpl_npz",
    "smpl_joints",
    "smpl_layer",
    "smpl_rest_joints",
]

SMPL_VERTEX_COUNT = 6890
"""Vertices of SMPL (and SMPL+H)."""
SMPL_JOINT_COUNT = 24
"""Joints of SMPL's skeleton."""

_REQUIRED = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")
_KNOWN_MODELS = {  # (vertices, joints) -> model
    (6890, 24): "SMPL",
    (6890, 52): "SMPL+H",
    (10475, 55): "SMPL-X",
    (778, 16): "MANO",
}


class BodyModelError(ValueError):
    """A body-model file that cannot be used; the message names the file and what to do."""


class _ChumpyShim:
    """Stands in for any ``chumpy`` class while unpickling; keeps the pickled state (a plain ``Ch`` keeps its array
    in ``x``)."""

    def __init__(self, *args, **kwargs):
        self._args = args

    def __setstate__(self, state):
        self._state = state


_PICKLE_MODULES = ("numpy", "scipy", "copy_reg", "copyreg", "_codecs", "collections")
_PICKLE_BUILTINS = ("set", "frozenset", "slice", "complex", "object", "bytearray", "list", "dict", "tuple")


class _ModelUnpickler(pickle.Unpickler):
    """Maps ``chumpy`` classes to :class:`_ChumpyShim` and refuses names from any module but numpy, scipy and
    pickle's own helpers (all an SMPL pickle holds), so a stray or hostile file fails instead of importing more."""

    def find_class(self, module: str, name: str):
        root = module.split(".", 1)[0]
        if root == "chumpy":
            return type(name, (_ChumpyShim,), {"__module__": module})
        if root in _PICKLE_MODULES or (root in ("builtins", "__builtin__") and name in _PICKLE_BUILTINS):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}: not part of a body model")


def _plain(value, key: str, origin: str):
    """A model entry as a numpy array (chumpy shims unwrapped, scipy sparse made dense)."""
    if isinstance(value, _ChumpyShim):
        state = getattr(value, "_state", None)
        if isinstance(state, dict) and "x" in state:
            return np.asarray(state["x"])
        raise BodyModelError(f"{origin}: entry {key!r} is a chumpy expression ({type(value).__module__}."
                             f"{type(value).__name__}), not a stored array; convert the model to npz with chumpy "
                             "installed, or use the official SMPL pickle")
    if hasattr(value, "toarray"):
        return np.asarray(value.toarray())
    return value


def load_smpl_arrays(path: str | Path, *, gender: str = "neutral") -> dict[str, np.ndarray]:
    """The arrays of an SMPL model file (``.pkl`` or ``.npz``), checked to be SMPL.

    Args:
        path: The model file, or a directory holding ``SMPL_{GENDER}.pkl``/``.npz`` (smplx's layout, also
            ``<dir>/smpl/SMPL_{GENDER}.*``) or the official ``basicmodel_{neutral,m,f}_lbs_10_207_0_v1.1.0.pkl``.
        gender: Which file to pick in a directory: ``neutral``, ``male`` or ``female``.

    Raises:
        BodyModelError: the file is missing, unreadable, lacks an entry, or is not an SMPL model (the message says
            which model it is).
    """
    path = _resolve(Path(path), gender)
    origin = str(path)
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                raw = {k: npz[k] for k in npz.files}
        else:
            with open(path, "rb") as f:
                raw = _ModelUnpickler(f, encoding="latin1").load()
    except BodyModelError:
        raise
    except Exception as e:  # noqa: BLE001 - any failure to parse is the same user-facing problem
        raise BodyModelError(f"{origin}: cannot be read as an SMPL model ({type(e).__name__}: {e})") from e
    if not isinstance(raw, dict):
        raise BodyModelError(f"{origin}: holds a {type(raw).__name__}, not a body-model dictionary")
    missing = [k for k in _REQUIRED if k not in raw]
    if missing:
        raise BodyModelError(f"{origin}: not a body model (missing {', '.join(missing)})")
    arrays = {k: _plain(raw[k], k, origin) for k in _REQUIRED}
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    vertices = arrays["v_template"].shape[0] if arrays["v_template"].ndim == 2 else -1
    joints = arrays["J_regressor"].shape[0] if arrays["J_regressor"].ndim == 2 else -1
    if (vertices, joints) != (SMPL_VERTEX_COUNT, SMPL_JOINT_COUNT):
        kind = _KNOWN_MODELS.get((vertices, joints), f"an unknown model ({vertices} vertices, {joints} joints)")
        raise BodyModelError(f"{origin}: is {kind}, but the retargeter needs the SMPL body model "
                             f"({SMPL_VERTEX_COUNT} vertices, {SMPL_JOINT_COUNT} joints), e.g. "
                             "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl from https://smpl.is.tue.mpg.de")
    expected = {"shapedirs": (SMPL_VERTEX_COUNT, 3), "posedirs": (SMPL_VERTEX_COUNT, 3),
                "J_regressor": (SMPL_JOINT_COUNT, SMPL_VERTEX_COUNT), "weights": (SMPL_VERTEX_COUNT, SMPL_JOINT_COUNT),
                "kintree_table": (2, SMPL_JOINT_COUNT)}
    for key, shape in expected.items():
        if arrays[key].shape[:len(shape)] != shape:
            raise BodyModelError(f"{origin}: entry {key!r} has shape {arrays[key].shape}, expected {shape}...")
    return arrays


def _resolve(path: Path, gender: str) -> Path:
    """The model file a path names (see :func:`load_smpl_arrays`)."""
    if gender not in ("neutral", "male", "female"):
        raise BodyModelError(f"gender {gender!r}: expected neutral, male or female")
    if path.is_file():
        return path
    if path.is_dir():
        short = {"neutral": "neutral", "male": "m", "female": "f"}[gender]
        names = [f"SMPL_{gender.upper()}.{ext}" for ext in ("pkl", "npz")]
        names.append(f"basicmodel_{short}_lbs_10_207_0_v1.1.0.pkl")
        for folder in (path, path / "smpl"):
            for name in names:
                if (folder / name).is_file():
                    return folder / name
        raise BodyModelError(f"{path}: no SMPL model file in this directory (looked for {', '.join(names)}, also "
                             "under smpl/); unitracker ships no body model: download SMPL from "
                             "https://smpl.is.tue.mpg.de and point at the file")
    raise BodyModelError(f"{path}: SMPL model file not found; unitracker ships no body model: download SMPL from "
                         "https://smpl.is.tue.mpg.de (basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl) and point at it")


def save_smpl_npz(model_path: str | Path, out: str | Path, *, gender: str = "neutral") -> Path:
    """Convert an SMPL model (e.g. the official chumpy pickle) to an ``.npz`` of plain arrays; returns ``out``."""
    arrays = load_smpl_arrays(model_path, gender=gender)
    out = Path(out)
    np.savez(out, **arrays)
    return out


def smpl_layer(model: str | Path | dict, *, gender: str = "neutral", dtype: torch.dtype = torch.float32,
               device: str | torch.device = "cpu"):
    """An ``smplx.SMPL`` layer with 10 shape components from a model file or from :func:`load_smpl_arrays`'s dict.

    Raises:
        BodyModelError: see :func:`load_smpl_arrays`.
        ImportError: if ``smplx`` is not installed (``pip install unitracker[retarget]``).
    """
    try:
        import smplx
    except ImportError as e:
        raise ImportError("the SMPL path of the retargeter needs smplx: pip install 'unitracker[retarget]'") from e
    arrays = model if isinstance(model, dict) else load_smpl_arrays(model, gender=gender)
    struct = smplx.utils.Struct(**arrays)
    with contextlib.redirect_stdout(io.StringIO()):  # smplx prints a warning about the 10 shape components
        layer = smplx.SMPL(model_path="", data_struct=struct, num_betas=10, dtype=dtype)
    return layer.to(device)


def smpl_rest_joints(layer, betas: torch.Tensor) -> torch.Tensor:
    """Rest-pose joints [m] of shapes ``betas`` [B, ≤10], shape [B, 24, 3], SMPL's canonical frame (y up)."""
    from smplx.lbs import blend_shapes, vertices2joints

    betas = _pad_betas(layer, betas)
    shaped = layer.v_template[None] + blend_shapes(betas, layer.shapedirs)
    return vertices2joints(layer.J_regressor, shaped)


def _pad_betas(layer, betas: torch.Tensor) -> torch.Tensor:
    count = layer.shapedirs.shape[-1]
    if betas.shape[-1] > count:
        return betas[..., :count]
    if betas.shape[-1] < count:
        return torch.nn.functional.pad(betas, (0, count - betas.shape[-1]))
    return betas


def smpl_joints(layer, betas: torch.Tensor, global_orient: torch.Tensor, body_pose: torch.Tensor,
                transl: torch.Tensor) -> torch.Tensor:
    """Posed SMPL joints [m] without skinning, equal to ``layer(...).joints[:, :24]``.

    Args:
        layer: From :func:`smpl_layer`.
        betas: Shape, [1 or T, ≤10] (padded or cut to the layer's 10).
        global_orient: Root axis-angle [rad], [T, 3].
        body_pose: Axis-angle [rad] of the 21 body joints (AMASS's ``poses[:, 3:66]``, SMPL-X's ``pose_body``),
            [T, 63], or of all 23 (SMPL's hands included), [T, 69]; missing hands are zero.
        transl: Translation [m], [T, 3].

    Returns:
        Joints [T, 24, 3] in the frame of the pose data (AMASS: z up), in the order of
        :data:`unitracker.retarget.correspondence.SMPL_JOINT_NAMES`.
    """
    from smplx.lbs import batch_rigid_transform, batch_rodrigues

    frames = global_orient.shape[0]
    if body_pose.shape[-1] == 63:
        body_pose = torch.nn.functional.pad(body_pose, (0, 6))
    if body_pose.shape[-1] != 69:
        raise ValueError(f"body_pose has {body_pose.shape[-1]} entries, expected 63 or 69")
    rest = smpl_rest_joints(layer, betas).expand(frames, -1, -1)
    pose = torch.cat([global_orient, body_pose], dim=-1).reshape(-1, 3)
    rot = batch_rodrigues(pose).reshape(frames, SMPL_JOINT_COUNT, 3, 3)
    posed, _ = batch_rigid_transform(rot, rest, layer.parents, dtype=rest.dtype)
    return posed + transl[:, None]
