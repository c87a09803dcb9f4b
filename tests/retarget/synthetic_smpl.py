"""A synthetic SMPL-topology body model (no licensed data): 24 joints of a 1.7 m human in a T-pose, 6890 vertices
in one cluster per joint, and shape directions that change overall size, leg and arm length, shoulder and hip
width and torso length. ``smplx.SMPL(data_struct=...)`` runs on it (research/data.md §4)."""

from __future__ import annotations

import numpy as np

PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)

# SMPL canonical frame: x left, y up, z forward; pelvis at the origin. Left side; right mirrors x.
_LEFT = {
    "hip": (0.07, -0.09, 0.0), "knee": (0.10, -0.47, 0.0), "ankle": (0.09, -0.88, -0.04),
    "foot": (0.11, -0.94, 0.10), "collar": (0.08, 0.43, -0.01), "shoulder": (0.18, 0.42, -0.02),
    "elbow": (0.45, 0.41, -0.03), "wrist": (0.70, 0.41, -0.03), "hand": (0.78, 0.40, -0.03),
}
_CENTRE = {"pelvis": (0.0, 0.0, 0.0), "spine1": (0.0, 0.11, -0.02), "spine2": (0.0, 0.24, -0.01),
           "spine3": (0.0, 0.30, 0.0), "neck": (0.0, 0.52, -0.02), "head": (0.0, 0.62, 0.02)}
NAMES = ("pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
         "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
         "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand",
         "right_hand")
LEG = ("hip", "knee", "ankle", "foot")
ARM = ("shoulder", "elbow", "wrist", "hand")


def rest_joints() -> np.ndarray:
    """[24, 3] joints of the mean body."""
    out = []
    for name in NAMES:
        if name in _CENTRE:
            out.append(_CENTRE[name])
        else:
            side, part = name.split("_", 1)
            x, y, z = _LEFT[part]
            out.append((x if side == "left" else -x, y, z))
    return np.array(out)


def _shape_basis(joints: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """[24, 3, 10] joint displacement per unit β."""
    basis = np.zeros((24, 3, 10))
    index = {n: i for i, n in enumerate(NAMES)}
    basis[:, :, 0] = 0.05 * joints  # overall size
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip = joints[index[f"{side}_hip"]]
        shoulder = joints[index[f"{side}_shoulder"]]
        for part in LEG[1:]:
            basis[index[f"{side}_{part}"], :, 1] = 0.06 * (joints[index[f"{side}_{part}"]] - hip)  # leg length
        for part in ARM[1:]:
            basis[index[f"{side}_{part}"], :, 2] = 0.06 * (joints[index[f"{side}_{part}"]] - shoulder)  # arm length
        for part in ("collar",) + ARM:
            basis[index[f"{side}_{part}"], 0, 3] = sign * 0.015  # shoulder width
        for part in LEG:
            basis[index[f"{side}_{part}"], 0, 4] = sign * 0.015  # hip width
    upper = [i for i, n in enumerate(NAMES)
             if n in ("spine3", "neck", "head") or any(p in n for p in ("collar",) + ARM)]
    basis[upper, 1, 5] = 0.03  # torso length
    basis[:, :, 6:] = 0.003 * rng.standard_normal((24, 3, 4))
    return basis


def synthetic_smpl_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    """The arrays of an SMPL model file (``v_template``, ``shapedirs``, ``posedirs``, ``J_regressor``, ``weights``,
    ``kintree_table``, ``f``), SMPL's shapes."""
    rng = np.random.default_rng(seed)
    joints = rest_joints()
    basis = _shape_basis(joints, rng)
    cluster = np.minimum(np.arange(6890) // 287, 23)
    spread = 0.03 * rng.standard_normal((6890, 3))
    for j in range(24):
        spread[cluster == j] -= spread[cluster == j].mean(axis=0)  # the regressor's mean is the joint exactly
    v_template = joints[cluster] + spread
    regressor = np.zeros((24, 6890))
    regressor[cluster, np.arange(6890)] = 1.0
    regressor /= regressor.sum(axis=1, keepdims=True)
    weights = np.zeros((6890, 24))
    weights[np.arange(6890), cluster] = 1.0
    kintree = np.array([[2**32 - 1 if p < 0 else p for p in PARENTS], list(range(24))], dtype=np.int64)
    faces = np.array([(i, i + 1, i + 2) for i in range(0, 6888, 3)], dtype=np.uint32)
    return {"v_template": v_template, "shapedirs": basis[cluster], "posedirs": np.zeros((6890, 3, 207)),
            "J_regressor": regressor, "weights": weights, "kintree_table": kintree, "f": faces}
