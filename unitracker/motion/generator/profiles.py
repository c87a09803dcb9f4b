"""Smooth scalar profiles and rotation helpers for planning motions (NumPy, vectorised over time).

Every profile is C2 at its ends (zero velocity and acceleration), so segments built from them join smoothly and
clips start and end at rest.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bump", "envelope", "minimum_jerk", "plateau", "rot_rpy", "rotz"]


def minimum_jerk(x: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk ramp ``10x³ − 15x⁴ + 6x⁵`` of ``x`` clipped to [0, 1]: 0 before, 1 after."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return x**3 * (10.0 + x * (-15.0 + 6.0 * x))


def bump(x: np.ndarray | float) -> np.ndarray:
    """``64 x³ (1 − x)³`` on [0, 1], 0 outside: rises from 0 to 1 at ``x = 0.5`` and back to 0."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return 64.0 * x**3 * (1.0 - x) ** 3


def plateau(x: np.ndarray | float, rise: float, start: float = 0.0) -> np.ndarray:
    """0 → 1 → 0 on [0, 1]: a minimum-jerk rise over ``[start, start + rise]``, 1, and the mirror-image fall.

    Args:
        x: Phase in [0, 1].
        rise: Length of the rise (and of the fall), as a fraction of the phase, at most ``0.5 - start``.
        start: Phase at which the rise begins (and, mirrored, at which the fall ends).
    """
    x = np.asarray(x, dtype=np.float64)
    return minimum_jerk((x - start) / rise) * minimum_jerk((1.0 - start - x) / rise)


def envelope(t: np.ndarray, duration: float, ramp: float) -> np.ndarray:
    """Amplitude envelope: 0 at ``t = 0``, minimum-jerk up to 1 within ``ramp`` seconds, down to 0 at ``duration``."""
    return minimum_jerk(t / ramp) * minimum_jerk((duration - t) / ramp)


def rotz(yaw: np.ndarray | float) -> np.ndarray:
    """Rotation matrices about world z, shape [..., 3, 3], for yaw [rad] of shape [...]."""
    return rot_rpy(np.zeros_like(yaw), np.zeros_like(yaw), yaw)


def rot_rpy(roll: np.ndarray | float, pitch: np.ndarray | float, yaw: np.ndarray | float) -> np.ndarray:
    """Rotation matrices ``Rz(yaw) · Ry(pitch) · Rx(roll)`` [rad], shape [..., 3, 3]."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
        np.stack([-sp, cp * sr, cp * cr], axis=-1),
    ], axis=-2)
