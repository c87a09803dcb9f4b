"""Derived clips: time warps and upper/lower-body compositions, re-gated, and the source each one comes from.

Names and source tags say how a clip was derived, so that every derivative can be traced to its source
(:func:`derivative_base`) and kept on its source's side of the split:

* a mirror: ``<name>@mirror`` (:mod:`unitracker.motion.mirror`);
* a time warp: ``<name>@warp<factor:.2f>``, e.g. ``amp/walk_001@warp1.10``;
* a composition: ``<lower>+upper:<upper>``, e.g. ``proc/steps/003+upper:proc/arms/011``. Its base is the lower
  body's: the root and the legs decide where the clip goes, how it balances and where its feet are.

Source tags get the same suffixes (``<source>@warp1.10``, ``<lower source>+upper:<upper source>``).

Gates: a derived clip is measured by :func:`unitracker.motion.generator.gates.gate_report` (ground penetration,
stance slip, CoM margin in the support polygon, joint limits, speeds and accelerations, self-collision) and must
pass every gate its reference passes: the source for a warp, the lower-body clip over the same frames for a
composition. A gate the reference already fails is not asked of the derivative (a real jog has flight phases
and no quasi-static balance; a warp cannot be asked to fix that). A composition must in addition be free of
self-collision, since it puts arms next to legs that never moved with them. A derivative that fails raises
:class:`AugmentationRejected`, which lists the failed gates.
"""

from __future__ import annotations

import dataclasses
import math
import re

from unitracker import robot
from unitracker.motion.clip import MotionClip
from unitracker.motion.mirror import MIRROR_SUFFIX

__all__ = [
    "COMPOSITION_SEPARATOR",
    "TIME_WARP_RANGE",
    "WARP_SUFFIX",
    "AugmentationRejected",
    "compose",
    "composition_name",
    "derivative_base",
    "time_warp",
    "warp_name",
]

TIME_WARP_RANGE = (0.8, 1.25)
"""Accepted time-warp factors (slowest, fastest): one person's cadence at one speed varies by about this much.
Joint speeds scale with the factor and accelerations with its square, so beyond this range a warp leaves the
motion its source was recorded or generated with (and a real gait's contact timing stops being plausible)."""

WARP_SUFFIX = "@warp"
"""Appended, with the factor to two decimals, to the name and source of a time-warped clip."""

COMPOSITION_SEPARATOR = "+upper:"
"""Joins the lower-body clip's name and the upper-body clip's name into a composition's name."""

_DERIVATION_SUFFIXES = re.compile(rf"(?:{re.escape(MIRROR_SUFFIX)}|{re.escape(WARP_SUFFIX)}\d+\.\d\d)+$")

_WAIST_JOINTS = tuple(n for n in robot.JOINT_NAMES if n.startswith("waist_"))
_LEG_JOINTS = tuple(n for n in robot.JOINT_NAMES if any(part in n for part in ("_hip_", "_knee_", "_ankle_")))
_ARM_JOINTS = tuple(n for n in robot.JOINT_NAMES if n not in _WAIST_JOINTS + _LEG_JOINTS)
"""The body parts of a composition: waist (3), legs (12), arms with wrists (14), by joint name."""

_RELAXABLE_GATES = (("max_penetration", math.inf), ("max_slip", math.inf), ("min_com_margin", -math.inf),
                    ("min_joint_limit_margin", -math.inf), ("max_joint_speed_ratio", math.inf),
                    ("max_joint_acceleration", math.inf), ("min_frame_count", 0))
"""Each threshold of :class:`~unitracker.motion.generator.gates.GateLimits` and the value that switches it off."""


class AugmentationRejected(RuntimeError):
    """A derived clip fails a gate its reference passes (see the module docstring).

    Attributes:
        clip_name: Name of the rejected clip.
        violations: One line per failed gate.
    """

    def __init__(self, name: str, violations: tuple[str, ...]):
        self.clip_name, self.violations = name, violations
        super().__init__(f"derived clip {name!r} fails its gates: {'; '.join(violations)}")


