"""The motion families by name, blends of them, and the plan of one (family, draw) pair."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unitracker.motion.generator import families_static as static
from unitracker.motion.generator import families_stepping as stepping
from unitracker.motion.generator.families_locomotion import LOCOMOTION_PLANNERS, WHOLE_BODY_PLANNERS, Planner
from unitracker.motion.generator.geometry import RobotGeometry
from unitracker.motion.generator.plan import MotionBuilder, Plan
from unitracker.motion.generator.style import Stance, Writer, sample_stance

__all__ = ["ALL_FAMILIES", "FAMILIES", "FINAL_REST", "LOCOMOTION_FAMILIES", "WHOLE_BODY_FAMILIES", "Family",
           "MAX_DURATION", "MIN_DURATION", "build_plan", "family_spec"]

MIN_DURATION = 4.0
"""Shortest clip [s]."""
MAX_DURATION = 10.0
"""Longest clip [s]."""
FINAL_REST = 0.3
"""Rest [s] at the end of every clip, so that it ends still (the IK's smoothing settles) and clips chain."""


@dataclass(frozen=True)
class Family:
    """One motion family."""

    name: str
    """Family name: the ``<family>`` of clip names ``proc/<family>/<seed>``."""
    writer: Writer | None
    """Appends one segment of the family (``None`` for the blend family, which is made of the others)."""
    min_duration: float
    """Shortest segment [s] the writer can fill."""
    stance: Stance = Stance.DEFAULT
    """Range of the initial stance width."""
    planner: Planner | None = None
    """Plans a whole clip (from footsteps, or hops) instead of a writer (the locomotion and gait-like whole-body
    families)."""
    max_duration: float = MAX_DURATION
    """Longest clip [s] the family draws."""
    dynamic: bool = False
    """Gated dynamically (ZMP and flight, :data:`~unitracker.motion.generator.gates.DYNAMIC_LIMITS`) rather than
    quasi-statically."""


_FAMILIES = (
    Family("idle_sway", static.write_idle_sway, 2.5),
    Family("squat", static.write_squat, 2.5),
    Family("arms", static.write_arms, 2.5),
    Family("torso", static.write_torso, 2.5),
    Family("weight_shift", static.write_weight_shift, 2.5, Stance.WIDE),
    Family("bow", static.write_bow, 2.5),
    Family("march", stepping.write_march, 4.0, Stance.NARROW),
    Family("steps", stepping.write_steps, 4.0, Stance.NARROW),
    Family("turn", stepping.write_turn, 4.0, Stance.NARROW),
    Family("lunge", stepping.write_lunge, 5.0, Stance.NARROW),
    Family("kick", stepping.write_kick, 4.0, Stance.NARROW),
    Family("blend", None, 6.0, Stance.NARROW),
)

_LOCOMOTION = tuple(Family(name, None, 8.0, planner=planner, max_duration=16.0, dynamic=True)
                    for name, planner in LOCOMOTION_PLANNERS.items())

_WHOLE_BODY = (
    Family("deep_squat", static.write_deep_squat, 4.0),
    Family("floor_reach", static.write_floor_reach, 4.0),
    *(Family(name, None, 8.0, planner=planner, max_duration=14.0, dynamic=True)
      for name, planner in WHOLE_BODY_PLANNERS.items()),
)

FAMILIES: tuple[str, ...] = tuple(f.name for f in _FAMILIES)
"""Names of the quasi-static procedural families of the embedded default set, in a fixed order."""
LOCOMOTION_FAMILIES: tuple[str, ...] = tuple(f.name for f in _LOCOMOTION)
"""Names of the dynamically balanced locomotion families (the corpus), in a fixed order."""
WHOLE_BODY_FAMILIES: tuple[str, ...] = tuple(f.name for f in _WHOLE_BODY)
"""Names of the whole-body families of the corpus: deep squats, reaching to the floor, walks with kicks, dance steps,
small hops."""
ALL_FAMILIES: tuple[str, ...] = FAMILIES + LOCOMOTION_FAMILIES + WHOLE_BODY_FAMILIES
"""Every family."""

_BY_NAME = {f.name: f for f in _FAMILIES + _LOCOMOTION + _WHOLE_BODY}
_PARTS = tuple(f for f in _FAMILIES if f.writer is not None)


def family_spec(name: str) -> Family:
    """The family called ``name``.

    Raises:
        KeyError: naming the known families, if ``name`` is not one.
    """
    if name not in _BY_NAME:
        raise KeyError(f"unknown motion family {name!r}; known: {', '.join(ALL_FAMILIES)}")
    return _BY_NAME[name]


def _blend(builder: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Two or three other families one after another, each starting where the last one came to rest (the feet
    where it left them, the default posture): the transitions are as smooth as the segments' own ramps."""
    count = int(rng.integers(2, 4))
    for _ in range(10):
        parts = [_PARTS[i] for i in rng.choice(len(_PARTS), size=count, replace=False)]
        if sum(p.min_duration for p in parts) <= duration:
            break
        count = 2
    else:
        parts = [f for f in _PARTS if f.min_duration <= duration / 2][:2]
    spare = duration - sum(p.min_duration for p in parts)
    shares = rng.dirichlet(np.ones(len(parts))) * spare
    for part, extra in zip(parts, shares):
        part.writer(builder, rng, scale, part.min_duration + extra)


def build_plan(name: str, rng: np.random.Generator, scale: float, geometry: RobotGeometry, fps: float) -> Plan:
    """The plan of one clip of family ``name``: its duration, stance and motion drawn from ``rng``, amplitudes
    multiplied by ``scale``."""
    family = family_spec(name)
    duration = float(rng.uniform(max(MIN_DURATION, family.min_duration), family.max_duration))
    if family.planner is not None:
        return family.planner(rng, scale, geometry, fps, duration)
    half_width, toe_out = sample_stance(rng, scale, family.stance)
    builder = MotionBuilder(geometry, fps, half_width=half_width, toe_out=toe_out)
    writer = family.writer or _blend
    writer(builder, rng, scale, duration - FINAL_REST)
    builder.hold(FINAL_REST)
    return builder.build()
