"""Families that lift a foot: marching, steps, turns, lunges, leg raises and kicks.

All of them are quasi-static: before a foot leaves the ground the weight is shifted onto the other foot in double
support, so the IK can keep the CoM over the stance sole for the whole single-support phase. Each writer follows
:data:`unitracker.motion.generator.style.Writer`.
"""

from __future__ import annotations

import numpy as np

from unitracker.motion.generator.plan import MotionBuilder
from unitracker.motion.generator.profiles import plateau, rotz
from unitracker.motion.generator.style import SIDES, add_arm_style, arm, leg, local_time, merge, pick, uniform

__all__ = ["write_kick", "write_lunge", "write_march", "write_steps", "write_turn"]

_SETTLE = 0.2
"""Rest [s] at the start of a stepping segment, before the weight starts to move."""
_MIN_DIP = 1.4
"""Shortest sink-and-rise of a lunge [s]."""


def _unload(foot: int) -> float:
    """The support weight (0 = all left, 1 = all right) that takes all weight off ``foot``."""
    return 1.0 if foot == 0 else 0.0


def _finish(b: MotionBuilder, start_time: float, duration: float, shift_time: float) -> None:
    """Return the weight to the middle and rest until ``duration`` [s] after ``start_time``."""
    b.shift(shift_time, 0.5)
    b.hold(max(start_time + duration - b.duration, 1.0 / b.fps))