def warp_name(name: str, factor: float) -> str:
    """``<name>@warp<factor:.2f>``: the name (or source tag) of a clip played ``factor`` times faster."""
    return f"{name}{WARP_SUFFIX}{factor:.2f}"


def composition_name(upper: str, lower: str) -> str:
    """``<lower>+upper:<upper>``: the name (or source tag) of ``upper``'s upper body over ``lower``'s lower body."""
    return f"{lower}{COMPOSITION_SEPARATOR}{upper}"


def derivative_base(name: str) -> str:
    """The source a derived clip comes from, by name or source tag: a composition's lower body, without any
    ``@mirror`` or ``@warpX.XX`` suffix (``amp/walk@warp1.10@mirror`` -> ``amp/walk``,
    ``proc/steps/003@mirror+upper:proc/arms/011`` -> ``proc/steps/003``). A source name comes back unchanged."""
    return _DERIVATION_SUFFIXES.sub("", name.split(COMPOSITION_SEPARATOR, 1)[0])


def _new_violations(report, reference, limits, *, self_collision_allowed: bool) -> tuple[str, ...]:
    """The gates ``report`` fails among those ``reference`` passes (both :class:`GateReport`)."""
    failed_by_reference = len(reference.violations(limits))
    relaxed = limits
    for field, off in _RELAXABLE_GATES:
        if len(reference.violations(dataclasses.replace(limits, **{field: off}))) < failed_by_reference:
            relaxed = dataclasses.replace(relaxed, **{field: off})
    if self_collision_allowed and reference.self_collision_frame_count:
        report = dataclasses.replace(report, self_collision_frame_count=0, self_collision_pairs=())
    return report.violations(relaxed)


def _gate(derived: MotionClip, reference: MotionClip, limits, *, self_collision_allowed: bool) -> MotionClip:
    from unitracker.motion.generator.gates import gate_report
    from unitracker.motion.generator.geometry import robot_geometry

    geometry = robot_geometry()
    violations = _new_violations(gate_report(derived, limits=limits, geometry=geometry),
                                 gate_report(reference, limits=limits, geometry=geometry), limits,
                                 self_collision_allowed=self_collision_allowed)
    if violations:
        raise AugmentationRejected(derived.name, violations)
    return derived


def _default_limits(limits):
    from unitracker.motion.generator.gates import GateLimits

    return GateLimits() if limits is None else limits


def time_warp(clip: MotionClip, factor: float, *, limits=None, kinematics=None) -> MotionClip:
    """The clip played ``factor`` times faster (below 1: slower), at its own frame rate, re-gated.

    Frame ``k`` of the warp is the source at time ``k · factor / fps`` (every such time within the source), joints
    and root position lerped, the root rotation slerped (:func:`unitracker.motion.io.resample_coordinates`: the
    source's frames taken as recorded at ``factor · fps``, resampled to ``fps``); bodies by FK and velocities by
    central differences (:func:`unitracker.motion.fk.clip_from_joints`).

    Args:
        clip: A validated clip.
        factor: Speed-up, within :data:`TIME_WARP_RANGE`, in hundredths (the name states it exactly).
        limits: Gate thresholds (default :class:`~unitracker.motion.generator.gates.GateLimits`).
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).

    Returns:
        ``<name>@warp<factor:.2f>``, source ``<source>@warp<factor:.2f>``, the source's licence.

    Raises:
        ValueError: for a factor outside :data:`TIME_WARP_RANGE` or not in hundredths.
        AugmentationRejected: when the warp fails a gate the source passes (joint speeds grow with the factor).
    """
    from unitracker.motion.fk import clip_from_joints
    from unitracker.motion.io import resample_coordinates
    from unitracker.motion.validate import default_kinematics

    low, high = TIME_WARP_RANGE
    if not low <= factor <= high:
        raise ValueError(f"time-warp factor {factor!r} of clip {clip.name!r} is outside [{low}, {high}]")
    if abs(factor * 100.0 - round(factor * 100.0)) > 1e-6:
        raise ValueError(f"time-warp factor {factor!r} is not in hundredths: {warp_name(clip.name, factor)} would "
                         "not state it")
    root_pos, root_quat, joint_pos = resample_coordinates(clip.fps * factor, clip.root_pos_w, clip.root_quat_w,
                                                          clip.joint_pos, clip.fps)
    warped = clip_from_joints(warp_name(clip.name, factor), clip.fps, root_pos, root_quat, joint_pos,
                              source=warp_name(clip.source, factor), licence=clip.licence,
                              kinematics=kinematics or default_kinematics())
    return _gate(warped, clip, _default_limits(limits), self_collision_allowed=True)


