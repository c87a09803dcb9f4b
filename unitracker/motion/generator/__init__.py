"""Procedural G1 motions: the licence-clean, deterministic default dataset.

Twelve families (:data:`FAMILIES`) of standing, stepping and balancing motions are planned as per-frame targets
(posture, feet, centre of mass), solved by a balance-aware IK on the G1 MJCF (planted feet pinned exactly, the
CoM over the support), built into clips by FK (:func:`unitracker.motion.fk.clip_from_joints`) and gated
(:func:`gate_report`): ground penetration, stance slip, CoM inside the support polygon, joint limits and speeds,
self-collision, length. A clip that fails a gate is drawn again with the next sub-seed and smaller amplitudes;
one that fails every attempt raises :class:`GateFailure` — a failing clip is never returned.

Every clip is a function of (family, seed) alone::

    from unitracker.motion.generator import generate_clip, generate_default_clips

    clip = generate_clip("squat", 3)         # proc/squat/003, 4-10 s at 50 Hz
    clips = generate_default_clips()          # 12 families x 25 seeds, cached under unitracker's cache folder
"""

from unitracker.motion.generator.families import FAMILIES
from unitracker.motion.generator.gates import GateLimits, GateReport, gate_report
from unitracker.motion.generator.generate import (
    GENERATOR_VERSION,
    LICENCE,
    GateFailure,
    GeneratorConfig,
    cache_root,
    clip_name,
    generate_clip,
    generate_clip_and_report,
    generate_clips,
    generate_default_clips,
    source_digest,
)
from unitracker.motion.generator.ik import IKConfig

__all__ = [
    "FAMILIES",
    "GENERATOR_VERSION",
    "LICENCE",
    "GateFailure",
    "GateLimits",
    "GateReport",
    "GeneratorConfig",
    "IKConfig",
    "cache_root",
    "clip_name",
    "gate_report",
    "generate_clip",
    "generate_clip_and_report",
    "generate_clips",
    "generate_default_clips",
    "source_digest",
]
