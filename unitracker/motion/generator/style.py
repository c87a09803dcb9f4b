"""Shared pieces of the motion families: random draws, arm and leg offsets by side, the stance.

A *writer* is a function ``write(builder, rng, scale, duration)`` that appends about ``duration`` seconds of one
motion family to a :class:`~unitracker.motion.generator.plan.MotionBuilder`, starting and ending at rest in the
default posture; ``scale`` multiplies every amplitude it draws (the generator shrinks it when a clip fails a
gate). Sides are ``"left"`` and ``"right"``; abduction and outward rotation are positive on both sides here and
mirrored to the MJCF's joint signs by :func:`arm` and :func:`leg`.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum

import numpy as np

from unitracker.motion.generator.plan import MotionBuilder
from unitracker.motion.generator.profiles import envelope

__all__ = ["DEFAULT_HALF_WIDTH", "SIDES", "Stance", "Writer", "add_arm_style", "arm", "leg", "local_time", "merge",
           "pick", "ramp_for", "sample_stance", "uniform"]

Writer = Callable[[MotionBuilder, np.random.Generator, float, float], None]
"""``write(builder, rng, scale, duration)``: appends one family's motion (see the module docstring)."""

SIDES = ("left", "right")
"""Body sides, in :data:`unitracker.robot.FEET_BODY_NAMES` order (foot index 0 is the left foot)."""

DEFAULT_HALF_WIDTH = 0.1185
"""Half the lateral distance [m] between the feet link origins in the default pose (FK of the MJCF)."""


def uniform(rng: np.random.Generator, low: float, high: float, scale: float = 1.0) -> float:
    """``scale`` times a uniform draw from [low, high)."""
    return scale * float(rng.uniform(low, high))


def pick(rng: np.random.Generator, options: tuple):
    """One of ``options``, uniformly."""
    return options[int(rng.integers(len(options)))]


def _mirror(side: str) -> float:
    return 1.0 if side == "left" else -1.0


def arm(side: str, *, pitch=0.0, roll=0.0, yaw=0.0, elbow=0.0) -> dict[str, np.ndarray | float]:
    """Offsets [rad] of one arm. ``pitch`` negative raises the arm forward, ``roll`` positive lifts it sideways
    away from the body, ``yaw`` positive turns it outward, ``elbow`` positive bends it."""
    m = _mirror(side)
    return {f"{side}_shoulder_pitch_joint": pitch, f"{side}_shoulder_roll_joint": m * np.asarray(roll),
            f"{side}_shoulder_yaw_joint": m * np.asarray(yaw), f"{side}_elbow_joint": elbow}


def leg(side: str, *, hip_pitch=0.0, hip_roll=0.0, hip_yaw=0.0, knee=0.0, ankle_pitch=0.0,
        ankle_roll=0.0) -> dict[str, np.ndarray | float]:
    """Offsets [rad] of one leg. ``hip_pitch`` negative flexes the hip (thigh forward), ``knee`` positive bends
    the knee, ``ankle_pitch`` negative lifts the toes; ``hip_roll``/``hip_yaw`` positive move the leg outward,
    ``ankle_roll`` positive tilts the sole outward-up like ``hip_roll``."""
    m = _mirror(side)
    return {f"{side}_hip_pitch_joint": hip_pitch, f"{side}_hip_roll_joint": m * np.asarray(hip_roll),
            f"{side}_hip_yaw_joint": m * np.asarray(hip_yaw), f"{side}_knee_joint": knee,
            f"{side}_ankle_pitch_joint": ankle_pitch, f"{side}_ankle_roll_joint": m * np.asarray(ankle_roll)}


def merge(*offsets: dict[str, np.ndarray | float]) -> dict[str, np.ndarray | float]:
    """Sum joint-offset dictionaries."""
    out: dict[str, np.ndarray | float] = {}
    for d in offsets:
        for k, v in d.items():
            out[k] = out.get(k, 0.0) + v
    return out


def ramp_for(duration: float) -> float:
    """Envelope ramp [s] of a segment: one second, or a quarter of a short segment."""
    return min(1.0, 0.25 * duration)


def local_time(builder: MotionBuilder, frames: slice) -> np.ndarray:
    """Times [s] of ``frames`` since the frame before them (the rest pose they start from): ``(0, duration]``."""
    return builder.times(frames) - (frames.start - 1) / builder.fps


class Stance(Enum):
    """How far apart a family puts the feet."""

    DEFAULT = 0
    """Around the default pose's width."""
    WIDE = 1
    """Wider than the default (weight shifts)."""
    NARROW = 2
    """Narrower than the default, for families with single support: with the CoM over one sole, the other
    leg's ankle roll grows with the stance width, and the G1's ankle roll range is only ±0.26 rad."""


_HALF_WIDTH_OFFSET = {Stance.DEFAULT: (-0.012, 0.02), Stance.WIDE: (0.0, 0.04), Stance.NARROW: (-0.048, -0.025)}
"""Range [m] of the stance half width around :data:`DEFAULT_HALF_WIDTH`, per stance."""


def sample_stance(rng: np.random.Generator, scale: float, stance: Stance) -> tuple[float, float]:
    """``(half_width [m], toe_out [rad])`` of a clip's initial stance."""
    low, high = _HALF_WIDTH_OFFSET[stance]
    return DEFAULT_HALF_WIDTH + float(rng.uniform(low, high)), uniform(rng, 0.0, 0.12, scale)


def add_arm_style(builder: MotionBuilder, frames: slice, rng: np.random.Generator, scale: float) -> None:
    """A random relaxed arm pose, faded in and out over ``frames``: every family's arms differ a little."""
    t = local_time(builder, frames)
    env = envelope(t, t[-1], ramp_for(t[-1]))
    for side in SIDES:
        builder.add_joints(frames, arm(side, pitch=env * uniform(rng, -0.15, 0.15, scale),
                                       roll=env * uniform(rng, 0.0, 0.2, scale),
                                       yaw=env * uniform(rng, -0.1, 0.1, scale),
                                       elbow=env * uniform(rng, -0.25, 0.3, scale)))