def compose(upper: MotionClip, lower: MotionClip, *, waist_weight: float = 0.5, limits=None,
            kinematics=None) -> MotionClip:
    """The upper body of one clip over the lower body of another, re-gated.

    Over the first ``min(upper.frame_count, lower.frame_count)`` frames: the root pose and the 12 leg joints of
    ``lower``, the 14 arm joints (wrists included) of ``upper``, and each of the 3 waist joints blended,
    ``(1 - waist_weight) · lower + waist_weight · upper``: the waist carries both the torso posture the lower body
    balances (a lunge's lean) and the upper body's twist and bend. The feet, which hang off the root through the
    legs alone, are exactly those of ``lower``. Bodies by FK, velocities by central differences.

    Args:
        upper: The clip whose arms (and part of whose waist) are kept.
        lower: The clip whose root and legs are kept; the composition's reference for the gates.
        waist_weight: Share of ``upper`` in the waist joints, in [0, 1].
        limits: Gate thresholds (default :class:`~unitracker.motion.generator.gates.GateLimits`).
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).

    Returns:
        ``<lower>+upper:<upper>``, source ``<lower source>+upper:<upper source>``; the licence of both (``"<lower>
        + <upper>"`` when they differ).

    Raises:
        ValueError: for clips of different frame rates, a weight outside [0, 1], or axes not in unitracker order.
        AugmentationRejected: when the composition touches itself or fails a gate ``lower`` passes over the same
            frames (balance: the arms move the centre of mass).
    """
    from unitracker.motion.fk import clip_from_joints
    from unitracker.motion.validate import default_kinematics

    if abs(upper.fps - lower.fps) > 1e-9:
        raise ValueError(f"cannot compose {upper.name!r} ({upper.fps:g} Hz) over {lower.name!r} ({lower.fps:g} Hz): "
                         "resample one first")
    if not 0.0 <= waist_weight <= 1.0:
        raise ValueError(f"waist_weight {waist_weight!r} is outside [0, 1]")
    for clip in (upper, lower):
        if clip.joint_names != robot.JOINT_NAMES:
            raise ValueError(f"clip {clip.name!r}: validate it before composing (its joints are not in unitracker "
                             "order)")
    frame_count = min(upper.frame_count, lower.frame_count)
    lower = lower.head(frame_count)
    joint_pos = lower.joint_pos.copy()
    arms = robot.index_of(robot.JOINT_NAMES, _ARM_JOINTS)
    waist = robot.index_of(robot.JOINT_NAMES, _WAIST_JOINTS)
    joint_pos[:, arms] = upper.joint_pos[:frame_count, arms]
    joint_pos[:, waist] = ((1.0 - waist_weight) * lower.joint_pos[:, waist]
                           + waist_weight * upper.joint_pos[:frame_count, waist])
    licence = lower.licence if lower.licence == upper.licence else f"{lower.licence} + {upper.licence}"
    composed = clip_from_joints(composition_name(upper.name, lower.name), lower.fps, lower.root_pos_w,
                                lower.root_quat_w, joint_pos, source=composition_name(upper.source, lower.source),
                                licence=licence, kinematics=kinematics or default_kinematics())
    return _gate(composed, lower, _default_limits(limits), self_collision_allowed=False)
