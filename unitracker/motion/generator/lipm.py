"""Cart-table balance of generated locomotion: the CoM that puts the ZMP on a planned path, and the ZMP of a clip.

With the centre of mass at ``c`` (height ``c_z`` over flat ground at ``p_z``), the zero-moment point is

    p = c_xy − (c_z − p_z) / (g + c̈_z) · c̈_xy.

Multiplied by ``w = (g + c̈_z) / (c_z − p_z)`` this is linear in ``c_xy`` for a known height profile:
``w · (c_xy − p) = c̈_xy``. In flight (``g + c̈_z = 0``, no foot on the ground) the same row reads ``c̈_xy = 0``, a
ballistic arc. Written with the second difference that the gates measure, the rows of all frames form one
tridiagonal system; solved with the CoM pinned at both ends it gives the CoM whose ZMP is exactly the planned one
in every frame (the linear inverted pendulum, or cart-table model, generalised to a moving height), without the
lag of a causal preview controller: clips are generated offline.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GRAVITY", "com_for_zmp", "second_difference", "stiffness", "zmp"]

GRAVITY = 9.81
"""Gravitational acceleration [m/s²]."""


def second_difference(x: np.ndarray, fps: float) -> np.ndarray:
    """Central second differences along axis 0 [units/s²], copied to the two end frames."""
    acc = np.empty_like(x)
    acc[1:-1] = (x[2:] - 2.0 * x[1:-1] + x[:-2]) * fps**2
    acc[0], acc[-1] = acc[1], acc[-2]
    return acc


def stiffness(com_z: np.ndarray, fps: float, *, ground_z: float = 0.0) -> np.ndarray:
    """``w = (g + c̈_z) / (c_z − p_z)`` [1/s²] of a CoM height profile [m], shape [T] (0 where ``g + c̈_z <= 0``:
    no vertical force, the CoM is ballistic)."""
    support = GRAVITY + second_difference(np.asarray(com_z, dtype=np.float64), fps)
    return np.maximum(support, 0.0) / np.maximum(np.asarray(com_z) - ground_z, 1e-3)


def com_for_zmp(zmp_xy: np.ndarray, com_z: np.ndarray, fps: float, *, start_xy: np.ndarray | None = None,
                end_xy: np.ndarray | None = None, ground_z: float = 0.0) -> np.ndarray:
    """The CoM ground track [m], shape [T, 2], whose ZMP is ``zmp_xy`` [m], shape [T, 2], in every inner frame.

    Args:
        zmp_xy: Planned ZMP per frame (ignored where the height profile is ballistic).
        com_z: CoM height per frame [m], shape [T].
        fps: Frame rate [Hz].
        start_xy: CoM at the first frame (default: the first ZMP, at rest over it).
        end_xy: CoM at the last frame (default: the last ZMP).
    """
    from scipy.linalg import solve_banded

    zmp_xy = np.asarray(zmp_xy, dtype=np.float64)
    frame_count = zmp_xy.shape[0]
    w = stiffness(com_z, fps, ground_z=ground_z)
    inv_dt2 = fps**2
    bands = np.zeros((3, frame_count))
    bands[0, 2:] = -inv_dt2  # super-diagonal of rows 1..T-2
    bands[1, 1:-1] = w[1:-1] + 2.0 * inv_dt2
    bands[2, :-2] = -inv_dt2  # sub-diagonal of rows 1..T-2
    bands[1, 0] = bands[1, -1] = 1.0
    rhs = w[:, None] * zmp_xy
    rhs[0] = zmp_xy[0] if start_xy is None else start_xy
    rhs[-1] = zmp_xy[-1] if end_xy is None else end_xy
    return solve_banded((1, 1), bands, rhs)


def zmp(com: np.ndarray, fps: float, *, ground_z: float = 0.0, min_support: float = 0.0) -> np.ndarray:
    """ZMP [m], shape [T, 2], of a CoM trajectory [m], shape [T, 3], from its second differences.

    Frames whose vertical support ``g + c̈_z`` [m/s²] is at most ``min_support`` have no ZMP (NaN).
    """
    com = np.asarray(com, dtype=np.float64)
    acc = second_difference(com, fps)
    support = GRAVITY + acc[:, 2]
    out = com[:, :2] - ((com[:, 2] - ground_z) / np.where(support > min_support, support, np.nan))[:, None] * acc[:, :2]
    return out