def _timing(rng: np.random.Generator, budget: float, shift_range: tuple[float, float],
            move_range: tuple[float, float], *, unit_shifts: int, unit_moves: int,
            extra_shifts: int) -> tuple[float, float, int]:
    """``(shift_time, move_time, unit_count)``: random weight-shift and foot-move durations [s], and how many
    units of ``unit_shifts`` shifts and ``unit_moves`` moves fit in ``budget`` [s] next to ``extra_shifts`` more
    shifts. When not even one unit fits, the durations shrink (to no less than 60 %) until it does."""
    shift, move = rng.uniform(*shift_range), rng.uniform(*move_range)
    need = (unit_shifts + extra_shifts) * shift + unit_moves * move
    if need > budget:
        squeeze = max(0.6, budget / need)
        shift, move = shift * squeeze, move * squeeze
    unit = unit_shifts * shift + unit_moves * move
    return shift, move, max(1, int((budget - extra_shifts * shift) // unit))


def _lean(b: MotionBuilder, frames: slice, rng: np.random.Generator, scale: float) -> None:
    """Lean the torso (waist roll) towards the loaded foot over ``frames``: it carries part of the CoM shift, so
    the pelvis, and with it the stance ankle's roll, has to move less."""
    lean = uniform(rng, 0.06, 0.16, scale)
    # Positive waist roll tips the torso to the right (towards foot 1).
    b.add_joints(frames, {"waist_roll_joint": lean * (2.0 * b.support(frames) - 1.0)})


def _arm_counter_swing(b: MotionBuilder, frames: slice, foot: int, amplitude: float) -> None:
    """Swing the arm opposite to a lifted foot forward and the same-side arm back, in proportion to the lift,
    both a little outward so that the hands clear the rising thigh."""
    lift = b.foot_lift(frames)[:, foot]
    share = lift / max(float(lift.max()), 1e-9)
    same, other = SIDES[foot], SIDES[1 - foot]
    b.add_joints(frames, merge(arm(other, pitch=-amplitude * share, roll=0.1 * share),
                               arm(same, pitch=0.5 * amplitude * share, roll=0.15 * share)))


def write_march(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Marching in place or high knees: alternate single-support lifts of each foot back to the same spot."""
    start, first = b.duration, b.frame_count
    b.hold(_SETTLE)
    height = max(0.04, uniform(rng, 0.05, 0.22, scale))
    high_knees = height > 0.12
    hold = rng.uniform(0.0, 0.3)
    shift, lift_time, count = _timing(rng, duration - 2 * _SETTLE, (0.45, 0.8), (0.6, 1.2), unit_shifts=1,
                                      unit_moves=1, extra_shifts=1)
    swing = uniform(rng, 0.1, 0.5, scale)
    foot = int(rng.integers(2))
    for _ in range(count):
        b.shift(shift, _unload(foot))
        frames = b.lift(foot, np.array([0.02 * high_knees, 0.0, height]), lift_time, hold=hold,
                        free_orientation=True)
        share = b.foot_lift(frames)[:, foot] / height
        # Thigh up and knee bent: the soft posture that picks how the IK lifts the foot (knee forward).
        b.add_joints(frames, leg(SIDES[foot], hip_pitch=-0.6 * share * height / 0.2, knee=1.2 * share * height / 0.2))
        _arm_counter_swing(b, frames, foot, swing)
        foot = 1 - foot
    _finish(b, start, duration, shift)
    _lean(b, slice(first, b.frame_count), rng, scale)
    add_arm_style(b, slice(first, b.frame_count), rng, scale)


def _step_pair(b: MotionBuilder, lead: int, targets_xy: np.ndarray, targets_yaw: np.ndarray, shift: float,
               swing: float, height: float) -> None:
    """Move both feet to new poses, ``lead`` first: weight off it, step, weight across, step. The weight stays on
    the ``lead`` foot (the next pair or :func:`_finish` moves it on)."""
    trail = 1 - lead
    b.shift(shift, _unload(lead))
    b.step(lead, targets_xy[lead], float(targets_yaw[lead]), swing, height)
    b.shift(shift, _unload(trail))
    b.step(trail, targets_xy[trail], float(targets_yaw[trail]), swing, height)


def write_steps(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Single steps forward, back and sideways: one foot steps, the other joins it; repeated in random directions."""
    start, first = b.duration, b.frame_count
    b.hold(_SETTLE)
    shift, swing, count = _timing(rng, duration - 2 * _SETTLE, (0.45, 0.8), (0.6, 1.0), unit_shifts=2,
                                  unit_moves=2, extra_shifts=1)
    height = uniform(rng, 0.04, 0.09, max(scale, 0.6))
    for _ in range(count):
        direction = pick(rng, ("forward", "backward", "left", "right"))
        if direction == "forward":
            offset_h, lead = np.array([uniform(rng, 0.08, 0.25, scale), 0.0]), int(rng.integers(2))
        elif direction == "backward":
            offset_h, lead = np.array([-uniform(rng, 0.06, 0.18, scale), 0.0]), int(rng.integers(2))
        else:
            lead = 0 if direction == "left" else 1
            offset_h = np.array([0.0, uniform(rng, 0.03, 0.1, scale) * (1.0 if lead == 0 else -1.0)])
        offset_w = rotz(b.heading)[:2, :2] @ offset_h
        _step_pair(b, lead, b.feet_xy + offset_w[None], b.feet_yaw, shift, swing, height)
    _finish(b, start, duration, shift)
    _lean(b, slice(first, b.frame_count), rng, scale)
    add_arm_style(b, slice(first, b.frame_count), rng, scale)


def write_turn(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Turning in place by steps: the feet are placed on a stance rotated about its centre, inner foot first."""
    start, first = b.duration, b.frame_count
    b.hold(_SETTLE)
    shift, swing, count = _timing(rng, duration - 2 * _SETTLE, (0.45, 0.8), (0.6, 1.0), unit_shifts=2,
                                  unit_moves=2, extra_shifts=1)
    height = uniform(rng, 0.04, 0.08, max(scale, 0.6))
    direction = pick(rng, (-1.0, 1.0))
    for _ in range(count):
        turn = direction * uniform(rng, 0.2, 0.6, scale)
        centre, half_width = b.stance_centre, b.half_width
        across = rotz(b.heading + turn)[:2, 1]
        targets_xy = centre[None] + np.array([[half_width], [-half_width]]) * across[None]
        lead = 0 if turn > 0 else 1  # turning left, the left foot opens first and the feet never cross
        _step_pair(b, lead, targets_xy, b.feet_yaw + turn, shift, swing, height)
    _finish(b, start, duration, shift)
    _lean(b, slice(first, b.frame_count), rng, scale)
    add_arm_style(b, slice(first, b.frame_count), rng, scale)


def write_lunge(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Forward lunges: step out, sink and rise one or more times with both feet planted, step back."""
    start, first = b.duration, b.frame_count
    b.hold(_SETTLE)
    front = int(rng.integers(2))
    shift, swing, _ = _timing(rng, duration - 2 * _SETTLE - _MIN_DIP, (0.45, 0.75), (0.6, 0.9), unit_shifts=4,
                              unit_moves=2, extra_shifts=0)
    # Quasi-static: the front foot is placed while the CoM is still over the back one, which caps the stride.
    stride = uniform(rng, 0.16, 0.3, scale)
    height = uniform(rng, 0.04, 0.08, max(scale, 0.6))
    home = b.feet_xy[front]
    b.shift(shift, _unload(front))
    b.step(front, home + stride * rotz(b.heading)[:2, 0], float(b.feet_yaw[front]), swing, height)
    b.shift(shift, 0.5)
    dip_budget = max(start + duration - b.duration - 2 * shift - swing - _SETTLE, _MIN_DIP)
    dips = max(1, int(dip_budget // rng.uniform(_MIN_DIP, 2.4)))
    for _ in range(dips):
        frames = b.hold(dip_budget / dips)
        shape = plateau(local_time(b, frames) / (dip_budget / dips), 0.4, start=0.05)
        knee = uniform(rng, 0.2, 0.7, scale) * shape
        b.add_joints(frames, merge(leg(SIDES[front], hip_pitch=-knee, knee=knee, ankle_pitch=-0.3 * knee),
                                   leg(SIDES[1 - front], hip_pitch=-0.2 * knee, knee=0.9 * knee,
                                       ankle_pitch=-0.5 * knee)))
        b.add_root(frames, pitch=uniform(rng, 0.0, 0.2, scale) * shape)
    b.shift(shift, _unload(front))
    b.step(front, home, float(b.feet_yaw[front]), swing, height)
    _finish(b, start, duration, shift)
    _lean(b, slice(first, b.frame_count), rng, scale)
    add_arm_style(b, slice(first, b.frame_count), rng, scale)


def write_kick(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Leg raises (slow, held) and kicks (quick), to the front, the side or the back, on one leg."""
    start, first = b.duration, b.frame_count
    b.hold(_SETTLE)
    slow = rng.uniform() < 0.5
    shift, lift_time, count = _timing(rng, duration - 2 * _SETTLE, (0.5, 0.85), (1.5, 2.5) if slow else (0.8, 1.2),
                                      unit_shifts=2, unit_moves=1, extra_shifts=0)
    count = min(count, 3)
    foot = int(rng.integers(2))
    for _ in range(count):
        kind = pick(rng, ("front", "front", "side", "back"))
        outward = 1.0 if foot == 0 else -1.0
        if kind == "front":
            offset = np.array([uniform(rng, 0.08, 0.35, scale), 0.0, uniform(rng, 0.08, 0.3, scale)])
            pitch = -uniform(rng, 0.0, 0.4, scale)
        elif kind == "side":
            offset = np.array([uniform(rng, -0.02, 0.05, scale), outward * uniform(rng, 0.06, 0.22, scale),
                               uniform(rng, 0.05, 0.15, scale)])
            pitch = 0.0
        else:
            offset = np.array([-uniform(rng, 0.08, 0.22, scale), 0.0, uniform(rng, 0.06, 0.18, scale)])
            pitch = uniform(rng, 0.0, 0.3, scale)
        b.shift(shift, _unload(foot))
        frames = b.lift(foot, offset, lift_time, hold=rng.uniform(0.15, 0.4) if slow else 0.0, pitch=pitch,
                        free_orientation=True)
        share = b.foot_lift(frames)[:, foot] / offset[2]
        if kind == "side":
            b.add_joints(frames, merge(*(arm(s, roll=uniform(rng, 0.1, 0.5, scale) * share) for s in SIDES)))
        else:
            _arm_counter_swing(b, frames, foot, uniform(rng, 0.1, 0.4, scale) * np.sign(offset[0]))
        b.shift(shift, 0.5)
        if rng.uniform() < 0.5:
            foot = 1 - foot
    b.hold(max(start + duration - b.duration, 1.0 / b.fps))
    _lean(b, slice(first, b.frame_count), rng, scale)
    add_arm_style(b, slice(first, b.frame_count), rng, scale)
